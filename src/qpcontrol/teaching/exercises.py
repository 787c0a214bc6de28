"""The exercises at the end of each notebook: an answer, a checker, feedback.

A notebook poses an exercise ("change this and predict", "derive and check") and ends its cell with
``check("6.2", answer)``.  The checker computes the truth **with its own code** -- numpy/scipy, sampling, exact
formulas written independently of the library's laws -- and compares:

* ``None`` (the default in every notebook) is "not answered yet": the feedback says what is asked, nothing fails;
* a number is compared within a stated relative tolerance; a choice (``True``/``False``, a word) exactly;
* a function is called on fresh random data and its result compared with the ground truth at round-off
  (``EXACT``); an exception it raises is a wrong answer, reported with its message.

:data:`qpcontrol.teaching.checkers.EXERCISES` lists every exercise (the checkers are in
:mod:`qpcontrol.teaching.checkers`); ``tests/test_exercises.py`` runs every reference solution through its
checker and shows that a plausible wrong answer (often the notes' uncorrected formula) is rejected.
"""

from __future__ import annotations

import html
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..tolerances import EXACT, Tolerance

__all__ = ["Exercise", "Feedback", "compare_choice", "compare_function", "compare_number"]


@dataclass(frozen=True)
class Feedback:
    """The result of checking one answer.

    Attributes
    ----------
    exercise : str
        The exercise's number, e.g. ``"6.2"``.
    correct : bool or None
        ``True`` or ``False``; ``None`` if no answer was given yet.
    message : str
        What was found (and, for a wrong answer, how far off it is).
    """

    exercise: str
    correct: bool | None
    message: str

    def __str__(self) -> str:
        mark = {True: "correct", False: "not yet right", None: "not answered yet"}[self.correct]
        return f"Exercise {self.exercise}: {mark}. {self.message}"

    def _repr_html_(self) -> str:
        color = {True: "#1a7f37", False: "#b35900", None: "#555555"}[self.correct]
        return f'<p style="color:{color}"><b>{html.escape(str(self).split(". ", 1)[0])}.</b> ' \
               f"{html.escape(self.message)}</p>"

    def __repr__(self) -> str:
        return str(self)


@dataclass(frozen=True)
class Exercise:
    """One exercise: its number, what is asked, and its checker.

    Attributes
    ----------
    number : str
        ``"N.k"``: notebook N, k-th exercise.
    asks : str
        One line: what the answer is (a number, a function with its signature, a choice).
    checker : callable
        ``checker(answer) -> (correct, message)``; never called with ``None``.
    """

    number: str
    asks: str
    checker: Callable[[Any], tuple[bool, str]]


def compare_number(answer, truth: float, rtol: float, what: str) -> tuple[bool, str]:
    """Compare a numerical answer with the truth, relatively.

    Parameters
    ----------
    answer : float
        The answer.
    truth : float
        The independently computed value.
    rtol : float
        Allowed relative deviation (a prediction need not have every digit).
    what : str
        Named in the message.

    Returns
    -------
    correct : bool
    message : str
    """
    try:
        value = float(answer)
    except (TypeError, ValueError):
        return False, f"{what}: expected a number, got {answer!r}"
    if not np.isfinite(value):
        return False, f"{what}: {value} is not finite"
    ok = abs(value - truth) <= rtol * max(abs(truth), np.finfo(float).tiny)
    return ok, f"{what}: you said {value:.6g}" + ("" if ok else f", which is off by {abs(value - truth):.3g}")


def compare_function(fn, cases, reference, what: str, tol: Tolerance = EXACT) -> tuple[bool, str]:
    """Call an answer function on each case and compare it with the reference at round-off.

    Parameters
    ----------
    fn : callable
        The answer.
    cases : iterable of tuple
        Positional arguments for ``fn`` and ``reference``.
    reference : callable
        The independent ground truth.
    what : str
        Named in the message.
    tol : Tolerance
        The comparison (``EXACT`` by default), relative to the largest entry of the reference.

    Returns
    -------
    correct : bool
    message : str
    """
    if not callable(fn):
        return False, f"{what}: expected a function, got {type(fn).__name__}"
    worst = 0.0
    for k, args in enumerate(cases):
        truth = np.asarray(reference(*args), dtype=float)
        try:
            got = np.asarray(fn(*args), dtype=float)
        except Exception as exc:  # a student's function may fail in any way: that is the answer's fault
            return False, f"{what}: your function raised {type(exc).__name__}: {exc} (test case {k + 1})"
        if got.shape != truth.shape:
            return False, f"{what}: result of shape {got.shape}, expected {truth.shape} (test case {k + 1})"
        scale = max(1.0, float(np.abs(truth).max(initial=0.0)))
        err = float(np.abs(got - truth).max(initial=0.0)) / scale
        worst = max(worst, err)
        if not np.isfinite(err) or err > tol.rtol:
            return False, f"{what}: relative error {err:.2e} on test case {k + 1}"
    return True, f"{what}: agrees with the ground truth on every test case (largest relative error {worst:.1e})"


def compare_choice(answer, truth, what: str) -> tuple[bool, str]:
    """Compare a choice (``True``/``False`` or a word, case-insensitive) with the truth.

    Parameters
    ----------
    answer : bool or str
        The answer.
    truth : bool or str
        The independently established answer.
    what : str
        Named in the message.

    Returns
    -------
    correct : bool
    message : str
    """
    norm = (lambda v: v.strip().lower()) if isinstance(truth, str) else bool
    if isinstance(truth, bool) and not isinstance(answer, (bool, np.bool_)):
        return False, f"{what}: answer True or False, got {answer!r}"
    if isinstance(truth, str) and not isinstance(answer, str):
        return False, f"{what}: answer with a word, got {answer!r}"
    ok = norm(answer) == norm(truth)
    return ok, f"{what}: you said {answer!r}" + ("" if ok else "; the computation says otherwise")
