"""The bench's reference: total field and dip for the magnetometer, g for the accelerometer."""

from __future__ import annotations

import math
from dataclasses import dataclass

from calibration.errors import CalibrationInputError
from calibration.kinematics import FloatArray, field_vector, gravity_vector

STANDARD_GRAVITY = 9.80665  # m/s^2


@dataclass(frozen=True)
class FieldReference:
    """Total field ``total_nt`` (nT), dip ``dip_deg`` (deg, down positive), ``gravity`` (m/s^2)."""

    total_nt: float
    dip_deg: float
    gravity: float = STANDARD_GRAVITY

    def __post_init__(self) -> None:
        if not (math.isfinite(self.total_nt) and self.total_nt > 0):
            raise CalibrationInputError(f"field: total_nt must be > 0 nT, got {self.total_nt}")
        if not (math.isfinite(self.dip_deg) and -90.0 < self.dip_deg < 90.0):
            raise CalibrationInputError(f"field: dip_deg must be in (-90, 90), got {self.dip_deg}")
        if not (math.isfinite(self.gravity) and self.gravity > 0):
            raise CalibrationInputError(f"field: gravity must be > 0 m/s^2, got {self.gravity}")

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
