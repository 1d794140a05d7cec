"""Plain values the drivers hand out: attitudes, turntable and chamber status, probe samples."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Attitude:
    """Turntable attitude in degrees: azimuth alpha, zenith angle theta, toolface phi."""

    alpha_deg: float
    theta_deg: float
    phi_deg: float

    def as_tuple(self) -> tuple[float, float, float]:
        """The three angles in degrees, (alpha, theta, phi)."""
        return (self.alpha_deg, self.theta_deg, self.phi_deg)


@dataclass(frozen=True)
class TurntableStatus:
    """Decoded status word, fault code, heartbeat and actual attitude of the turntable."""

    homed: bool
    moving: bool
    in_position: bool
    fault: bool
    estop: bool
    limit: bool
    fault_code: int
    heartbeat: int
    attitude: Attitude
    raw_status: int = 0


@dataclass(frozen=True)
class Sample:
    """One probe frame: host time (s, time.time()), probe seq and clock, mag nT, acc m/s^2."""

    host_time: float
    seq: int
    t_ms: int
    mag: tuple[float, float, float]
    acc: tuple[float, float, float]
    temp_c: float


@dataclass(frozen=True)
class ProbeIdentity:
    """What the probe says it is in reply to $CMD,ID."""

    model: str
    serial: str
    firmware: str


@dataclass
class ProbeStats:
    """Counters kept by the probe reader thread."""

    frames: int = 0
    checksum_errors: int = 0
    lost_frames: int = 0
    reconnects: int = 0
    garbage_bytes: int = 0
    bad_values: int = 0  # intact frames with a nan/inf value, dropped by the parser
    bytes_read: int = 0
    last_seq: int | None = field(default=None)


@dataclass(frozen=True)
class ChamberStatus:
    """One read of a thermal chamber controller's inputs: temperatures deg C, heater %.

    `air_c` is None when the controller reports a broken sensor (its reading is then a
    sentinel, not a temperature).
    """

    air_c: float | None
    working_setpoint_c: float
    heater_pct: float   # negative while cooling
    at_setpoint: bool
    ramping: bool
    alarm: bool
    sensor_break: bool
    over_temperature: bool
    heartbeat: int
    raw_status: int = 0


@dataclass(frozen=True)
class ChamberSettings:
    """What the chamber controller was told: setpoint deg C, ramp limit deg C/min (0: none),
    mode name ('off', 'auto', or 'unknown(N)')."""

    setpoint_c: float
    ramp_c_min: float
    mode: str
