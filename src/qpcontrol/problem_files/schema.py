r"""The problem-file schema, written once as data: every key's type, shape rule, default, meaning and example.

Validation (:func:`validate_table`), the documentation ``docs/problem-files.md``
(:mod:`qpcontrol.problem_files.docgen`) and the templates of ``qpcontrol new``
all come from these tables.  A :class:`Key` states

* its **type**: ``str``, ``int``, ``float``, ``bool``, ``list[str]``, ``list[int]``, ``vector``,
  ``matrix``, ``weight`` (a scalar meaning a multiple of the identity, or a matrix), ``table``
  (nested keys), ``tables`` (an array of tables, ``[[data.tasks]]``) or ``robot`` (a name among
  its choices, or a table of its keys: ``{urdf = ..., tip = ...}``);
* a **shape rule** in symbols (``("n", "m")``): the first key that meets a symbol binds it, every
  later key must agree, and a message names both sources
  ("`data.B` must have shape (4, m) (n = 4 from data.A); got (3, 2)");
* for matrices, an optional time axis (``over="T"`` or ``"T+1"``): one matrix for every step, or
  a stack of them;
* whether a matrix must be symmetric positive (semi)definite (``definite``).

Unknown keys are rejected with the closest names (``difflib``), so a typo is never ignored.
Every error is a :class:`~qpcontrol.exceptions.ProblemFileError` whose message starts with
``<file>: <key path>:``.  This module imports nothing heavier than numpy.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..exceptions import ProblemFileError
from ..tolerances import TIER_NAMES

__all__ = ["Key", "REQUIRED", "TOP_KEYS", "EXPECTED_KEYS", "KNOWN_ISSUE_KEYS", "Dims", "validate_table", "fail",
           "check_sides"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: marker default of a key that must be given.
REQUIRED: Any = _Required()

_TYPES = ("str", "int", "float", "bool", "list[str]", "list[int]", "vector", "matrix", "weight", "table", "tables",
          "robot")


@dataclass(frozen=True)
class Key:
    """One key of a problem file (module docstring).

    Attributes
    ----------
    name : str
    type : str
        One of ``str, int, float, bool, list[str], list[int], vector, matrix, weight, table, tables, robot``.
    meaning : str
        One sentence for the documentation and the template.
    example : str
        A TOML literal (what a template writes), e.g. ``"[[1.0, 0.1], [0.0, 1.0]]"``.
    default : Any
        :data:`REQUIRED`, ``None`` (optional, absent) or a value.
    shape : tuple of str or int, optional
        Shape rule of a vector/matrix/weight in symbols (``("n", "n")``); ``"*"`` is any length.
    over : str, optional
        Optional leading time axis of a vector/matrix: ``"T"`` or ``"T+1"``.
    definite : {"pd", "psd"}, optional
        Required definiteness of a (stack of) square matrices.
    finite : bool
        False allows ``inf``/``-inf`` entries (bounds); NaN is never allowed.
    choices : tuple of str, optional
    keys : tuple of Key
        Nested keys of a ``table`` or ``tables``.
    minimum : float, optional
        Smallest allowed value of an ``int``/``float`` (inclusive), or of a ``weight`` scalar.
    maximum : float, optional
        Largest allowed value of an ``int``/``float`` (inclusive): the stated bound of a generated size, so
        that a file cannot ask for arrays this machine cannot allocate or a horizon that never finishes.
    generated : bool
        May be left to the file's ``data.random`` table (documentation; the generator supplies it).
    binds : str, optional
        For an ``int``: the shape symbol its value binds (``T = 20`` binds ``T``).
    in_template : bool
        An optional key that ``qpcontrol new`` writes active (not commented out).
    """

    name: str
    type: str
    meaning: str
    example: str
    default: Any = REQUIRED
    shape: tuple[str | int, ...] | None = None
    over: str | None = None
    definite: str | None = None
    finite: bool = True
    choices: tuple[str, ...] | None = None
    keys: tuple[Key, ...] = field(default_factory=tuple)
    minimum: float | None = None
    maximum: float | None = None
    generated: bool = False
    binds: str | None = None
    in_template: bool = False

    def __post_init__(self) -> None:
        if self.type not in _TYPES:
            raise ValueError(f"schema key {self.name!r}: unknown type {self.type!r}")

    @property
    def required(self) -> bool:
        """True if the key must be given."""
        return self.default is REQUIRED


#: the longest solve a timeout may allow, seconds (one day; beyond it the worker pool's wait overflows)
MAX_TIMEOUT = 86400.0


def fail(file: str, path: str, what: str) -> ProblemFileError:
    """The one error of a bad problem file: ``<file>: <path>: <what>``."""
    return ProblemFileError(f"{file}: {path}: {what}" if path else f"{file}: {what}")


def _at(index: tuple[int, ...]) -> str:
    return "".join(f"[{int(i)}]" for i in index)


def check_sides(file: str, table: dict[str, Any] | None, lower: str, upper: str, where: str = "data") -> None:
    """Refuse a pair of sides that no point satisfies: a lower side ``+inf``, an upper side ``-inf``, lower > upper.

    ``lower``/``upper`` are keys of ``table`` (either may be absent); the error names ``where.key[i]``.

    Raises
    ------
    ProblemFileError
        ``<file>: <where>.<lower>[i]: ...`` for the first offending entry.
    """
    if table is None:
        return
    lo, hi = table.get(lower), table.get(upper)
    for key, side, bad, word in ((lower, lo, np.inf, "lower"), (upper, hi, -np.inf, "upper")):
        if side is not None and np.any(np.asarray(side) == bad):
            i = tuple(np.argwhere(np.asarray(side) == bad)[0])
            got, none = ("+inf", "-inf") if bad > 0 else ("-inf", "+inf")
            raise fail(file, f"{where}.{key}{_at(i)}", f"is {got}: a {word} side may be {none} (none), not {got} "
                       "(no point satisfies it)")
    if lo is None or hi is None:
        return
    a, b = np.broadcast_arrays(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    over = np.argwhere(a > b)
    if over.size:
        i = tuple(over[0])
        raise fail(file, f"{where}.{lower}{_at(i)}", f"{a[i]:.6g} exceeds {where}.{upper}{_at(i)} = {b[i]:.6g} "
                   f"(lower side above upper side: no point satisfies it; {len(over)} such entr"
                   f"{'y' if len(over) == 1 else 'ies'})")


class Dims:
    """The symbol bindings of one file (``n = 4 from data.A``) for the shape rules."""

    def __init__(self) -> None:
        self.values: dict[str, int] = {}
        self.sources: dict[str, str] = {}

    def bind(self, symbol: str, value: int, source: str) -> None:
        """Bind ``symbol`` to ``value`` (first source wins)."""
        if symbol not in self.values:
            self.values[symbol] = int(value)
            self.sources[symbol] = source

    def resolve(self, rule: str | int) -> int | None:
        """The value of ``rule`` (``3``, ``"n"``, ``"T+1"``), or None while unbound."""
        if isinstance(rule, int):
            return rule
        if rule == "*":
            return None
        base, _, off = rule.partition("+")
        v = self.values.get(base)
        return None if v is None else v + (int(off) if off else 0)

    def describe(self, rules: tuple[str | int, ...]) -> tuple[str, str]:
        """``("(4, m)", "n = 4 from data.A")``: the rule with known values filled in, and their sources."""
        shown, why = [], []
        for r in rules:
            v = self.resolve(r)
            shown.append(str(r) if v is None else str(v))
            if isinstance(r, str) and r != "*" and v is not None:
                base = r.partition("+")[0]
                note = f"{base} = {self.values[base]} from {self.sources[base]}"
                if note not in why:
                    why.append(note)
        return "(" + ", ".join(shown) + ("," if len(shown) == 1 else "") + ")", "; ".join(why)


# ----------------------------------------------------------------------------------- scalars
def _type_name(v: Any) -> str:
    if isinstance(v, bool):
        return f"the boolean {str(v).lower()}"
    if isinstance(v, str):
        return f"the string {v!r}"
    if isinstance(v, (int, float)):
        return f"the number {v!r}"
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "an array"
    return type(v).__name__


def _scalar(key: Key, v: Any, file: str, path: str) -> Any:
    t = key.type
    if t == "str" and isinstance(v, str):
        if key.choices is not None and v not in key.choices:
            near = difflib.get_close_matches(v, key.choices, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise fail(file, path, f"unknown value {v!r}{hint}; expected one of {list(key.choices)}")
        return v
    if t == "bool" and isinstance(v, bool):
        return v
    if t == "int" and isinstance(v, int) and not isinstance(v, bool):
        out: Any = v
    elif t == "float" and isinstance(v, (int, float)) and not isinstance(v, bool):
        if not np.isfinite(v):
            raise fail(file, path, f"expected a finite number; got {v!r}")
        out = float(v)
    elif t in ("list[str]", "list[int]") and isinstance(v, list):
        want = str if t == "list[str]" else int
        for i, item in enumerate(v):
            if not isinstance(item, want) or isinstance(item, bool):
                raise fail(file, f"{path}[{i}]", f"expected {'a string' if want is str else 'an integer'}; "
                           f"got {_type_name(item)}")
        if key.choices is not None:
            for i, item in enumerate(v):
                _scalar(Key(key.name, "str", "", "", choices=key.choices), item, file, f"{path}[{i}]")
        return list(v)
    else:
        article = {"str": "a string", "int": "an integer", "float": "a number", "bool": "a boolean (true/false)",
                   "list[str]": "an array of strings", "list[int]": "an array of integers"}[t]
        raise fail(file, path, f"expected {article}; got {_type_name(v)}")
    if key.minimum is not None and out < key.minimum:
        raise fail(file, path, f"must be >= {key.minimum:g}; got {out!r}")
    if key.maximum is not None and out > key.maximum:
        why = " (the largest size a problem file may generate)" if t == "int" else ""
        raise fail(file, path, f"must be <= {key.maximum:g}{why}; got {out!r}")
    return out


# ------------------------------------------------------------------------------------ arrays
def _numeric(v: Any, file: str, path: str) -> np.ndarray:
    """A TOML number or (nested) array as a float array; ragged rows and non-numbers named."""
    def shape_of(x: Any, where: str) -> tuple[int, ...]:
        if isinstance(x, bool) or isinstance(x, (str, dict)):
            raise fail(file, path, f"non-numeric entry at {where or 'top level'} ({_type_name(x)})")
        if isinstance(x, (int, float)):
            return ()
        if isinstance(x, np.ndarray):
            if not np.issubdtype(x.dtype, np.number) or np.iscomplexobj(x):
                raise fail(file, path, f"expected real numeric data; got dtype {x.dtype}")
            return tuple(x.shape)
        if isinstance(x, list):
            if not x:
                return (0,)
            subs = [shape_of(item, f"{where}[{i}]") for i, item in enumerate(x)]
            if len(set(subs)) != 1:
                lengths = ", ".join(str(s[0]) if s else "scalar" for s in subs)
                raise fail(file, path, f"expected a numeric matrix; got ragged rows (lengths {lengths})")
            return (len(x), *subs[0])
        raise fail(file, path, f"expected numeric data; got {_type_name(x)}")

    shape_of(v, "")
    arr = np.array(v, dtype=np.float64)
    if np.isnan(arr).any():
        idx = ", ".join(str(int(i)) for i in np.argwhere(np.isnan(arr))[0])
        raise fail(file, f"{path}[{idx}]" if idx else path, "is NaN; expected a number")
    return arr


def _check_finite(key: Key, arr: np.ndarray, file: str, path: str) -> None:
    if key.finite and not np.all(np.isfinite(arr)):
        idx = ", ".join(str(int(i)) for i in np.argwhere(~np.isfinite(arr))[0])
        raise fail(file, f"{path}[{idx}]" if idx else path, f"is {arr[~np.isfinite(arr)][0]}; expected a finite number")


def _shaped(key: Key, arr: np.ndarray, dims: Dims, file: str, path: str) -> np.ndarray:
    """Check ``arr`` against the key's shape rule (binding new symbols) and return it."""
    rules = key.shape or ()
    if key.type == "weight" and arr.ndim == 0:
        if key.minimum is not None and arr < key.minimum:
            raise fail(file, path, f"must be >= {key.minimum:g}; got {float(arr)!r}")
        size = dims.resolve(rules[0]) if rules else None
        if size is None and rules and rules[0] == "*":
            return arr  # sized later by its kind (a task's weight takes its Jacobian's rows)
        if size is None:
            raise fail(file, path, f"a scalar weight needs the size {rules[0]!r} known from another key")
        return float(arr) * np.eye(size)
    if key.type == "vector" and arr.ndim == 2 and 1 in arr.shape and key.over is None:
        arr = arr.reshape(-1)
    ndim = len(rules)
    over_sym = key.over
    if over_sym is not None and arr.ndim == ndim + 1:
        full_rules: tuple[str | int, ...] = (over_sym, *rules)
    else:
        full_rules = rules
    shown, why = dims.describe(full_rules)
    alt = ""
    if over_sym is not None:
        s1, _ = dims.describe(rules)
        s2, why = dims.describe((over_sym, *rules))
        alt = f"{s1} or {s2}"
    want = alt or shown
    if arr.ndim != len(full_rules):
        extra = f" ({why})" if why else ""
        raise fail(file, path, f"must have shape {want}{extra}; got {tuple(arr.shape)}")
    for axis, rule in enumerate(full_rules):
        v = dims.resolve(rule)
        if v is not None and v != arr.shape[axis]:
            extra = f" ({why})" if why else ""
            raise fail(file, path, f"must have shape {want}{extra}; got {tuple(arr.shape)}")
    for axis, rule in enumerate(full_rules):
        if rule == "*":
            continue
        if isinstance(rule, str) and "+" not in rule:
            dims.bind(rule, arr.shape[axis], path)
        elif isinstance(rule, str):
            base, _, off = rule.partition("+")
            dims.bind(base, arr.shape[axis] - int(off), path)
    if any(s == 0 for s in arr.shape):
        raise fail(file, path, f"must not be empty; got shape {tuple(arr.shape)}")
    return arr


def _definite(key: Key, arr: np.ndarray, file: str, path: str) -> None:
    from ..tolerances import PSD_RTOL, SYMMETRY_RTOL

    mats = arr if arr.ndim == 3 else arr[None]
    for t, M in enumerate(mats):
        where = f"{path}[{t}]" if arr.ndim == 3 else path
        if M.shape[0] != M.shape[1]:
            raise fail(file, where, f"must be a square matrix; got shape {M.shape}")
        scale = max(1.0, float(np.max(np.abs(M))))
        if float(np.max(np.abs(M - M.T))) > SYMMETRY_RTOL * scale:
            i, j = np.unravel_index(int(np.argmax(np.abs(M - M.T))), M.shape)
            raise fail(file, where, f"must be a symmetric {M.shape} matrix; got [{i}][{j}] = {M[i, j]:.6g} "
                       f"but [{j}][{i}] = {M[j, i]:.6g}")
        lam = float(np.linalg.eigvalsh(0.5 * M + 0.5 * M.T)[0])  # M + M.T would overflow near 1e308
        kind = "positive definite" if key.definite == "pd" else "positive semidefinite"
        bad = lam <= PSD_RTOL * scale if key.definite == "pd" else lam < -PSD_RTOL * scale
        if bad:
            raise fail(file, where, f"must be a symmetric {kind} {M.shape} matrix; its smallest eigenvalue is {lam:.3g}")


def _array(key: Key, v: Any, dims: Dims, file: str, path: str) -> np.ndarray:
    arr = _numeric(v, file, path)
    _check_finite(key, arr, file, path)
    arr = _shaped(key, arr, dims, file, path)
    if key.definite is not None and arr.ndim == 0:
        if not (arr > 0 if key.definite == "pd" else arr >= 0):
            kind = "positive" if key.definite == "pd" else "non-negative"
            raise fail(file, path, f"must be {kind} (a multiple of I); got {float(arr)!r}")
    elif key.definite is not None:
        _definite(key, arr, file, path)
    return arr


# ------------------------------------------------------------------------------------ tables
def validate_table(keys: tuple[Key, ...], raw: Any, file: str, path: str, dims: Dims, *,
                   extra: Callable[[str], bool] | None = None) -> dict[str, Any]:
    """Validate one TOML table against ``keys``; return the values with defaults filled in.

    Parameters
    ----------
    keys : tuple of Key
    raw : dict
        The parsed TOML table.
    file, path : str
        For messages: the file and the key path of this table (``"data"``, ``"data.tasks[1]"``).
    dims : Dims
        Symbol bindings shared across the file (updated in place).
    extra : callable, optional
        Accepts additional key names (none by default).

    Raises
    ------
    ProblemFileError
        For an unknown or missing key, a wrong type, shape or definiteness; the message names the
        file, the key path and what was expected.
    """
    if not isinstance(raw, dict):
        raise fail(file, path, f"expected a table; got {_type_name(raw)}")
    names = [k.name for k in keys]
    for name in raw:
        if name not in names and not (extra and extra(name)):
            near = difflib.get_close_matches(name, names, n=1, cutoff=0.6)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            where = f"{path}.{name}" if path else name
            raise fail(file, where, f"unknown key{hint}; expected one of {names}")
    out: dict[str, Any] = {}
    for key in keys:
        where = f"{path}.{key.name}" if path else key.name
        if key.name not in raw:
            if key.required:
                raise fail(file, where, f"missing required key ({key.meaning})")
            if key.default is not REQUIRED and key.default is not None:
                out[key.name] = key.default
            continue
        out[key.name] = validate_value(key, raw[key.name], file, where, dims)
    return out


def validate_value(key: Key, v: Any, file: str, where: str, dims: Dims) -> Any:
    """Validate one value against its key (see :func:`validate_table`)."""
    if key.type == "table" or (key.type == "robot" and isinstance(v, dict)):
        return validate_table(key.keys, v, file, where, dims)
    if key.type == "robot":
        if not isinstance(v, str):
            raise fail(file, where, f"expected a robot name or a table {{urdf = ...}}; got {_type_name(v)}")
        return _scalar(Key(key.name, "str", key.meaning, key.example, choices=key.choices), v, file, where)
    if key.type == "tables":
        if isinstance(v, dict):
            v = [v]
        if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
            raise fail(file, where, f"expected an array of tables ([[{where}]]); got {_type_name(v)}")
        if not v:
            raise fail(file, where, "expected at least one entry")
        return [validate_table(key.keys, t, file, f"{where}[{i}]", dims) for i, t in enumerate(v)]
    if key.type in ("vector", "matrix", "weight"):
        return _array(key, v, dims, file, where)
    out = _scalar(key, v, file, where)
    if key.binds is not None:
        dims.bind(key.binds, out, where)
    return out


# -------------------------------------------------------------------- the file's own keys
#: keys of the ``[expected]`` table.
EXPECTED_KEYS: tuple[Key, ...] = (
    Key("status", "str", "the status every solver must report", '"optimal"', default="optimal",
        choices=("optimal", "infeasible", "unbounded")),
    Key("objective", "float", "the optimal objective (a literal that pins regressions; the closed form is "
        "always computed too)", "-99.96", default=None),
    Key("x", "vector", "the optimal point of a `qp` problem (only where it is unique)", "[2.0, 0.0]",
        default=None, shape=("n",)),
)

#: keys of one ``[[known_issues]]`` entry: an expected failure kept as data, never hidden.
KNOWN_ISSUE_KEYS: tuple[Key, ...] = (
    Key("solver", "str", "the solver that is known to fail on this problem", '"casadi:qpoases"'),
    Key("reason", "str", "why, with a link to the issue", '"stalls at its iteration limit (see issue 12)"'),
)

#: top-level keys of every problem file (``data`` is filled in per kind by the registry).
TOP_KEYS: tuple[Key, ...] = (
    Key("kind", "str", "which law or problem class the file poses (see the kinds below)", '"lqg"'),
    Key("description", "str", "one line for a person", '"six-mass chain, T = 30"', default=""),
    Key("seed_equations", "list[int]", "the equations of the seed notes the problem exercises", "[17, 24, 26, 27]",
        default=[]),
    Key("solvers", "list[str]", "restrict to these solvers (default: every installed solver that can take "
        "the problem)", '["osqp", "clarabel"]', default=None),
    Key("tolerance", "str", "compare every solver at this tier instead of its own (a tier name, never a number)",
        '"mid"', default=None, choices=TIER_NAMES),
    Key("timeout", "float", "seconds one solve may take before it is stopped and reported as `timeout`",
        "60.0", default=None, minimum=0.001, maximum=MAX_TIMEOUT),
    Key("data", "table", "the problem's data; its keys depend on the kind (see each kind below)", "",
        default=None),
    Key("expected", "table", "what the solvers must report", "", default=None, keys=EXPECTED_KEYS),
    Key("known_issues", "tables", "solvers known to fail here: reported, never counted as disagreement", "",
        default=None, keys=KNOWN_ISSUE_KEYS),
)


def regular(file: str, path: Path, key: str, written: str) -> None:
    """Refuse ``path`` if it exists and is neither a regular file nor a folder (reading a FIFO blocks for ever)."""
    if path.exists() and not path.is_file() and not path.is_dir():
        raise fail(file, key, f"expected a regular file; {written!r} is a FIFO, socket or device")
