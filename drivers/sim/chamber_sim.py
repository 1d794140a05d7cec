"""A simulated thermal chamber controller: the register image of a chamber profile, with
the thermal dynamics of a non-magnetic oven around the probe, on the shared `World` clock.

- The working setpoint ramps to the setpoint at the ramp limit (no limit: it jumps).
- The air follows the working setpoint with a first-order lag (`air_tau_s`), limited by
  the heater's and cooler's power; the chamber loses heat to the room (`loss_tau_s`), so
  holding a hot setpoint takes a steady heater output, and with the mode off (or tripped)
  the air drifts back to ambient.
- The probe follows the air with a longer lag (`probe_tau_s`): `World.probe_temp_c()`.
- The air reading carries sensor noise; status bits come from the band around setpoint.

Faults: alarm (latched), sensor break (the air reads the profile's sentinel, heater off),
over-temperature trip (heater off, latched until reset; also fires by itself above
`trip_c`), silence (no replies), frozen heartbeat (the input image stops changing), a
Modbus exception reply. `drivers.sim.modbus_server` puts it behind a real pymodbus server.
"""

from __future__ import annotations

import collections
import math
import random
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING

from drivers.profiles import ChamberProfile, load_chamber_profile, reference_profile
from drivers.registers import decode_value, encode_value
from drivers.sim.turntable_sim import CommandLog
from drivers.sim.world import World

if TYPE_CHECKING:
    from drivers.sim.modbus_server import ModbusSimServer

CHAMBER_FAULTS = ("alarm", "sensor_break", "over_temperature", "silence",
                  "frozen_heartbeat", "modbus_exception")


@dataclass(frozen=True)
class ChamberSimConfig:
    """Physical behaviour of the simulated chamber (the profile gives the register map)."""

    ambient_c: float = 23.0        # the room; where the chamber starts and drifts back to
    air_tau_s: float = 120.0       # closed-loop lag of the air behind the working setpoint
    probe_tau_s: float = 600.0     # the probe's core behind the air (soaks take ~45 min)
    loss_tau_s: float = 2400.0     # passive drift to ambient with the heater off
    heat_max_c_s: float = 0.15     # heating rate at 100 % heater, before losses
    cool_max_c_s: float = 0.08     # cooling rate at 100 % cooler
    noise_c: float = 0.05          # standard deviation of the air reading
    band_c: float = 0.5            # "at setpoint" when the air is this close
    trip_c: float = 200.0          # the over-temperature protection's limit
    heartbeat_period_s: float = 0.1
    step_s: float = 1.0            # integration step, world seconds


@dataclass(frozen=True)
class ThermalState:
    """True (noise-free) state of the simulated chamber at world time `t`."""

    t: float
    air_c: float
    probe_c: float
    working_setpoint_c: float
    heater_pct: float


class ChamberSimulator:
    """Controller logic and thermal physics behind a chamber profile's register map."""

    def __init__(self, profile: ChamberProfile | None = None, world: World | None = None,
                 config: ChamberSimConfig | None = None, seed: int = 0) -> None:
        if profile is None:
            profile = load_chamber_profile(reference_profile("chamber-tcp"))
        self.profile = profile
        self.world = world or World()
        self.config = config or ChamberSimConfig()
        self.lock = threading.RLock()
        self.log = CommandLog()
        self.faults: set[str] = set()
        self.rng = random.Random(seed)
        amb = self.config.ambient_c
        self._t = self.world.now()
        self._air = amb
        self._probe = amb
        self._wsp = amb
        self._heater = 0.0
        # (t, probe) at recent step ends: the probe simulator asks about frame times that
        # a Modbus read may already have integrated past
        self._history: collections.deque[tuple[float, float]] = collections.deque(
            [(self._t, amb)], maxlen=4096)
        self.alarm = False
        self.tripped = False
        self._frozen_inputs: list[int] | None = None
        self.hr = [0] * (max(profile.holding.values()) + 2)
        self._put(self.hr, profile.holding["setpoint"], amb)
        self._put(self.hr, profile.holding["ramp_rate"], 0.0)
        self.hr[profile.holding["mode"]] = profile.modes["off"]
        self.world.attach_thermal(self)

    def serve(self, transport: str = "tcp", host: str = "127.0.0.1", port: int = 0
              ) -> ModbusSimServer:
        """Put this controller behind a started pymodbus server (TCP, or RTU on a pty)."""
        from drivers.sim.modbus_server import ModbusSimServer

        return ModbusSimServer(self, transport, host, port,
                               baud=self.profile.baud or 19200, name="chamber").start()

    # --- register image ----------------------------------------------------------
    def _put(self, regs: list[int], addr: int, value: float) -> None:
        p = self.profile
        words = encode_value(value, p.value_encoding, p.word_order, p.value_scale)
        regs[addr:addr + len(words)] = words

    def _get(self, regs: list[int], addr: int) -> float:
        p = self.profile
        return decode_value(regs[addr:addr + p.value_width], p.value_encoding, p.word_order,
                            p.value_scale)

    @property
    def setpoint_c(self) -> float:
        """The setpoint as written to the controller, deg C."""
        return self._get(self.hr, self.profile.holding["setpoint"])

    @property
    def ramp_c_min(self) -> float:
        """The ramp limit as written, deg C per minute (0: none)."""
        return self._get(self.hr, self.profile.holding["ramp_rate"])

    @property
    def mode(self) -> str:
        """'off', 'auto', or 'unknown(N)' for a value the profile does not name."""
        raw = self.hr[self.profile.holding["mode"]]
        names = {v: k for k, v in self.profile.modes.items()}
        return names.get(raw, f"unknown({raw})")

    def _heating(self) -> bool:
        return self.mode == "auto" and not self.tripped and "sensor_break" not in self.faults

    def input_registers(self) -> list[int]:
        """The whole input register image at the world's current time."""
        with self.lock:
            if self._frozen_inputs is not None:
                return list(self._frozen_inputs)
            now = self.world.now()
            self._advance(now)
            p = self.profile
            regs = [0] * (max(p.inputs.values()) + 2)
            if "sensor_break" in self.faults:
                air = p.sensor_break_c
            else:
                air = self._air + self.rng.gauss(0.0, self.config.noise_c)
            self._put(regs, p.inputs["air"], _clamp(air, p))
            self._put(regs, p.inputs["working_setpoint"], _clamp(self._wsp, p))
            self._put(regs, p.inputs["heater_output"], self._heater)
            regs[p.inputs["status"]] = self._status_word()
            hb = int(now / self.config.heartbeat_period_s)
            regs[p.inputs["heartbeat"]] = hb & 0xFFFF
            return regs

    def write_holding(self, address: int, values: list[int]) -> list[int]:
        """Apply a write; returns the values to store (the command reads back 0 once taken,
        a setpoint is clamped to the rated range as a controller's SP limits do)."""
        with self.lock:
            now = self.world.now()
            self._advance(now)
            p = self.profile
            was_auto = self.mode == "auto"
            image = list(self.hr)
            image[address:address + len(values)] = values
            sp_addr = p.holding["setpoint"]
            if address <= sp_addr < address + len(values):
                sp = self._get(image, sp_addr)
                clamped = min(max(sp, p.min_c), p.max_c) if math.isfinite(sp) else self._wsp
                self._put(image, sp_addr, clamped)
                self.log.entries.append((now, f"setpoint:{clamped:g}"))
            cmd_addr = p.holding["command"]
            if address <= cmd_addr < address + len(values):
                cmd = image[cmd_addr]
                names = {v: k for k, v in p.commands.items()}
                name = names.get(cmd, f"unknown({cmd})")
                self.log.entries.append((now, name))
                if name == "reset_alarm":
                    self.alarm = False
                    if self._air < self.config.trip_c:
                        self.tripped = False
                image[cmd_addr] = 0
            self.hr = image
            mode = self.mode
            if address <= p.holding["mode"] < address + len(values):
                self.log.entries.append((now, f"mode:{mode}"))
            if mode == "auto" and not was_auto:
                self._wsp = self._air   # a controller starts its ramp from the process value
            return list(image[address:address + len(values)])

    # --- physics -----------------------------------------------------------------
    def _advance(self, now: float) -> None:
        """Integrate the thermal state from its last time up to `now`."""
        c = self.config
        while self._t < now:
            dt = min(c.step_s, now - self._t)
            self._step(dt)
            self._t += dt
            self._history.append((self._t, self._probe))

    def _step(self, dt: float) -> None:
        c = self.config
        amb = c.ambient_c
        loss = (self._air - amb) / c.loss_tau_s   # deg C/s lost to the room
        if self._heating():
            sp = self.setpoint_c
            ramp = self.ramp_c_min / 60.0
            if ramp > 0:
                step = ramp * dt
                self._wsp += max(-step, min(step, sp - self._wsp))
            else:
                self._wsp = sp
            want = (self._wsp - self._air) / c.air_tau_s + loss
            heat = min(1.0, want / c.heat_max_c_s) if want >= 0 else 0.0
            cool = min(1.0, -want / c.cool_max_c_s) if want < 0 else 0.0
            self._heater = 100.0 * (heat - cool)
            rate = heat * c.heat_max_c_s - cool * c.cool_max_c_s - loss
            target = self._air + rate * dt
            # never overshoot the working setpoint within one step
            if (self._air - self._wsp) * (target - self._wsp) < 0:
                target = self._wsp
            self._air = target
        else:
            self._heater = 0.0
            self._air = amb + (self._air - amb) * math.exp(-dt / c.loss_tau_s)
            if self.mode != "auto":
                self._wsp = self._air   # the controller tracks the air while off
        self._probe += (self._air - self._probe) * (1.0 - math.exp(-dt / c.probe_tau_s))
        if self._air > c.trip_c:
            self.tripped = True

    def probe_temp_at(self, t: float) -> float:
        """The probe's true temperature at world time `t` (for the probe simulator)."""
        with self.lock:
            if t >= self._t:
                self._advance(t)
                return self._probe
            # scan back from the newest step: the time asked about is nearly always recent
            h = self._history
            for i in range(len(h) - 1, 0, -1):
                t0, p0 = h[i - 1]
                if t0 <= t:
                    t1, p1 = h[i]
                    return p0 + (p1 - p0) * (t - t0) / (t1 - t0) if t1 > t0 else p1
            return h[0][1]

    def state(self) -> ThermalState:
        """The true state now (no sensor noise)."""
        with self.lock:
            now = self.world.now()
            self._advance(now)
            return ThermalState(now, self._air, self._probe, self._wsp, self._heater)

    def _status_word(self) -> int:
        p = self.profile
        bits = p.status_bits
        auto = self._heating()
        sp = self.setpoint_c
        on = {
            "at_setpoint": auto and self._wsp == sp
            and abs(self._air - sp) <= self.config.band_c,
            "ramping": auto and self._wsp != sp,
            "alarm": self.alarm,
            "sensor_break": "sensor_break" in self.faults,
            "over_temperature": self.tripped,
        }
        word = 0
        for name, value in on.items():
            if value:
                word |= 1 << bits[name]
        return word

    # --- fault injection -----------------------------------------------------------
    def inject(self, fault: str) -> None:
        """Make a fault happen: alarm, sensor_break, over_temperature, silence,
        frozen_heartbeat, modbus_exception."""
        if fault not in CHAMBER_FAULTS:
            raise ValueError(f"unknown chamber fault {fault!r}; expected one of "
                             + ", ".join(CHAMBER_FAULTS))
        with self.lock:
            now = self.world.now()
            self._advance(now)
            self.log.entries.append((now, f"inject:{fault}"))
            if fault == "alarm":
                self.alarm = True
            elif fault == "over_temperature":
                self.tripped = True
            elif fault == "frozen_heartbeat":
                self._frozen_inputs = None
                self._frozen_inputs = self.input_registers()
                self.faults.add(fault)
            else:
                self.faults.add(fault)

    def clear(self, fault: str) -> None:
        """Undo an injected condition (mend the sensor, unfreeze, answer again); latched
        alarms and trips stay until reset_alarm."""
        with self.lock:
            if fault == "frozen_heartbeat":
                self._frozen_inputs = None
            self.faults.discard(fault)


def _clamp(value: float, p: ChamberProfile) -> float:
    """A value the register can hold (an int16 saturates as a controller's display does)."""
    if p.value_encoding != "int16":
        return value
    top = 32767 / p.value_scale
    return max(-top - 1 / p.value_scale, min(top, value))
