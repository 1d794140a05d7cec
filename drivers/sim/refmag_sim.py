"""A simulated reference magnetometer on a pseudo-terminal: answers $CMD,ID / RATE / START /
STOP and streams `$REF,<seq>,<utc_ms>,<bx>,<by>,<bz>,<temp_c>*HH` frames on the World clock.

Its field is a steady main field plus the variation (drivers/sim/field_variation.py) plus
Gaussian sensor noise, reported in its own axes (`axes_ned`: where its x, y, z point, as
NED unit vectors). On a shared `World` the variation is the world's, so the simulated
probe on that world sees the same field at the same world time; on a world of its own it
is the config's. Its clock is the host's UTC plus a steady `clock_offset_s`
(a reference disciplined by GPS while the host's clock is off, or the other way round).
The line (drivers/sim/line_server.py, shared with the probe's) is paced at the profile's
baud rate (8N1: 10 bits a byte).
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass, field

import numpy as np

from drivers.framing import ascii_frame
from drivers.profiles import RefmagProfile, load_refmag_profile, reference_profile
from drivers.refmag import RATE_RANGE
from drivers.sim.field_variation import FieldVariation, Vec3
from drivers.sim.line_server import PtyLineServer
from drivers.sim.world import World

REFMAG_FAULTS = ("silence", "garbage", "bad_checksum")
MAX_CLOCK_OFFSET_S = 5.0
NED_AXES_NED: tuple[Vec3, Vec3, Vec3] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class RefmagSimConfig:
    """What the simulated reference measures and how: main field nT (north, east, down),
    its variation (used when the simulator has a world of its own; on a shared world the
    world's), sensor noise (nT rms per axis), temperature, clock offset from the host
    (s, reference minus host, |offset| <= 5), identity, and its axes: `axes_ned[i]` is
    the unit vector, in NED, its axis i points along (a right-handed set)."""

    main_ned_nt: tuple[float, float, float] = (20000.0, 0.0, 45000.0)
    variation: FieldVariation | None = field(default_factory=FieldVariation)
    sensor_noise_nt: float = 0.05
    temp_c: float = 21.0
    clock_offset_s: float = 0.0
    model: str = "FG-REF"
    serial: str = "SIMREF01"
    firmware: str = "2.0.1"
    axes_ned: tuple[Vec3, Vec3, Vec3] = NED_AXES_NED

    def __post_init__(self) -> None:
        if not abs(self.clock_offset_s) <= MAX_CLOCK_OFFSET_S:
            raise ValueError(f"clock_offset_s {self.clock_offset_s!r} outside "
                             f"+-{MAX_CLOCK_OFFSET_S:g} s")
        m = np.asarray(self.axes_ned, dtype=float)
        if m.shape != (3, 3) or not np.allclose(m @ m.T, np.eye(3), atol=1e-9) \
                or np.linalg.det(m) <= 0:
            raise ValueError(f"axes_ned {self.axes_ned!r}: expected 3 orthonormal vectors, "
                             "a right-handed set")


class RefmagSimulator(PtyLineServer):
    """The reference's end of a pty, reachable at a stable link path."""

    rate_range = RATE_RANGE

    def __init__(self, config: RefmagSimConfig | None = None,
                 profile: RefmagProfile | None = None, world: World | None = None,
                 seed: int = 0, link_dir: str | None = None) -> None:
        profile = profile or load_refmag_profile(reference_profile("refmag"))
        config = config or RefmagSimConfig()
        super().__init__(world if world is not None else World(variation=config.variation),
                         profile.baud, profile.max_line, profile.rate_hz, name="refmag",
                         link_dir=link_dir)
        self.profile = profile
        self.config = config
        self._to_own = np.asarray(self.config.axes_ned, dtype=float)   # NED -> its axes
        # Host UTC (s) at world time 0: the reference's clock is this + t + offset.
        self.utc_at_world_zero = time.time() - self.world.now()
        self.rng = random.Random(seed)
        self.frames_corrupted = 0

    # --- what it measures ------------------------------------------------------------
    def true_field_ned(self, t: float) -> tuple[float, float, float]:
        """The noise-free field at world time t, nT (main field + variation), NED."""
        v = self.world.field_variation_ned(t)
        m = self.config.main_ned_nt
        return (m[0] + float(v[0]), m[1] + float(v[1]), m[2] + float(v[2]))

    def true_field(self, t: float) -> tuple[float, float, float]:
        """The noise-free field at world time t in the reference's own axes, nT (what its
        frames carry, before noise)."""
        b = self._to_own @ np.asarray(self.true_field_ned(t))
        return (float(b[0]), float(b[1]), float(b[2]))

    def utc_ms(self, t: float) -> int:
        """The reference's own clock at world time t, UTC ms."""
        return int((self.utc_at_world_zero + t + self.config.clock_offset_s) * 1000.0)

    # --- faults --------------------------------------------------------------------
    def inject(self, fault: str, rate: float = 1.0) -> None:
        """Start a fault: silence (stop streaming and answering), garbage (random bytes
        instead of frames), bad_checksum (a flipped bit); `rate`: the share of frames hit."""
        if fault not in REFMAG_FAULTS:
            raise ValueError(f"unknown fault {fault!r}; expected one of {REFMAG_FAULTS}")
        self.faults[fault] = rate

    def clear(self, fault: str) -> None:
        """End a fault."""
        self.faults.pop(fault, None)

    # --- what it says --------------------------------------------------------------
    def _identity(self) -> str:
        c = self.config
        return f"ID,{c.model},{c.serial},{c.firmware}"

    def _emit_due(self) -> None:
        n_due = int((self.world.now() - self._stream_t0) * self.rate_hz) + 1 - self._due
        if n_due > self.rate_hz:   # the thread was starved: skip, do not burst
            self._seq = (self._seq + n_due - self.rate_hz) & 0xFFFFFFFF
            self._due += n_due - self.rate_hz
            n_due = self.rate_hz
        faults, noise = self.faults, self.config.sensor_noise_nt
        for _ in range(max(0, n_due)):
            t = self._stream_t0 + self._due / self.rate_hz
            self._due += 1
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFFFFFF
            if "silence" in faults:
                continue
            b = [x + self.rng.gauss(0.0, noise) for x in self.true_field(t)]
            frame = ascii_frame(f"REF,{seq},{self.utc_ms(t)},{b[0]:.2f},{b[1]:.2f},"
                                f"{b[2]:.2f},{self.config.temp_c:.2f}")
            if "bad_checksum" in faults and self.rng.random() < faults["bad_checksum"]:
                frame = frame[:5] + bytes([frame[5] ^ 0x01]) + frame[6:]   # a digit of seq
                self.frames_corrupted += 1
            if "garbage" in faults and self.rng.random() < faults["garbage"]:
                # noise instead of the frame, as on a line at the wrong baud rate
                frame = bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(10, 80)))
            self._queue(frame)      # False: the UART buffer was full, this frame is lost
