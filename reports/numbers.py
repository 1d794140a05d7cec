"""Every number a certificate shows is rounded here, once, for the PDF, JSON and firmware.

The rule: a number is rounded to its stated resolution and then written as the shortest
decimal that reads back to the same float (Python's ``repr``). That string is what the PDF
prints, what the JSON holds (``json.dumps`` writes floats with ``repr``) and what the C header
writes, so a person can compare a coefficient character for character across all three.
"""

from __future__ import annotations

import math

#: significant digits kept for correction coefficients (M, o): float32 holds about 7.2.
COEFFICIENT_DIGITS = 7
#: decimals kept for angle errors in degrees (0.0001 deg, well below any tolerance).
ANGLE_DECIMALS = 4
#: significant digits of an expanded uncertainty (GUM 7.2.6: at most two are useful).
UNCERTAINTY_DIGITS = 2


def _canonical(x: float) -> float:
    if not math.isfinite(x):
        raise ValueError(f"cannot certify a non-finite number ({x!r})")
    return 0.0 if x == 0 else x  # no "-0.0" on a certificate


def text(x: float) -> str:
    """The one string a certificate uses for an already rounded number."""
    return repr(_canonical(float(x)))


def significant(x: float, digits: int) -> float:
    """x rounded to `digits` significant digits."""
    x = _canonical(float(x))
    return _canonical(float(f"{x:.{digits}g}"))


def coefficient(x: float) -> float:
    """A correction coefficient (element of M or o), rounded for the certificate."""
    return significant(x, COEFFICIENT_DIGITS)


def angle(x_deg: float) -> float:
    """An angle or angle error in degrees, rounded for the certificate."""
    return _canonical(round(float(x_deg), ANGLE_DECIMALS))


#: decimals kept for field errors in nT (0.1 nT, far below any field QC limit).
FIELD_DECIMALS = 1


def error(x: float, unit: str) -> float:
    """A verification error in its unit ("deg" or "nT"), rounded for the certificate."""
    if unit == "nT":
        return _canonical(round(float(x), FIELD_DECIMALS))
    return angle(x)


def _decimal_position(u: float, digits: int) -> int:
    """The number of decimals that keep `digits` significant digits of u."""
    return digits - 1 - math.floor(math.log10(abs(u)))


def with_uncertainty(x: float, u_k2: float) -> tuple[float, float]:
    """(value, U) with U to two significant digits and the value to the same decimal place.

    A zero or non-finite uncertainty leaves the value at coefficient resolution.
    """
    u = abs(float(u_k2))
    if u == 0 or not math.isfinite(u):
        return coefficient(x), _canonical(u) if math.isfinite(u) else 0.0
    decimals = _decimal_position(u, UNCERTAINTY_DIGITS)
    u_r = _canonical(round(u, decimals))
    if u_r == 0:  # rounding pushed U to the next decade
        u_r = u
    # Recompute the position from the rounded U (0.0996 -> 0.10 keeps two digits, 0.1).
    decimals = _decimal_position(u_r, UNCERTAINTY_DIGITS)
    return _canonical(round(float(x), decimals)), _canonical(round(u_r, decimals))


#: decimals kept for temperatures in deg C (plateau means, T_ref, curve points).
TEMPERATURE_DECIMALS = 2


def temperature(x_c: float) -> float:
    """A temperature in deg C, rounded for the certificate."""
    return _canonical(round(float(x_c), TEMPERATURE_DECIMALS))


def exact(x: float) -> float:
    """A number the certificate states unrounded (a limit a tool applies as it is, such as
    the validity range of a temperature model): repr gives the double back exactly."""
    return _canonical(float(x))
