"""A bench's reference magnetometer, as its bench file states it (`[reference]`).

The reference is a fixed fluxgate near the bench that logs the geomagnetic variation
during a run (issue 12). Its axes need not be north-east-down: `axes` names, for each of
its x, y, z, the local direction it points to ("north", "south", "east", "west", "down",
"up"), so the variation it sees can be put in NED, the frame of the site field.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: a direction name -> its unit vector in north-east-down
AXIS_DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "north": (1.0, 0.0, 0.0), "south": (-1.0, 0.0, 0.0),
    "east": (0.0, 1.0, 0.0), "west": (0.0, -1.0, 0.0),
    "down": (0.0, 0.0, 1.0), "up": (0.0, 0.0, -1.0),
}
NED_AXES = ("north", "east", "down")
#: defaults when the bench file does not say
DEFAULT_RATE_LIMIT_NT_PER_S = 2.0      # readings in a field changing faster are disturbed
DEFAULT_FIELD_LIMIT_NT = 2000.0        # |reference total - bench total| beyond it: a fault


@dataclass(frozen=True)
class ReferenceSetup:
    """`[reference]` of a bench file: the device profile (name or resolved path), its
    serial port (None: the profile's), its axes in local directions, whether a run may go
    on without it, the rate above which readings are disturbed (nT/s) and the largest
    disagreement of its total field with the bench's stated field (nT)."""

    profile: str
    port: str | None = None
    axes: tuple[str, str, str] = NED_AXES
    optional: bool = False
    rate_limit_nt_per_s: float = DEFAULT_RATE_LIMIT_NT_PER_S
    field_limit_nt: float = DEFAULT_FIELD_LIMIT_NT

    def to_ned(self) -> NDArray[np.float64]:
        """The 3x3 matrix taking a vector in the reference's axes to north-east-down."""
        return np.array([AXIS_DIRECTIONS[a] for a in self.axes], dtype=float).T

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["axes"] = list(self.axes)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ReferenceSetup:
        return cls(profile=str(d["profile"]), port=d.get("port"),
                   axes=tuple(d.get("axes", NED_AXES)),
                   optional=bool(d.get("optional", False)),
                   rate_limit_nt_per_s=float(d.get("rate_limit_nt_per_s",
                                                   DEFAULT_RATE_LIMIT_NT_PER_S)),
                   field_limit_nt=float(d.get("field_limit_nt", DEFAULT_FIELD_LIMIT_NT)))
