"""Boundary checks shared by the LQG modules: integer sizes, random generators, per-stage data.

Each raises a :class:`~qpcontrol.exceptions.QPControlError` subclass naming the argument, never a bare
``TypeError``/``ValueError``/``IndexError`` from numpy.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..._validation import as_matrix, as_symmetric, as_vector
from ...exceptions import DimensionError, InputError
from ...tolerances import PSD_RTOL, SYMMETRY_RTOL

__all__ = ["as_count", "as_generator", "StageData", "stage_data", "stacked"]

F64 = NDArray[np.float64]


def as_count(value: Any, name: str, minimum: int = 1) -> int:
    """``value`` as an ``int >= minimum``; Python and numpy integers only (no ``bool``, float or string)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise InputError(f"`{name}` must be an integer >= {minimum}; got {value!r} ({type(value).__name__})")
    if int(value) < minimum:
        raise InputError(f"`{name}` must be an integer >= {minimum}; got {int(value)}")
    return int(value)


def as_generator(rng: Any, name: str = "rng") -> np.random.Generator:
    """``rng`` if it is a :class:`numpy.random.Generator`, else :class:`InputError`."""
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"`{name}` must be a numpy.random.Generator (e.g. numpy.random.default_rng(42)); "
                         f"got {type(rng).__name__}")
    return rng


def _to_float(value: Any, name: str) -> F64:
    try:
        arr = np.array(value, dtype=None, copy=True)
    except (TypeError, ValueError) as exc:  # ragged nesting and the like
        raise DimensionError(f"`{name}` must be a rectangular numeric array; got {type(value).__name__} ({exc})") from None
    if arr.dtype == object or np.iscomplexobj(arr) or not (np.issubdtype(arr.dtype, np.number)
                                                           or arr.dtype == np.bool_):
        raise InputError(f"`{name}` must be real numeric data; got dtype {arr.dtype}")
    return arr.astype(np.float64)


class StageData:
    """One argument of a time-varying problem: a constant ``(item)`` array or a list of per-stage arrays.

    Attributes
    ----------
    name : str
    constant : ndarray or None
        The array, if one value is used at every stage.
    items : list of ndarray or None
        The per-stage arrays otherwise (shapes not yet checked against each other).
    """

    def __init__(self, name: str, constant: F64 | None, items: list[F64] | None):
        self.name, self.constant, self.items = name, constant, items

    @property
    def length(self) -> int | None:
        """Number of stages given, ``None`` for a constant."""
        return None if self.items is None else len(self.items)

    def first(self) -> F64:
        """The constant, or the first stage's array."""
        assert self.constant is not None or self.items
        return self.constant if self.constant is not None else self.items[0]  # type: ignore[index]

    def label(self, t: int) -> str:
        """The argument's name for stage ``t`` (``A[3]``; plain ``A`` for a constant)."""
        return self.name if self.items is None else f"{self.name}[{t}]"


def stage_data(value: Any, name: str, item_ndim: int) -> StageData:
    """Read ``value`` as one ``item_ndim``-D array (constant over time) or a sequence of them.

    A nested list that forms a rectangular ``item_ndim``-D array is a constant; one of
    ``item_ndim + 1`` dimensions, or a list of arrays of different shapes, is a sequence.

    Raises
    ------
    DimensionError
        On any other number of dimensions, or an empty sequence.
    InputError
        On non-numeric or complex data.
    """
    kind = "vector" if item_ndim == 1 else "matrix"
    if isinstance(value, (list, tuple)):
        if len(value) == 0:
            raise DimensionError(f"`{name}` is an empty sequence")
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            arr = None  # ragged or non-numeric: read item by item below
        if arr is None or arr.ndim == item_ndim + 1:
            items = [_to_float(v, f"{name}[{t}]") for t, v in enumerate(value)]
            shapes = [it.shape for it in items]
            if any(len(sh) != item_ndim for sh in shapes):
                raise DimensionError(f"`{name}` must be a rectangular {kind} or a sequence of {item_ndim}-D arrays; "
                                     f"got a ragged nesting with entries of shapes {shapes}")
            return StageData(name, None, items)
    arr = _to_float(value, name)
    if arr.ndim == item_ndim:
        return StageData(name, arr, None)
    if arr.ndim == item_ndim + 1:
        if arr.shape[0] == 0:
            raise DimensionError(f"`{name}` is an empty sequence")
        return StageData(name, None, list(arr))
    raise DimensionError(f"`{name}` must be one {kind} ({item_ndim}-D) or a sequence of them "
                         f"({item_ndim + 1}-D); got shape {arr.shape}")


def _one(arr: F64, name: str, shape: tuple[int, ...], definite: str | None) -> F64:
    if len(shape) == 1:
        return as_vector(arr, name, shape[0])
    if definite is None:
        return as_matrix(arr, name, shape)  # type: ignore[arg-type]
    return as_symmetric(arr, name, shape[0], definite=definite)


def stacked(sd: StageData, length: int, shape: tuple[int, ...], definite: str | None = None) -> F64:
    """The validated ``(length, *shape)`` array of ``sd`` (a constant is validated once and repeated).

    ``definite`` (``"psd"``/``"pd"``) asks for symmetric matrices with that definiteness, checked for all
    stages at once; the first failing stage is reported by the scalar validators of
    :mod:`qpcontrol._validation`, with their messages, under its name (``R[3]``).

    Raises
    ------
    DimensionError, InputError, NonConvexError
    """
    if sd.items is None:
        assert sd.constant is not None
        one = _one(sd.constant, sd.name, shape, definite)
        try:
            return np.ascontiguousarray(np.broadcast_to(one, (length, *shape)))
        except MemoryError:
            raise InputError(f"`T` = {length} stages do not fit in memory: `{sd.name}` alone repeated over them needs "
                             f"{8.0 * length * one.size / 2**30:.3g} GiB") from None
    if len(sd.items) != length:
        raise DimensionError(f"`{sd.name}` must have {length} entries over its time range; got {len(sd.items)}")
    for t, item in enumerate(sd.items):
        if item.shape != shape:
            _one(item, sd.label(t), shape, definite)  # raises with the standard message
            raise DimensionError(f"`{sd.label(t)}` must have shape {shape}; got shape {item.shape}")
    arr = np.stack(sd.items)
    flat = arr.reshape(length, -1)
    bad = ~np.isfinite(flat).all(axis=1)
    if definite is not None:
        scale = np.maximum(1.0, np.abs(flat).max(axis=1, initial=0.0))
        with np.errstate(over="ignore", invalid="ignore"):  # a huge asymmetry overflows to inf: still "bad"
            asym = np.abs(arr - arr.transpose(0, 2, 1)).reshape(length, -1).max(axis=1, initial=0.0)
            bad |= asym > SYMMETRY_RTOL * scale
        if not bad.any():
            arr = 0.5 * arr + 0.5 * arr.transpose(0, 2, 1)  # without overflow
            if definite == "pd":
                try:
                    np.linalg.cholesky(arr)
                except np.linalg.LinAlgError:
                    bad[:] = True  # find the stage one by one below
            else:
                lam = np.linalg.eigvalsh(arr)
                bad |= lam[:, 0] < -PSD_RTOL * np.maximum(1.0, np.abs(lam).max(axis=1))
    for stage in np.nonzero(bad)[0].tolist():
        _one(arr[stage], sd.label(stage), shape, definite)  # raises for the first failing stage
    if bad.any():  # pragma: no cover - the scalar validators accept what the batched test rejected
        raise InputError(f"`{sd.name}`: stage {int(np.nonzero(bad)[0][0])} failed validation")
    return arr
