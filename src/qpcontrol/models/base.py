"""What every robot model shares: its size, its CasADi functions validating numeric inputs, and :meth:`RobotModel.evaluate`."""

from __future__ import annotations

from typing import Any, ClassVar

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_scalar, as_vector
from ..exceptions import InputError

__all__ = ["RobotModel", "ModelFunction", "gravity_magnitude"]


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


class ModelFunction(ca.Function):
    """A model's ``casadi.Function`` whose call refuses bad numeric inputs before CasADi sees them.

    Numeric inputs (arrays, lists, numbers, ``casadi.DM``) must have the input's size (a vector
    of ``dof`` entries) and be finite; CasADi symbols (``SX``, ``MX``) pass through unchanged, so
    the function composes into expressions (the DSL's ``apply``, the QP builders) as before.  The
    output is the plain call's (a ``casadi.DM`` for numeric inputs).  Everything else is the
    wrapped function's: ``buffer()``, ``call()``, ``size_out``, serialisation.

    Raises
    ------
    InputError
        On a call with the wrong number of inputs, or a NaN, infinite or non-numeric entry.
    DimensionError
        If a numeric input does not have the input's size (the message names ``q`` or ``qd``).
    """

    def __init__(self, f: ca.Function) -> None:
        """Wrap the CasADi function ``f`` (same inputs, outputs and evaluation; the checks added on numeric calls)."""
        super().__init__(f)

    def _checked(self, i: int, value: Any) -> Any:
        if isinstance(value, (ca.SX, ca.MX)):
            return value
        if isinstance(value, ca.DM):
            value = np.array(value)
        return as_vector(value, self.name_in(i), self.numel_in(i))

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        """Evaluate, after the checks of the class docstring (positional or named inputs)."""
        if args and kwargs:
            raise InputError(f"`{self.name()}` takes its inputs ({', '.join(self.name_in())}) all positional or all "
                             f"named; got {len(args)} positional and {sorted(kwargs)} named")
        if args and not kwargs:
            if len(args) != self.n_in():
                raise InputError(f"`{self.name()}` takes {self.n_in()} inputs ({', '.join(self.name_in())}); "
                                 f"got {len(args)}")
            args = tuple(self._checked(i, a) for i, a in enumerate(args))
        elif kwargs and not args:
            names = self.name_in()
            for k in kwargs:
                if k not in names:
                    raise InputError(f"`{self.name()}` has the inputs {names}; got {k!r}")
            kwargs = {k: self._checked(names.index(k), v) for k, v in kwargs.items()}
        return super().__call__(*args, **kwargs)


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
