"""Read and validate problem files (TOML, the standard library's ``tomllib``) into :class:`ProblemSpec` records.

Everything a file says is checked here, before any solver runs: malformed TOML is reported
as ``<file>:<line>:<col>: <parser message>``, and every other error names ``<file>: <key path>``
and what was expected (:mod:`qpcontrol.problem_files.schema`).  A ``data.file = "x.npz"`` entry
adds the arrays of that archive (beside the TOML file) as data keys.  A ``data.random`` table is
run through its kind's generator with the file's seed at load time, so generated data is
validated like written data.
"""

from __future__ import annotations

import hashlib
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import ProblemFileError
from .kinds import Kind, get_kind
from .schema import TOP_KEYS, Dims, fail, regular, validate_table, validate_value

__all__ = ["ProblemSpec", "load_problem", "load_text", "expand_paths", "resolve_data"]

#: the seed notes number their equations (1)..(96); ``seed_equations`` entries must be among them.
LAST_SEED_EQUATION = 96


@dataclass(frozen=True)
class ProblemSpec:
    """One validated problem file; plain data, picklable, so it travels to worker processes and clusters.

    Attributes
    ----------
    path : str
        The file as the user named it (used in every message and record).
    kind : str
    description : str
    seed_equations : list of int
    solvers : list of str or None
        The file's restriction (None: every capable solver).
    tolerance : str or None
        A tier name overriding each solver's own tier.
    timeout : float or None
    expected : dict
        ``status`` (always), ``objective`` and ``x`` where given.
    known_issues : dict of str to str
        Solver name to the reason it is known to fail here.
    raw_data : dict
        The ``[data]`` table as written, with ``.npz`` arrays merged in (for re-generation per seed).
    seed : int or None
        The seed of ``data.random`` (None: the file has no generated data).
    digest : str
        SHA-1 of the file's bytes (and its archive's and its URDF's), the key of per-process caches.
    """

    path: str
    kind: str
    description: str
    seed_equations: list[int]
    solvers: list[str] | None
    tolerance: str | None
    timeout: float | None
    expected: dict[str, Any]
    known_issues: dict[str, str]
    raw_data: dict[str, Any] = field(repr=False)
    seed: int | None = None
    digest: str = ""

    def with_seed(self, seed: int | None) -> ProblemSpec:
        """The same problem with its ``data.random`` generated from ``seed`` (unchanged without generated data)."""
        if self.seed is None or seed is None:
            return self
        return replace(self, seed=int(seed))


def _toml_error(file: str, exc: tomllib.TOMLDecodeError) -> ProblemFileError:
    msg = str(exc)
    m = re.search(r"\s*\(at line (\d+), column (\d+)\)\s*$", msg)
    if m:
        return ProblemFileError(f"{file}:{m.group(1)}:{m.group(2)}: {msg[:m.start()]}")
    m = re.search(r"\s*\(at end of document\)\s*$", msg)
    if m:
        lines = getattr(exc, "doc", "").count("\n") + 1
        return ProblemFileError(f"{file}:{lines}:1: {msg[:m.start()]} (at end of document)")
    return ProblemFileError(f"{file}: {msg}")


def confined(file: str, base: Path, name: str, key: str, what: str) -> Path:
    """``base / name`` if it names a file inside the problem file's folder ``base``; else a :class:`ProblemFileError`.

    Absolute paths, ``..`` components and links that lead out of the folder are refused: a problem
    file describes its own data, and loading it reads nothing elsewhere on the machine.
    """
    rel = Path(name)
    inside = not rel.is_absolute() and ".." not in rel.parts and name.strip() != ""
    if inside:
        root = base.resolve()
        inside = (root / rel).resolve().is_relative_to(root)
    if not inside:
        raise fail(file, key, f"expected {what} in the problem file's folder or below it (a relative path "
                   f"without '..'); got {name!r}")
    regular(file, base / rel, key, name)
    return base / rel


def _merge_npz(file: str, base: Path, data: dict[str, Any]) -> tuple[dict[str, Any], bytes]:
    name = data.get("file")
    if name is None:
        return data, b""
    if not isinstance(name, str):
        raise fail(file, "data.file", f"expected the name of an .npz archive beside the file; got {name!r}")
    arc = confined(file, base, name, "data.file", "an .npz archive")
    try:
        blob = arc.read_bytes()
        with np.load(arc, allow_pickle=False) as npz:
            arrays = {k: np.array(npz[k]) for k in npz.files}
    except OSError as exc:
        raise fail(file, "data.file", f"cannot read {arc}: {exc.strerror or exc}") from None
    except ValueError:  # numpy's own message suggests allow_pickle=True: never for a file from elsewhere
        raise fail(file, "data.file", f"{name!r} is not an .npz archive of numeric arrays (numpy's np.savez "
                   "writes one; object arrays and pickles are refused)") from None
    out = dict(data)
    for k, v in arrays.items():
        if k in out:
            raise fail(file, f"data.{k}", f"given both inline and in {name}")
        out[k] = v
    return out, blob


def resolve_data(kind: Kind, spec_path: str, raw: dict[str, Any], seed: int | None) -> dict[str, Any]:
    """The validated data of one problem: written keys, archive arrays, a named model's and generated keys.

    ``seed`` replaces the seed of ``data.random`` (None: the file's own).

    Raises
    ------
    ProblemFileError
        As :func:`qpcontrol.problem_files.schema.validate_table`, and for a key given both in the
        file and by its ``data.model``.
    """
    keys = {k.name: k for k in kind.data_keys}
    produced: dict[str, Any] = {}
    rnd = None
    if raw.get("random") is not None and "random" in keys:
        rnd = validate_value(keys["random"], raw["random"], spec_path, "data.random", Dims())
        if seed is not None:
            rnd["seed"] = int(seed)
        assert kind.generate is not None
        produced.update(kind.generate(rnd, np.random.default_rng(rnd["seed"])))
        for name in produced:
            if name in raw and name in keys:
                raise fail(spec_path, f"data.{name}", "given both here and by data.random (which generates it); "
                           "give one of them")
    if raw.get("model") is not None and kind.expand is not None and "model" in keys:
        model = validate_value(keys["model"], raw["model"], spec_path, "data.model", Dims())
        by_model = kind.expand(model, raw)
        for name in by_model:
            if name in raw:
                raise fail(spec_path, f"data.{name}", "given both here and by data.model; give one of them")
        produced.update(by_model)
    private = {k: v for k, v in produced.items() if k.startswith("_")}  # a generator's own values (a planted x)
    produced = {k: v for k, v in produced.items() if k in keys}
    merged = {**produced, **{k: v for k, v in raw.items() if k != "random"}}
    out = validate_table(tuple(k for k in kind.data_keys if k.name != "random"), merged, spec_path, "data", Dims())
    if rnd is not None:
        out["random"] = rnd
        out.update(private)
    return kind.finish(out, spec_path) if kind.finish else out


def load_text(text: str, path: str = "<string>", base: Path | None = None, blob: bytes = b"") -> ProblemSpec:
    """Validate the TOML ``text`` of a problem file called ``path``.

    Raises
    ------
    ProblemFileError
        For malformed TOML (``file:line:col``), an unknown kind, an unknown/missing key, a wrong type,
        shape or definiteness, an unknown solver.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _toml_error(path, exc) from None
    raw_data = doc.pop("data", None)
    if "kind" not in doc:
        raise fail(path, "kind", "missing required key (which law or problem class the file poses)")
    if not isinstance(doc["kind"], str):
        raise fail(path, "kind", f"expected a string; got {doc['kind']!r}")
    kind = get_kind(doc["kind"], path)
    top = validate_table(TOP_KEYS, doc, path, "", Dims())
    if raw_data is None:
        raise fail(path, "data", f"missing required table [data] (the data of a {kind.name!r} problem)")
    if not isinstance(raw_data, dict):
        raise fail(path, "data", "expected a table [data]")
    raw_data, npz_blob = _merge_npz(path, base or Path("."), raw_data)
    data = resolve_data(kind, path, raw_data, None)
    solvers = top.get("solvers")
    if solvers is not None:
        _check_solvers(path, solvers)
    issues = {i["solver"]: i["reason"] for i in top.get("known_issues") or []}
    if issues:
        _check_solvers(path, list(issues), "known_issues")
    for i, eq in enumerate(top.get("seed_equations", [])):
        if not 1 <= eq <= LAST_SEED_EQUATION:
            raise fail(path, f"seed_equations[{i}]",
                       f"must be an equation number of the seed notes, 1..{LAST_SEED_EQUATION}; got {eq}")
    expected = dict(top.get("expected") or {"status": "optimal"})
    if expected.get("x") is not None and not kind.literal_x:
        raise fail(path, "expected.x", f"a {kind.name!r} problem is compared with its closed form, so a literal x "
                   "would never be checked (only a 'qp' problem checks one); remove it, or pin expected.objective")
    seed = data["random"]["seed"] if "random" in data else None
    urdf = getattr(data.get("robot"), "digest", "")  # a robot = {urdf = ...}: the URDF's SHA-1 (robots.py)
    digest = hashlib.sha1(text.encode() + blob + npz_blob + urdf.encode()).hexdigest()
    return ProblemSpec(path=path, kind=kind.name, description=top.get("description", ""),
                       seed_equations=top.get("seed_equations", []), solvers=solvers,
                       tolerance=top.get("tolerance"), timeout=top.get("timeout"), expected=expected,
                       known_issues=issues, raw_data=raw_data, seed=seed, digest=digest)


def _check_solvers(path: str, names: list[str], where: str = "solvers") -> None:
    """Every name must be a backend the registry knows (a typo is an error).

    One not installed here is allowed: a file describes the problem, and the check skips what this machine lacks.
    """
    import difflib

    from ..solvers.registry import registered_solvers

    known = registered_solvers()
    for i, name in enumerate(names):
        if name not in known:
            near = difflib.get_close_matches(name, known, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise fail(path, f"{where}[{i}]", f"unknown solver {name!r}{hint}; known solvers: {known}")


def load_problem(path: str | Path) -> ProblemSpec:
    """Read and validate one problem file.

    Raises
    ------
    ProblemFileError
        If the file cannot be read or is invalid (see :func:`load_text`).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ProblemFileError(f"{path}: cannot read the file: it is not UTF-8 text (TOML files are UTF-8): "
                               f"{exc}") from None
    except OSError as exc:
        raise ProblemFileError(f"{path}: cannot read the file: {exc.strerror or exc}") from None
    return load_text(text, str(path), p.parent)


def expand_paths(paths: list[str]) -> list[Path]:
    """Files and folders to problem files: folders give their ``**/*.toml``, sorted.

    Raises
    ------
    ProblemFileError
        For a path that does not exist or a folder without problem files.
    """
    out: list[Path] = []
    for s in paths:
        p = Path(s)
        if p.is_dir():
            found = sorted(p.rglob("*.toml"))
            if not found:
                raise ProblemFileError(f"{s}: no problem files (*.toml) in this folder")
            out.extend(found)
        elif p.exists():
            out.append(p)
        else:
            raise ProblemFileError(f"{s}: no such file or folder")
    return out
