"""CasADi SX functions compiled to machine code (_casadi_jit.py): the same numbers, bit for bit, or none at all.

Ground truth: the interpreted function (CasADi's own virtual machine) on the same inputs.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from qpcontrol._casadi_jit import compiled, jit_available

casadi = pytest.importorskip("casadi")
needs_jit = pytest.mark.skipif(not jit_available(), reason="no working C compiler here")


def _function():
    ca = casadi
    x, y = ca.SX.sym("x", 5), ca.SX.sym("y", 2, 3)
    out = ca.vertcat(ca.sin(x) * x[0] / (x[1] - 1), ca.fmax(x, 0.25), ca.if_else(x > 0, x, -2 * x),
                     ca.sum1(ca.fabs(ca.vec(y))), ca.mmax(ca.vec(y @ y.T)), 0.1 * x[2] + 0.2 * x[3] + 0.3 * x[4])
    return ca.Function("probe", [x, y], [out, y.T @ y])


@needs_jit
def test_the_compiled_twin_gives_the_interpreters_numbers_bit_for_bit(rng):
    f = _function()
    g = compiled(f)
    assert g is not None and g.n_in() == 2 and g.name_out() == f.name_out()
    specials = [np.inf, -np.inf, np.nan, 0.0, 1.0, 1e308, -1e-308]
    for k in range(200):
        x = rng.standard_normal(5) * 10.0 ** rng.integers(-3, 4)
        y = rng.standard_normal((2, 3))
        if k % 4 == 0:
            x[rng.integers(5)] = specials[k // 4 % len(specials)]
        want = [np.asarray(o) for o in f(x, y)]
        got = [np.asarray(o) for o in g(x, y)]
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)  # NaN where the interpreter gives NaN, every other bit the same


@needs_jit
def test_the_same_function_compiles_once():
    assert compiled(_function()) is compiled(_function())


@pytest.mark.parametrize("env", [{"QPCONTROL_JIT": "0"}, {"QPCONTROL_CC": "/nonexistent/cc"}])
def test_without_a_compiler_nothing_is_compiled(env):
    code = ("import casadi as ca; from qpcontrol._casadi_jit import compiled, jit_available, _STATE; "
            "x = ca.SX.sym('x'); print(jit_available(), compiled(ca.Function('f', [x], [x])) is None, _STATE['reason'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, **env}).stdout.split()
    assert out[:2] == ["False", "True"] and len(out) > 2  # and a reason is kept
