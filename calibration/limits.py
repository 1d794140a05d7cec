"""The physical range of every number that enters a calibration, stated once.

Each entry point (the readings CSV, the command line, bench and procedure files, the
field reference) checks its numbers against these, so a value that cannot be real (inf,
NaN, 1e308, a dip of 90 deg) is refused where it is typed, with the range in the message,
instead of ending in a wrong fit or a crash deep in the fitter. Magnitudes from
/work/shared/DOMAIN.md ("Magnitudes worth knowing").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from calibration.errors import CalibrationInputError


@dataclass(frozen=True)
class Range:
    """A closed interval ``lo`` to ``hi`` in ``unit`` for the quantity ``what``."""

    what: str
    lo: float
    hi: float
    unit: str

    def contains(self, value: float) -> bool:
        """Whether ``value`` is a finite number inside the range."""
        return math.isfinite(value) and self.lo <= value <= self.hi

    def span(self) -> str:
        """The bounds as a person reads them: "-85 to 85 deg"."""
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.lo:g} to {self.hi:g}{unit}"

    def text(self) -> str:
        """The range as a person reads it: "from -85 to 85 deg"."""
        return f"from {self.span()}"

    def expected(self) -> str:
        """What a message says was expected: "a dip from -85 to 85 deg"."""
        return f"{self.what} {self.text()}"

    def check(self, value: float, where: str) -> float:
        """``value`` as a float, or a one-line CalibrationInputError naming ``where``."""
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise CalibrationInputError(
                f"{where}: expected {self.expected()}, got {value!r}"
            ) from None
        if not self.contains(v):
            raise CalibrationInputError(f"{where}: expected {self.expected()}, got {v:g}")
        return v


#: |T| at a bench on Earth (25,000 to 65,000 nT anywhere), with margin for a local anomaly.
TOTAL_FIELD_NT = Range("a total field", 10_000.0, 80_000.0, "nT")
#: Beyond 85 deg the horizontal field is under 9 % of |T|: alpha0 and the azimuth cannot
#: be fitted to any useful accuracy (at 90 deg not at all).
DIP_DEG = Range("a dip", -85.0, 85.0, "deg")
#: g at the Earth's surface from the equator to the poles, sea level to high ground.
GRAVITY_MS2 = Range("gravity", 9.7, 9.9, "m/s^2")
#: The bench's azimuth zero relative to magnetic north.
ALPHA0_DEG = Range("an azimuth zero", -360.0, 360.0, "deg")
#: A commanded azimuth (alpha) or toolface (phi): one turn either way.
TURN_ANGLE_DEG = Range("an angle", -360.0, 360.0, "deg")
#: A commanded zenith angle (theta).
ZENITH_DEG = Range("a zenith angle", 0.0, 180.0, "deg")
#: A raw sensor reading in its own units (nT, m/s^2 or ADC counts): 1e7 holds a 24-bit
#: converter's counts and a hundred Earth fields in nT; beyond it the fitter's scaling fails.
RAW_READING = Range("a raw reading", -1e7, 1e7, "")
#: A probe temperature: a cold chamber to beyond the 175 deg C of a downhole tool.
TEMPERATURE_C = Range("a temperature", -60.0, 250.0, "deg C")
