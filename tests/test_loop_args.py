"""qp.loop's argument checks: a named error for each bad type, before anything is built (tester defect 10).

Ground truth: the documented types (``settings`` a dict of DAQP's settings, ``jit`` and ``allow_nonoptimal``
bools, a DAQP count an integer, a flag a bool, a tolerance a real number); values of the right type keep working.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import InputError
from qpcontrol.solvers import solver_tolerance
from .loop.boxes import clip_box_qp


def _qp():
    return clip_box_qp()[0]


@pytest.mark.parametrize("settings", [[1], "iter_limit=3", 3, ("iter_limit", 3)])
def test_settings_that_are_not_a_dict_are_refused_by_name(settings):
    with pytest.raises(InputError, match="`settings` must be a dict"):
        _qp().loop("daqp", settings=settings)


def test_settings_keys_must_be_names():
    with pytest.raises(InputError, match="setting names"):
        _qp().loop("daqp", settings={1: 2})


@pytest.mark.parametrize("name", ["jit", "allow_nonoptimal"])
@pytest.mark.parametrize("value", ["no", 0, 1, None, [True]])
def test_flags_must_be_bools(name, value):
    with pytest.raises(InputError, match=f"`{name}` must be True or False"):
        _qp().loop("daqp", **{name: value})


@pytest.mark.parametrize("value, want", [(1.5, "an integer"), (True, "an integer"), ("10", "an integer"),
                                         (np.float64(3.0), "an integer")])
def test_daqp_counts_must_be_integers_in_the_loop_and_the_general_path(value, want):
    qp = _qp()
    with pytest.raises(InputError, match=f"'iter_limit' must be {want}"):
        qp.loop("daqp", settings={"iter_limit": value})
    with pytest.raises(InputError, match=f"'iter_limit' must be {want}"):
        qp.solve("daqp", iter_limit=value)


@pytest.mark.parametrize("name, value, want", [("primal_tol", True, "a real number"), ("primal_tol", "1e-6", "a real number"),
                                               ("is_avi", 1, "a bool")])
def test_daqp_tolerances_and_flags_of_the_wrong_type(name, value, want):
    with pytest.raises(InputError, match=f"'{name}' must be {want}"):
        _qp().loop("daqp", settings={name: value})


def test_values_of_the_right_type_still_loop():
    loop = _qp().loop("daqp", settings={"iter_limit": np.int64(50), "fval_bound": 10**6, "is_avi": False},
                      jit=np.False_, allow_nonoptimal=False)
    s = loop.step()
    # clip(c, -1, 1): the box's exact minimiser
    assert np.abs(s.x - [0.5, 1.0, -1.0]).max() <= solver_tolerance("daqp").atol
    assert loop.info["jit"] == "not asked (jit=False)"
    loop.close()


def test_a_modelling_symbol_as_a_value_is_named():
    """loop.step(c=<Parameter of another problem>) said 'dtype object'; it now says a symbol was passed."""
    other, _, c_other = clip_box_qp()
    with _qp().loop("daqp") as loop:
        with pytest.raises(InputError, match="got a Parameter 'c' .*modelling symbol"):
            loop.step(c=c_other)
        with pytest.raises(InputError, match="real numeric data; got dtype object"):
            loop.step(c=np.array([object()] * 3))
        assert np.array_equal(loop.values["c"], [0.5, 2.0, -3.0])  # nothing changed
