"""Numbers in calibration messages read the same on every machine (issue 9, section 1)."""

import math

from hypothesis import given
from hypothesis import strategies as st

from calibration.text import fixed


def test_a_rounding_minus_sign_is_dropped():
    assert fixed(-0.0001) == "0.00"
    assert fixed(-0.0) == "0.00"
    assert fixed(-1e-300, 4) == "0.0000"


def test_a_real_negative_keeps_its_sign():
    assert fixed(-0.006) == "-0.01"
    assert fixed(-12.5, 1) == "-12.5"


@given(st.floats(min_value=-1e6, max_value=1e6), st.integers(min_value=0, max_value=6))
def test_text_reads_back_to_the_rounded_value_without_minus_zero(x, decimals):
    s = fixed(x, decimals)
    assert float(s) == float(f"{x:.{decimals}f}")
    assert not (s.startswith("-") and float(s) == 0.0)
    assert math.copysign(1.0, float(s)) == (1.0 if float(s) >= 0 else -1.0)
