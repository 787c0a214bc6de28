"""The main job until the CLI lands: the regularised IK law (83) as a QP on every solver.

Builds min ||dq||_W + ||y - J dq||_{C^-1} - 2 (W h)' dq with a joint-velocity
box, solves it on every installed QP solver, and checks the unconstrained
version against the closed form (70).  Exits non-zero on any disagreement.
"""

from __future__ import annotations

import sys

import numpy as np

from qpcontrol import QP, available_solvers, between, sqnorm
from qpcontrol.testing import random_spd


def main() -> int:
    rng = np.random.default_rng(0)
    n, d = 7, 3
    J = rng.standard_normal((d, n))
    W = random_spd(rng, n)
    Cinv = np.linalg.inv(random_spd(rng, d))
    y, h = rng.standard_normal(d), rng.standard_normal(n)
    closed = np.linalg.solve(J.T @ Cinv @ J + W, J.T @ Cinv @ y + W @ h)  # eq. (70)
    failures = 0
    for limit in (np.inf, 0.2):
        qp = QP()
        dq = qp.variable("dq", n)
        qp.minimize(sqnorm(dq, W) + sqnorm(y - J @ dq, Cinv) - 2 * (W @ h) @ dq)
        if np.isfinite(limit):
            qp.subject_to(between(-limit, dq, limit), name="velocity")
        # the box case has no closed form: the reference is the first high-accuracy solver
        high = next(s.name for s in available_solvers("inequality") if s.tolerance.name == "high")
        ref = qp.solve(high)[dq] if np.isfinite(limit) else closed
        for info in available_solvers("inequality"):
            sol = qp.solve(info.name)
            err = np.max(np.abs(sol[dq] - ref)) if sol.is_optimal else np.inf
            ok = sol.is_optimal and err <= info.tolerance.atol + info.tolerance.rtol * np.max(np.abs(ref))
            failures += not ok
            print(f"{'box' if np.isfinite(limit) else 'free':4s} {info.name:18s} {sol.status.value:10s} "
                  f"max|dq - ref| = {err:.1e}  {'ok' if ok else 'MISMATCH'}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
