"""What every robot model shares: its size and a validating numeric evaluation of its CasADi functions."""

from __future__ import annotations

from typing import ClassVar

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_scalar, as_vector
from ..exceptions import InputError

__all__ = ["RobotModel", "gravity_magnitude"]


def gravity_magnitude(value: object) -> float:
    """``value`` as a gravity magnitude [m/s^2]: a finite real number >= 0 (0 is a gravity-free model).

    Raises
    ------
    InputError
        If it is NaN, infinite, negative or not real numeric data (a string "9.81").
    DimensionError
        If it is not a scalar.
    """
    g = as_scalar(value, "gravity")
    if g < 0:
        raise InputError(f"`gravity` must be a magnitude >= 0 (it acts along -y or -z); got {g:.6g}")
    return g


class RobotModel:
    """Base of the robot models: the CasADi ``Function`` attributes named in :attr:`FUNCTIONS`.

    Every function takes joint vectors (``q``, and ``qd`` where it needs velocities) of length
    :attr:`dof`.  Subclasses are frozen dataclasses that set those attributes in ``__post_init__``.
    """

    #: the names of the model's ``casadi.Function`` attributes that :meth:`evaluate` accepts
    FUNCTIONS: ClassVar[tuple[str, ...]] = ("fk", "jacobian", "jacobian_dot", "mass_matrix", "bias")

    @property
    def dof(self) -> int:
        """Number of joints."""
        f: ca.Function = getattr(self, self.FUNCTIONS[0])
        return int(f.numel_in(0))

    @property
    def n(self) -> int:
        """Number of joints (the notes' :math:`n`; the same as :attr:`dof`)."""
        return self.dof

    def evaluate(self, name: str, *args: ArrayLike) -> NDArray[np.float64]:
        """Numeric value of one of the functions (``"fk"``, ``"jacobian"``, ...) as a numpy array.

        Parameters
        ----------
        name : str
            One of :attr:`FUNCTIONS`.
        *args : array_like
            The function's inputs in order (``q``, or ``q, qd``), each of shape ``(dof,)``.

        Returns
        -------
        ndarray
            A vector for a column output (``fk``, ``bias``), a matrix otherwise.

        Raises
        ------
        InputError
            If ``name`` is not a function of the model, or the number of inputs is wrong; a NaN or
            infinite entry, or data that are not real numeric (a string ``"1.0"``).
        DimensionError
            If an input does not have ``dof`` entries (the message names it, ``q`` or ``qd``).
        """
        if name not in self.FUNCTIONS:
            raise InputError(f"`name` must be one of {list(self.FUNCTIONS)}; got {name!r}")
        f: ca.Function = getattr(self, name)
        names = f.name_in()
        if len(args) != f.n_in():
            raise InputError(f"`{name}` takes {f.n_in()} inputs ({', '.join(names)}); got {len(args)}")
        values = [as_vector(a, names[i], f.numel_in(i)) for i, a in enumerate(args)]
        out = np.asarray(f(*values), dtype=np.float64)
        return out.ravel() if out.ndim == 2 and out.shape[1] == 1 else out
