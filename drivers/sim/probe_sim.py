"""A simulated inclinometer probe on a pseudo-terminal: answers $CMD,ID / RATE / START /
STOP and streams frames computed by an injected source at the world's actual attitude.

The line (drivers/sim/line_server.py) is paced at the profile's baud rate (8N1: 10 bits a
byte), so a frame rate the line cannot carry backs up and then overruns, as a real UART
would.
"""

from __future__ import annotations

import inspect
import os
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from drivers.framing import ascii_frame, binary_frame
from drivers.probe import RATE_RANGE
from drivers.profiles import ProbeProfile, load_probe_profile, reference_profile
from drivers.sim.line_server import PtyLineServer
from drivers.sim.world import World

Vec3 = tuple[float, float, float]
# source(alpha_deg, theta_deg, phi_deg, t_s) -> (mag3 nT, acc3 m/s^2, temp_c); mag3 and acc3
# may be any indexable of three floats (a tuple, a numpy array).
Source = Callable[[float, float, float, float], tuple[Any, Any, float]]
# A source with a parameter named `probe_temp_c` is given the probe's true temperature
# (deg C, from the world's chamber) whenever a chamber simulator is attached to the world;
# any other source keeps reporting its own temperature.


class ThermalSource(Protocol):
    """source(alpha_deg, theta_deg, phi_deg, t_s, probe_temp_c=...) -> (mag3, acc3, temp_c)."""

    def __call__(self, alpha_deg: float, theta_deg: float, phi_deg: float, t: float, /, *,
                 probe_temp_c: float) -> tuple[Any, Any, float]: ...


PROBE_FAULTS = ("garbage", "bad_checksum", "drop", "silence", "unplug")

# Decimal places per field in ASCII frames: 0.1 nT, 1e-5 m/s^2, 0.01 degC.
DECIMALS = {"mx": 1, "my": 1, "mz": 1, "ax": 5, "ay": 5, "az": 5, "temp_c": 2}


@dataclass(frozen=True)
class ProbeIdentityData:
    """What the simulated probe answers to $CMD,ID."""

    model: str = "MB-3"
    serial: str = "SIM0001"
    firmware: str = "1.2.0"


def ideal_source(total_nt: float = 50000.0, dip_deg: float = 65.0,
                 g: float = 9.80665, temp_c: float = 25.0) -> Source:
    """A perfect triad pair: case-frame field and gravity, no errors (for tests and demos)."""
    import math

    def source(alpha_deg: float, theta_deg: float, phi_deg: float, t: float,
               probe_temp_c: float | None = None) -> tuple[Vec3, Vec3, float]:
        a, th, ph, d = (math.radians(x) for x in (alpha_deg, theta_deg, phi_deg, dip_deg))
        b0 = (total_nt * math.cos(d), 0.0, total_nt * math.sin(d))
        # v3 = Cz(phi) Cy(theta) Cz(alpha) v0 (docs/protocols.md frames, passive rotations)
        x = math.cos(a) * b0[0] + math.sin(a) * b0[1]
        y = -math.sin(a) * b0[0] + math.cos(a) * b0[1]
        z = b0[2]
        x, z = math.cos(th) * x - math.sin(th) * z, math.sin(th) * x + math.cos(th) * z
        x, y = math.cos(ph) * x + math.sin(ph) * y, -math.sin(ph) * x + math.cos(ph) * y
        gx = -g * math.sin(th) * math.cos(ph)
        gy = g * math.sin(th) * math.sin(ph)
        gz = g * math.cos(th)
        return (x, y, z), (gx, gy, gz), temp_c if probe_temp_c is None else probe_temp_c

    return source


class ProbeSimulator(PtyLineServer):
    """The probe end of a pty, reachable at a stable link path that survives a replug."""

    rate_range = RATE_RANGE

    def __init__(self, source: Source | ThermalSource | None = None,
                 profile: ProbeProfile | None = None,
                 world: World | None = None, identity: ProbeIdentityData | None = None,
                 seed: int = 0, link_dir: str | None = None) -> None:
        if profile is None:
            profile = load_probe_profile(reference_profile("probe-ascii"))
        super().__init__(world or World(), profile.baud, profile.max_line, profile.rate_hz,
                         name="probe", link_dir=link_dir)
        self.profile = profile
        self.source: Source | ThermalSource = source or ideal_source()
        self._thermal_for: tuple[object, bool] = (None, False)   # (source, takes temp)
        self.identity = identity or ProbeIdentityData()
        self.rng = random.Random(seed)
        self.frames_overrun = 0
        self.frames_dropped = 0      # by the injected "drop" fault
        self.frames_corrupted = 0    # by the injected "bad_checksum" fault

    # --- faults --------------------------------------------------------------------
    def inject(self, fault: str, rate: float = 1.0) -> None:
        """Start a fault: garbage (bytes between frames), bad_checksum, drop (frames),
        silence (send nothing), unplug (close the pty). `rate` is the share of frames hit."""
        if fault not in PROBE_FAULTS:
            raise ValueError(f"unknown fault {fault!r}; expected one of {PROBE_FAULTS}")
        self.faults[fault] = rate
        if fault == "unplug":
            self._unplug()

    def clear(self, fault: str) -> None:
        """End a fault (replug the line after an unplug: same link path, new pty)."""
        self.faults.pop(fault, None)
        if fault == "unplug" and self._master < 0 and self._running:
            self._plug()
            os.write(self._wake_w, b"x")

    # --- what it says --------------------------------------------------------------
    def _identity(self) -> str:
        i = self.identity
        return f"ID,{i.model},{i.serial},{i.firmware}"

    def _sample(self, t: float) -> tuple[Any, Any, float]:
        """The source's reading at world time t, given the probe's temperature if the world
        has a chamber and the source asks for it."""
        fn: Callable[..., tuple[Any, Any, float]] = self.source
        if self._thermal_for[0] is not fn:
            self._thermal_for = (fn, _takes_temperature(fn))
        temp = self.world.probe_temp_c(t) if self._thermal_for[1] else None
        if temp is None:
            return fn(*self.world.attitude(t), t)
        return fn(*self.world.attitude(t), t, probe_temp_c=temp)

    def _emit_due(self) -> None:
        now = self.world.now()
        n_due = int((now - self._stream_t0) * self.rate_hz) + 1 - self._due
        if n_due <= 0:
            return
        if n_due > self.rate_hz:          # the thread was starved: skip, do not burst
            self.frames_overrun += n_due - self.rate_hz
            self._seq += n_due - self.rate_hz
            self._due += n_due - self.rate_hz
            n_due = self.rate_hz
        p = self.profile
        mag_k, acc_k = 1.0 / p.mag_factor, 1.0 / p.acc_factor
        faults = self.faults
        for _ in range(n_due):
            t = self._stream_t0 + self._due / self.rate_hz
            self._due += 1
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFFFFFF
            if "silence" in faults:
                continue
            if "drop" in faults and self.rng.random() < faults["drop"]:
                self.frames_dropped += 1
                continue
            mag, acc, temp = self._sample(t)
            named = {"mx": mag[0] * mag_k, "my": mag[1] * mag_k, "mz": mag[2] * mag_k,
                     "ax": acc[0] * acc_k, "ay": acc[1] * acc_k, "az": acc[2] * acc_k,
                     "temp_c": temp}
            t_ms = int(t * 1000.0)
            if p.framing == "ascii":
                body = f"MAG,{seq},{t_ms}," + ",".join(
                    f"{named[f]:.{DECIMALS[f]}f}" for f in p.fields)
                frame = ascii_frame(body)
            else:
                frame = binary_frame(seq, t_ms, [named[f] for f in p.fields])
            if "bad_checksum" in faults and self.rng.random() < faults["bad_checksum"]:
                # flip one bit of the seq field: a digit stays a digit (ASCII), and the
                # checksum or CRC no longer matches
                frame = frame[:5] + bytes([frame[5] ^ 0x01]) + frame[6:]
                self.frames_corrupted += 1
            if "garbage" in faults and self.rng.random() < faults["garbage"]:
                frame = bytes(self.rng.getrandbits(8) for _ in range(self.rng.randint(1, 40))) \
                    + frame
            if not self._queue(frame):      # UART buffer full: this frame is lost
                self.frames_overrun += 1


def _takes_temperature(fn: Callable[..., Any]) -> bool:
    """Whether `fn` has a parameter named probe_temp_c (by name, so that a source whose
    fifth parameter means something else is never handed a temperature)."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    p = params.get("probe_temp_c")
    return p is not None and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
