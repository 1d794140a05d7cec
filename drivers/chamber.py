"""The thermal chamber driver: a PID temperature controller over Modbus (TCP or RTU), with
the register map, encoding, rated range and timeouts of a `ChamberProfile`.

`ChamberDriver` is the interface a run engine uses; `Chamber` implements it for the
reference controller ("modbus-pid"). A controller with other semantics is one module with
a class satisfying `ChamberDriver` plus one entry in `CHAMBER_DRIVERS`; `open_chamber`
picks the class the profile's `[device] driver` names.

Every failure raises its own `drivers.errors` class; setpoints and ramp limits are
checked against the profile's rated range before anything is sent. `safe()` puts the
heater in its safe state (mode off), without waiting for a reply from a silent controller.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

from drivers.errors import (
    ChamberAlarm,
    ChamberHeartbeatFrozen,
    ChamberModbusException,
    ChamberNoResponse,
    OverTemperatureTrip,
    ProfileError,
    SensorBreak,
    SetpointOutOfRange,
)
from drivers.modbus_link import Client, call, make_client, where
from drivers.numeric import is_number
from drivers.profiles import ChamberProfile
from drivers.registers import bit, decode_value, encode_value
from drivers.types import ChamberSettings, ChamberStatus

MODES = ("off", "auto")


class ChamberDriver(Protocol):
    """What a run engine needs from any thermal chamber controller."""

    profile: ChamberProfile
    on_status: Callable[[ChamberStatus], None] | None

    def connect(self) -> ChamberDriver: ...
    def close(self) -> None: ...
    def set_setpoint(self, celsius: float) -> None: ...
    def set_ramp(self, c_per_min: float) -> None: ...
    def set_mode(self, mode: str) -> None: ...
    def reset_alarm(self) -> None: ...
    def status(self) -> ChamberStatus: ...
    def settings(self) -> ChamberSettings: ...
    def check_heartbeat(self) -> None: ...
    def raise_for_fault(self, st: ChamberStatus) -> None: ...
    def check(self) -> ChamberStatus: ...
    def safe(self, wait: bool = True) -> None: ...
    def __enter__(self) -> ChamberDriver: ...
    def __exit__(self, *exc: object) -> None: ...


class Chamber:
    """The reference PID controller: setpoint, ramp, mode, command; air, working setpoint,
    heater output, status bits, heartbeat (docs/drivers.md, "Thermal chamber")."""

    def __init__(self, profile: ChamberProfile) -> None:
        self.profile = profile
        self._client: Client | None = None
        self._lock = threading.RLock()
        self._hb_value: int | None = None
        self._hb_changed = 0.0
        self.on_status: Callable[[ChamberStatus], None] | None = None
        w = profile.value_width
        ends = [addr + (w if key in ("air", "working_setpoint", "heater_output") else 1)
                for key, addr in profile.inputs.items()]
        self._in_span = (min(profile.inputs.values()),
                         max(ends) - min(profile.inputs.values()))

    # --- connection ----------------------------------------------------------------
    def connect(self) -> Chamber:
        """Open the Modbus link and check the controller answers (faults are not raised
        here: a technician connects to a tripped chamber to reset it)."""
        p = self.profile
        self._client = make_client(p)
        if not self._client.connect():
            self._client = None
            raise ChamberNoResponse(f"chamber: cannot connect to {where(p)}; check its "
                                    "power, cable and the address in the chamber profile")
        self.status()
        return self

    def close(self) -> None:
        """Close the Modbus link (leaves the controller as it is)."""
        with self._lock:
            if self._client is not None:
                self._client.close()
                self._client = None

    def __enter__(self) -> Chamber:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- raw Modbus --------------------------------------------------------------------
    def _connected(self) -> Client:
        if self._client is None:
            raise ChamberNoResponse("chamber: not connected (call connect() first)")
        return self._client

    def _call(self, what: str, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
        self._connected()
        with self._lock:
            return call(self.profile, "chamber", what, fn, *args,
                        no_response=ChamberNoResponse,
                        modbus_exception=ChamberModbusException, **kw)

    def _write(self, key: str, values: list[int], what: str, wait: bool = True) -> None:
        client = self._connected()
        address = self.profile.holding[key]
        if not wait:   # a silent controller must not hold up the caller's error
            self._call(what, client.write_register, address, values[0],
                       no_response_expected=True)
        elif len(values) == 1:
            self._call(what, client.write_register, address, values[0])
        else:
            self._call(what, client.write_registers, address, values)

    def _encode(self, value: float) -> list[int]:
        p = self.profile
        return encode_value(value, p.value_encoding, p.word_order, p.value_scale)

    def _decode(self, regs: list[int], offset: int) -> float:
        p = self.profile
        return decode_value(regs[offset:offset + p.value_width], p.value_encoding,
                            p.word_order, p.value_scale)

    # --- commands --------------------------------------------------------------------
    def set_setpoint(self, celsius: float) -> None:
        """Write the setpoint, deg C, after checking it against the rated range."""
        p = self.profile
        if not is_number(celsius):
            raise SetpointOutOfRange(
                f"chamber: setpoint {celsius!r} is not a number; expected deg C in the rated "
                f"range {p.min_c:g}..{p.max_c:g} deg C ({p.path}); nothing was sent")
        if not (math.isfinite(celsius) and p.min_c <= celsius <= p.max_c):
            raise SetpointOutOfRange(
                f"chamber: setpoint {celsius!r} deg C outside the rated range "
                f"{p.min_c:g}..{p.max_c:g} deg C ({p.path}); nothing was sent")
        self._write("setpoint", self._encode(float(celsius)), "write setpoint")

    def set_ramp(self, c_per_min: float) -> None:
        """Write the ramp limit, deg C per minute (0: no limit), after a range check."""
        p = self.profile
        if not is_number(c_per_min):
            raise SetpointOutOfRange(
                f"chamber: ramp limit {c_per_min!r} is not a number; expected deg C/min in "
                f"0..{p.max_ramp_c_min:g} ({p.path}); nothing was sent")
        if not (math.isfinite(c_per_min) and 0 <= c_per_min <= p.max_ramp_c_min):
            raise SetpointOutOfRange(
                f"chamber: ramp limit {c_per_min!r} deg C/min outside 0..{p.max_ramp_c_min:g} "
                f"({p.path}); nothing was sent")
        self._write("ramp_rate", self._encode(float(c_per_min)), "write ramp limit")

    def set_mode(self, mode: str) -> None:
        """Switch the controller 'off' (heater off, drifts to ambient) or to 'auto'."""
        if mode not in MODES:
            raise SetpointOutOfRange(f"chamber: mode {mode!r}; expected one of "
                                     + ", ".join(MODES))
        self._write("mode", [self.profile.modes[mode]], f"set mode {mode}")

    def reset_alarm(self) -> None:
        """Clear a latched alarm or over-temperature trip (the cause must be gone)."""
        self._write("command", [self.profile.commands["reset_alarm"]], "reset alarm")

    def safe(self, wait: bool = True) -> None:
        """Heater to its safe state: mode off. `wait=False` sends without awaiting a reply
        (for a controller that has gone silent)."""
        self._write("mode", [self.profile.modes["off"]], "set mode off", wait=wait)

    # --- reading -------------------------------------------------------------------
    def status(self) -> ChamberStatus:
        """Read air, working setpoint, heater output, status bits and heartbeat at once."""
        p = self.profile
        client = self._connected()
        start, count = self._in_span
        rr = self._call("read status", client.read_input_registers, start, count=count)
        regs = list(rr.registers)

        def at(key: str) -> int:
            return p.inputs[key] - start

        raw = int(regs[at("status")])
        sb = p.status_bits
        broken = bit(raw, sb["sensor_break"])
        air = self._decode(regs, at("air"))
        # Half a count either side: the sentinel survives the int16 scaling exactly.
        if not math.isfinite(air) or abs(air - p.sensor_break_c) <= 0.5 / p.value_scale:
            broken = True
        st = ChamberStatus(
            air_c=None if broken else air,
            working_setpoint_c=self._decode(regs, at("working_setpoint")),
            heater_pct=self._decode(regs, at("heater_output")),
            at_setpoint=bit(raw, sb["at_setpoint"]), ramping=bit(raw, sb["ramping"]),
            alarm=bit(raw, sb["alarm"]), sensor_break=broken,
            over_temperature=bit(raw, sb["over_temperature"]),
            heartbeat=int(regs[at("heartbeat")]), raw_status=raw,
        )
        self._watch_heartbeat(st.heartbeat)
        if self.on_status is not None:
            self.on_status(st)
        return st

    def settings(self) -> ChamberSettings:
        """Setpoint, ramp limit and mode as the controller holds them."""
        p = self.profile
        client = self._connected()
        w = p.value_width
        lo = min(p.holding.values())
        hi = max(addr + (w if key in ("setpoint", "ramp_rate") else 1)
                 for key, addr in p.holding.items())
        rr = self._call("read settings", client.read_holding_registers, lo, count=hi - lo)
        regs = list(rr.registers)
        mode_raw = int(regs[p.holding["mode"] - lo])
        names = {v: k for k, v in p.modes.items()}
        return ChamberSettings(
            setpoint_c=self._decode(regs, p.holding["setpoint"] - lo),
            ramp_c_min=self._decode(regs, p.holding["ramp_rate"] - lo),
            mode=names.get(mode_raw, f"unknown({mode_raw})"),
        )

    def _watch_heartbeat(self, value: int) -> None:
        now = time.monotonic()
        if value != self._hb_value:
            self._hb_value, self._hb_changed = value, now
            return
        stale = now - self._hb_changed
        if stale > self.profile.heartbeat_timeout_s:
            raise ChamberHeartbeatFrozen(
                f"chamber: heartbeat stuck at {value} for {stale:.2f} s (limit "
                f"{self.profile.heartbeat_timeout_s:g} s): controller not updating; "
                "power-cycle it, then connect again")

    def check_heartbeat(self) -> None:
        """Watch the heartbeat for up to the profile's limit; raise ChamberHeartbeatFrozen
        if it does not move."""
        p = self.profile
        t0 = time.monotonic()
        first = self.status().heartbeat
        while time.monotonic() - t0 <= p.heartbeat_timeout_s:
            time.sleep(min(p.poll_interval_s, p.heartbeat_timeout_s / 4))
            if self.status().heartbeat != first:
                return
        raise ChamberHeartbeatFrozen(
            f"chamber: heartbeat stuck at {first} for {time.monotonic() - t0:.2f} s "
            f"(limit {p.heartbeat_timeout_s:g} s): controller not updating; power-cycle "
            "it, then connect again")

    def raise_for_fault(self, st: ChamberStatus) -> None:
        """Turn the status bits' fault into its exception (the worst one first)."""
        where_ = (f" (air {st.air_c:.1f} deg C)" if st.air_c is not None else "")
        if st.over_temperature:
            raise OverTemperatureTrip(
                "chamber: over-temperature trip, heater off" + where_
                + "; let it cool, find the cause, then reset_alarm()", st.air_c)
        if st.sensor_break:
            raise SensorBreak("chamber: air sensor broken (open or shorted); check the "
                              "sensor and its wiring, then reset_alarm()", None)
        if st.alarm:
            raise ChamberAlarm("chamber: alarm latched" + where_
                               + "; read the cause on the controller, then reset_alarm()",
                               st.air_c)

    def check(self) -> ChamberStatus:
        """Read the status and raise its fault, if any: one poll of a run engine."""
        st = self.status()
        self.raise_for_fault(st)
        return st


# driver name in a profile's [device] driver -> the class that speaks it
CHAMBER_DRIVERS: dict[str, Callable[[ChamberProfile], ChamberDriver]] = {
    "modbus-pid": Chamber,
}


def open_chamber(profile: ChamberProfile) -> ChamberDriver:
    """The driver the profile names (not yet connected)."""
    try:
        factory = CHAMBER_DRIVERS[profile.driver]
    except KeyError:
        raise ProfileError(profile.path, "device.driver",
                           f"unknown chamber driver {profile.driver!r}; expected one of "
                           + ", ".join(sorted(CHAMBER_DRIVERS))) from None
    return factory(profile)

