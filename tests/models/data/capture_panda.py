"""Capture the Panda model's outputs at a commit, as the regression reference of ``test_panda_regression.py``.

Run at the commit whose numbers are the reference (the stored ``panda_bf54039.npz`` was written at bf54039, the
Panda of ``models/panda.py`` before it became an instance of ``from_urdf``)::

    git worktree add /tmp/base bf54039 && PYTHONPATH=/tmp/base/src python tests/models/data/capture_panda.py out.npz

Configurations: the neutral posture and 19 draws uniform within the joint limits, speeds within +-dq_max, from
``default_rng(22)``; for the three models ``hand=True``, ``hand=False`` and ``hand=False, gravity=1.62``.
"""

from __future__ import annotations

import sys

import numpy as np

from qpcontrol.models import Panda

VARIANTS = {"hand": {}, "bare": {"hand": False}, "moon": {"hand": False, "gravity": 1.62}}


def main(out: str) -> None:
    rng = np.random.default_rng(22)
    ref = Panda()
    qs = np.vstack([ref.q_neutral] + [rng.uniform(ref.q_min, ref.q_max) for _ in range(19)])
    qds = np.vstack([rng.uniform(-ref.dq_max, ref.dq_max) for _ in range(20)])
    arrays = {"q": qs, "qd": qds}
    for tag, kw in VARIANTS.items():
        robot = Panda(**kw)
        for name in robot.FUNCTIONS:
            two = name in ("jacobian_dot", "bias")
            arrays[f"{tag}/{name}"] = np.stack([robot.evaluate(name, q, qd) if two else robot.evaluate(name, q)
                                                for q, qd in zip(qs, qds)])
    np.savez_compressed(out, **arrays)


if __name__ == "__main__":
    main(sys.argv[1])
