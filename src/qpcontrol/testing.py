"""Public helpers for tests and notebooks: random well-conditioned data."""

from __future__ import annotations

import numpy as np

__all__ = ["random_spd"]


def random_spd(rng: np.random.Generator, n: int, cond: float = 10.0) -> np.ndarray:
    """A random symmetric positive-definite ``(n, n)`` matrix with condition number ``cond``."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (Q * np.geomspace(1.0, cond, n)) @ Q.T
