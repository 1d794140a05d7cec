"""The one simulated world the simulators share: a clock, the turntable's actual attitude,
(when a chamber simulator is attached) the probe's temperature and (when given) the
geomagnetic field's variation at the bench, so the probe sees exactly where the turntable
is, how warm the chamber has made it and the same field the reference magnetometer
measures at the same world time."""

from __future__ import annotations

import threading
import time
from typing import Protocol

import numpy as np

from drivers.sim.field_variation import FieldVariation


class AttitudeProvider(Protocol):
    """Anything that knows the actual attitude at a world time (the turntable simulator)."""

    def actual_at(self, t: float) -> tuple[float, float, float]: ...


class ThermalProvider(Protocol):
    """Anything that knows the probe's temperature at a world time (the chamber simulator)."""

    def probe_temp_at(self, t: float) -> float: ...


class World:
    """Shared clock (seconds, optionally faster than real time) and actual attitude."""

    def __init__(self, time_scale: float = 1.0,
                 attitude_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 variation: FieldVariation | None = None) -> None:
        if not time_scale > 0:
            raise ValueError("time_scale must be > 0")
        self._clock = (time.monotonic(), time_scale)  # (real origin, scale): one tuple, so
        # a reader never sees a new scale with the old origin
        self._static = attitude_deg
        self._provider: AttitudeProvider | None = None
        self._thermal: ThermalProvider | None = None
        #: the field's variation about the site field (None: a steady field); a pure
        #: function of world time, so every simulator reading it agrees
        self.variation = variation
        self.lock = threading.RLock()

    @property
    def time_scale(self) -> float:
        """World seconds per real second."""
        return self._clock[1]

    def set_time_scale(self, time_scale: float) -> None:
        """Run faster or slower from now on; world time stays continuous (a simulated
        thermal run speeds through its soaks and runs its attitudes in real time)."""
        if not time_scale > 0:
            raise ValueError("time_scale must be > 0")
        with self.lock:
            real = time.monotonic()
            t0, scale = self._clock
            world = (real - t0) * scale
            self._clock = (real - world / time_scale, time_scale)

    def now(self) -> float:
        """World time in seconds since the world was made."""
        t0, scale = self._clock
        return (time.monotonic() - t0) * scale

    def real_delay(self, world_seconds: float) -> float:
        """Real seconds that pass while `world_seconds` of world time pass."""
        return world_seconds / self._clock[1]

    def attach(self, provider: AttitudeProvider) -> None:
        """Let a turntable simulator own the attitude from now on."""
        self._provider = provider

    def set_attitude(self, alpha_deg: float, theta_deg: float, phi_deg: float) -> None:
        """Fix the attitude when no turntable is attached (a probe on a bench stand)."""
        self._static = (alpha_deg, theta_deg, phi_deg)

    def attitude(self, t: float | None = None) -> tuple[float, float, float]:
        """Actual attitude (alpha, theta, phi) in degrees at world time `t` (default now)."""
        if self._provider is None:
            return self._static
        return self._provider.actual_at(self.now() if t is None else t)

    def attach_thermal(self, provider: ThermalProvider) -> None:
        """Let a chamber simulator own the probe's temperature from now on."""
        self._thermal = provider

    @property
    def has_thermal(self) -> bool:
        """True when a chamber simulator sets the probe's temperature."""
        return self._thermal is not None

    def probe_temp_c(self, t: float | None = None) -> float | None:
        """The probe's true temperature, deg C, at world time `t` (default now); None when
        no chamber is attached (the probe's source then says its own temperature)."""
        if self._thermal is None:
            return None
        return self._thermal.probe_temp_at(self.now() if t is None else t)

    def field_variation_ned(self, t: float | None = None) -> np.ndarray:
        """The geomagnetic variation at the bench, nT north-east-down, at world time `t`
        (default now); zeros in a steady field."""
        if self.variation is None:
            return np.zeros(3)
        return self.variation.variation_ned(self.now() if t is None else t)
