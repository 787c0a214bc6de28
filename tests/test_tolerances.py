"""The tolerance table is the only place numbers live; tiers are ordered and looked up by name."""

import pytest

from qpcontrol.exceptions import UnknownNameError
from qpcontrol.tolerances import EXACT, HIGH, LOW, MID, tier


def test_tiers_are_ordered_and_named():
    assert EXACT.rtol < HIGH.rtol < MID.rtol < LOW.rtol
    assert tier("high") is HIGH and tier("mid") is MID


def test_unknown_tier_lists_the_valid_ones():
    with pytest.raises(UnknownNameError, match="exact.*high.*low.*mid"):
        tier("ultra")
