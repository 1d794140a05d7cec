"""A simulated three-axis turntable controller: the register image of a profile, with
trapezoidal motion per axis, settling wobble, homing, limits, heartbeat and faults.

This module is the controller's logic only; `drivers.sim.modbus_server` puts it behind
a real pymodbus server. Time is the shared `World`'s clock.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from drivers.profiles import (
    AxisLimits,
    TurntableProfile,
    load_turntable_profile,
    reference_profile,
)
from drivers.registers import decode_angle, encode_angle
from drivers.sim.world import World

if TYPE_CHECKING:
    from drivers.sim.modbus_server import ModbusTurntableServer

FAULTS = ("estop", "following_error", "limit", "frozen_heartbeat", "silence",
          "modbus_exception")


@dataclass(frozen=True)
class TurntableSimConfig:
    """Physical behaviour of the simulated table (the profile gives the register map)."""

    speed_scale: float = 1.0         # multiplies the profile's speeds and accelerations
    wobble_deg: float = 0.05         # settling overshoot amplitude on arrival
    wobble_hz: float = 4.0
    wobble_tau_s: float = 0.08       # decay time constant of the wobble
    heartbeat_period_s: float = 0.1
    home_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_deg: tuple[float, float, float] = (17.0, 33.0, 251.0)   # before homing
    following_error_at: float = 0.4  # fraction of a move at which an armed stall fires


@dataclass
class _Axis:
    """One axis: a trapezoidal segment from p0 (at rest, t0) by a signed distance."""

    limits: AxisLimits
    p0: float
    t0: float = 0.0
    dist: float = 0.0
    vmax: float = 1.0
    acc: float = 1.0
    v0: float = 0.0   # initial velocity (non-zero only for a stop ramp)

    def duration(self) -> float:
        if self.v0:
            return abs(self.v0) / self.acc
        d = abs(self.dist)
        if d == 0:
            return 0.0
        ta = self.vmax / self.acc
        if d < self.vmax * ta:           # triangle: never reaches vmax
            return 2 * math.sqrt(d / self.acc)
        return d / self.vmax + ta

    def pos_vel(self, t: float) -> tuple[float, float]:
        """Unwrapped position and velocity at world time t (no wobble)."""
        dt = max(0.0, t - self.t0)
        if self.v0:   # decelerating to rest
            s = 1.0 if self.v0 > 0 else -1.0
            tt = min(dt, abs(self.v0) / self.acc)
            return self.p0 + self.v0 * tt - s * 0.5 * self.acc * tt * tt, \
                self.v0 - s * self.acc * tt
        d = abs(self.dist)
        s = 1.0 if self.dist >= 0 else -1.0
        if d == 0:
            return self.p0, 0.0
        total = self.duration()
        if dt >= total:
            return self.p0 + self.dist, 0.0
        ta = min(self.vmax / self.acc, total / 2)
        vpk = self.acc * ta
        if dt < ta:
            x, v = 0.5 * self.acc * dt * dt, self.acc * dt
        elif dt < total - ta:
            x, v = 0.5 * self.acc * ta * ta + vpk * (dt - ta), vpk
        else:
            r = total - dt
            x, v = d - 0.5 * self.acc * r * r, self.acc * r
        return self.p0 + s * x, s * v

    def end(self) -> float:
        return self.pos_vel(self.t0 + self.duration())[0]


@dataclass
class CommandLog:
    """What the controller was told, in order, for tests to check (e.g. stop was sent)."""

    entries: list[tuple[float, str]] = field(default_factory=list)

    def names(self) -> list[str]:
        return [name for _, name in self.entries]


class TurntableSimulator:
    """Controller logic behind a profile's register map, advanced by the world clock."""

    def __init__(self, profile: TurntableProfile | None = None, world: World | None = None,
                 config: TurntableSimConfig | None = None) -> None:
        if profile is None:
            profile = load_turntable_profile(reference_profile("turntable-tcp"))
        self.profile = profile
        self.world = world or World()
        self.config = config or TurntableSimConfig()
        self.lock = threading.RLock()
        self.log = CommandLog()
        self.faults: set[str] = set()
        self._axes = [_Axis(ax, p0) for ax, p0 in zip(profile.axes, self.config.start_deg,
                                                      strict=True)]
        self._arrival: float | None = None   # when the last move ended (wobble clock)
        self._target = list(self.config.start_deg)
        self.homed = False
        self._homing = False
        self._moving = False
        self._no_wobble = False     # a halt or stop ramp ends without overshoot
        self.fault_code = 0
        self._estop_pressed = False
        self._stall_armed = False
        self._frozen_inputs: list[int] | None = None
        self.hr = [0] * (max(profile.holding.values()) + 2)
        for key, value in zip(("target_alpha", "target_theta", "target_phi"),
                              self.config.start_deg, strict=True):
            self._put(self.hr, profile.holding[key], value)
        self._put(self.hr, profile.holding["speed"], profile.speed_deg_s)
        self.world.attach(self)

    def serve(self, transport: str = "tcp", host: str = "127.0.0.1", port: int = 0
              ) -> ModbusTurntableServer:
        """Put this controller behind a started pymodbus server (TCP, or RTU on a pty)."""
        from drivers.sim.modbus_server import ModbusTurntableServer

        return ModbusTurntableServer(self, transport, host, port,
                                     baud=self.profile.baud or 115200).start()

    @property
    def moving(self) -> bool:
        """True while any axis is in motion."""
        with self.lock:
            self._advance(self.world.now())
            return self._moving

    # --- register image ----------------------------------------------------------
    def _put(self, regs: list[int], addr: int, value: float) -> None:
        p = self.profile
        regs[addr:addr + 2] = encode_angle(value, p.angle_encoding, p.word_order, p.angle_scale)

    def _get(self, regs: list[int], addr: int) -> float:
        p = self.profile
        return decode_angle(regs[addr:addr + 2], p.angle_encoding, p.word_order, p.angle_scale)

    def input_registers(self) -> list[int]:
        """The whole input register image at the world's current time."""
        with self.lock:
            if self._frozen_inputs is not None:
                return list(self._frozen_inputs)
            now = self.world.now()
            self._advance(now)
            p = self.profile
            regs = [0] * (max(p.inputs.values()) + 2)
            for key, value in zip(("actual_alpha", "actual_theta", "actual_phi"),
                                  self.actual_at(now), strict=True):
                self._put(regs, p.inputs[key], value)
            regs[p.inputs["status"]] = self._status_word(now)
            regs[p.inputs["fault_code"]] = self.fault_code
            hb = int(now / self.config.heartbeat_period_s)
            regs[p.inputs["heartbeat"]] = hb & 0xFFFF
            return regs

    def write_holding(self, address: int, values: list[int]) -> list[int]:
        """Apply a write; returns the values to store (the command reads back 0 once taken)."""
        with self.lock:
            p = self.profile
            image = list(self.hr)
            image[address:address + len(values)] = values
            cmd_addr = p.holding["command"]
            stored = list(values)
            if address <= cmd_addr < address + len(values):
                cmd = image[cmd_addr]
                self._command(cmd, image)
                stored[cmd_addr - address] = 0
                image[cmd_addr] = 0
            self.hr = image
            return stored

    # --- motion ------------------------------------------------------------------
    def actual_at(self, t: float) -> tuple[float, float, float]:
        """Actual (alpha, theta, phi) in degrees at world time t, wobble included."""
        with self.lock:
            if self._moving and self._stall_armed:
                self._advance(t)
            out = []
            for i, ax in enumerate(self._axes):
                pos = ax.pos_vel(t)[0]
                if self._arrival is not None and t >= self._arrival and not self._no_wobble:
                    dt = t - self._arrival
                    phase = 2 * math.pi * self.config.wobble_hz * dt
                    pos += (self.config.wobble_deg * math.exp(-dt / self.config.wobble_tau_s)
                            * math.sin(phase + i))
                out.append(pos % 360.0 if ax.limits.wraps else pos)
            return (out[0], out[1], out[2])

    def _in_motion(self, t: float) -> bool:
        return any(t < ax.t0 + ax.duration() for ax in self._axes)

    def _advance(self, now: float) -> None:
        """Fire time-dependent events (arrival, homing done, an armed stall) up to now."""
        if not self._moving:
            return
        if self._stall_armed:
            end = max(ax.t0 + ax.duration() for ax in self._axes)
            start = min(ax.t0 for ax in self._axes)
            t_stall = start + self.config.following_error_at * (end - start)
            if now >= t_stall:
                self._stall_armed = False
                self._halt(t_stall)
                self._set_fault("following_error")
                return
        if not self._in_motion(now):
            self._moving = False
            if self._homing:
                self._homing = False
                self.homed = True
            self._arrival = max(ax.t0 + ax.duration() for ax in self._axes)

    def _halt(self, t: float) -> None:
        """Freeze every axis where it is at time t (a stall or an e-stop)."""
        for ax in self._axes:
            pos = ax.pos_vel(t)[0]
            ax.p0, ax.t0, ax.dist, ax.v0 = pos, t, 0.0, 0.0
        self._moving = False
        self._homing = False
        self._no_wobble = True
        self._arrival = None

    def _start(self, targets: list[float], speed: float, now: float) -> None:
        self._no_wobble = False
        for ax, target in zip(self._axes, targets, strict=True):
            pos = ax.pos_vel(now)[0]
            if ax.limits.wraps:
                pos %= 360.0
                dist = (target - pos + 180.0) % 360.0 - 180.0
            else:
                dist = target - pos
            scale = self.config.speed_scale
            ax.p0, ax.t0, ax.dist, ax.v0 = pos, now, dist, 0.0
            ax.vmax = min(speed, ax.limits.max_speed_deg_s) * scale
            ax.acc = ax.limits.accel_deg_s2 * scale * scale
        self._target = list(targets)
        self._moving = True
        self._arrival = None

    def _stop(self, now: float) -> None:
        for ax in self._axes:
            pos, vel = ax.pos_vel(now)
            ax.p0, ax.t0, ax.dist, ax.v0 = pos, now, 0.0, vel
        self._homing = False
        self._no_wobble = True
        self._arrival = None
        self._moving = any(ax.v0 for ax in self._axes)

    def _set_fault(self, name: str) -> None:
        self.fault_code = self.profile.fault_codes[name]

    def _command(self, cmd: int, image: list[int]) -> None:
        p = self.profile
        now = self.world.now()
        self._advance(now)
        names = {v: k for k, v in p.commands.items()}
        name = names.get(cmd, f"unknown({cmd})")
        self.log.entries.append((now, name))
        if name == "stop":
            self._stop(now)
        elif name == "reset":
            if not self._estop_pressed:
                self.fault_code = 0
        elif self.fault_code:
            return   # a latched fault refuses motion until reset
        elif name == "home":
            self._homing = True
            self._start(list(self.config.home_deg), self.profile.speed_deg_s, now)
        elif name == "move":
            if not self.homed:
                self._set_fault("not_homed")
                return
            targets = [self._get(image, p.holding[k])
                       for k in ("target_alpha", "target_theta", "target_phi")]
            for ax, value in zip(p.axes, targets, strict=True):
                if not (ax.min_deg <= value <= ax.max_deg) or math.isnan(value):
                    self._set_fault("target_out_of_range")
                    return
            speed = self._get(image, p.holding["speed"])
            if not speed > 0:
                speed = p.speed_deg_s
            self._start([v % 360.0 if ax.wraps else v for ax, v in zip(p.axes, targets,
                                                                       strict=True)],
                        speed, now)

    def _status_word(self, now: float) -> int:
        p = self.profile
        bits = p.status_bits
        word = 0
        in_pos = False
        if not self._moving and self._arrival is not None and not self.fault_code:
            actual = self.actual_at(now)
            in_pos = all(_angle_err(a, t, ax.wraps) < p.in_position_tol_deg
                         for a, t, ax in zip(actual, self._target, p.axes, strict=True))
        for name, on in (("homed", self.homed), ("moving", self._moving),
                         ("in_position", in_pos), ("fault", bool(self.fault_code)),
                         ("estop", self._estop_pressed),
                         ("limit", self.fault_code == p.fault_codes["limit"])):
            if on:
                word |= 1 << bits[name]
        return word

    # --- fault injection -----------------------------------------------------------
    def inject(self, fault: str) -> None:
        """Make a fault happen: estop, following_error, limit, frozen_heartbeat, silence,
        modbus_exception."""
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; expected one of {', '.join(FAULTS)}")
        with self.lock:
            now = self.world.now()
            self._advance(now)
            self.log.entries.append((now, f"inject:{fault}"))
            if fault == "estop":
                self._estop_pressed = True
                self._halt(now)
                self._set_fault("estop")
            elif fault == "following_error":
                if self._moving:
                    self._halt(now)
                    self._set_fault("following_error")
                else:
                    self._stall_armed = True
            elif fault == "limit":
                self._halt(now)
                self._set_fault("limit")
            elif fault == "frozen_heartbeat":
                self._frozen_inputs = None
                self._frozen_inputs = self.input_registers()
                self.faults.add(fault)
            else:
                self.faults.add(fault)

    def clear(self, fault: str) -> None:
        """Undo an injected condition (release the e-stop, unfreeze, answer again)."""
        with self.lock:
            if fault == "estop":
                self._estop_pressed = False
            elif fault == "frozen_heartbeat":
                self._frozen_inputs = None
            self.faults.discard(fault)


def _angle_err(a: float, b: float, wraps: bool) -> float:
    d = a - b
    if wraps:
        d = (d + 180.0) % 360.0 - 180.0
    return abs(d)
