"""What a driver takes as a number from its caller. Python's bool is an int, so
`set_rate(True)` would pass an isinstance check and go to the device as "True" or 1: every
public numeric setter asks these instead."""

from __future__ import annotations

import numbers


def is_number(value: object) -> bool:
    """A real number (int, float, numpy scalar), not a bool; it may still be NaN or inf."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def is_whole(value: object) -> bool:
    """An integer (int, numpy integer), not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)
