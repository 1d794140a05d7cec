"""The bench's reference: total field and dip for the magnetometer, g for the accelerometer."""

from __future__ import annotations

import math
from dataclasses import dataclass

from calibration.kinematics import FloatArray, field_vector, gravity_vector
from calibration.limits import DIP_DEG, GRAVITY_MS2, TOTAL_FIELD_NT

STANDARD_GRAVITY = 9.80665  # m/s^2


@dataclass(frozen=True)
class FieldReference:
    """Total field ``total_nt`` (nT), dip ``dip_deg`` (deg, down positive), ``gravity`` (m/s^2)."""

    total_nt: float
    dip_deg: float
    gravity: float = STANDARD_GRAVITY

    def __post_init__(self) -> None:
        # The physical ranges (calibration.limits): a dip of 90 deg can never be fitted.
        TOTAL_FIELD_NT.check(self.total_nt, "field: total_nt")
        DIP_DEG.check(self.dip_deg, "field: dip_deg")
        GRAVITY_MS2.check(self.gravity, "field: gravity")

    @property
    def dip(self) -> float:
        """Dip in radians."""
        return math.radians(self.dip_deg)

    def field_vector(self, dip: float | None = None) -> FloatArray:
        """Field in R0, nT (at ``dip`` rad if given)."""
        return field_vector(self.total_nt, self.dip if dip is None else dip)

    def gravity_vector(self) -> FloatArray:
        """Gravity in R0, m/s^2."""
        return gravity_vector(self.gravity)

    def to_dict(self) -> dict[str, float]:
        """Plain dict (degrees) for JSON."""
        return {"total_nt": self.total_nt, "dip_deg": self.dip_deg, "gravity": self.gravity}

    @classmethod
    def from_dict(cls, d: dict[str, float]) -> FieldReference:
        """Inverse of `to_dict`."""
        return cls(
            float(d["total_nt"]), float(d["dip_deg"]), float(d.get("gravity", STANDARD_GRAVITY))
        )
