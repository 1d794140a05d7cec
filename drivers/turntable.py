"""The turntable driver: a three-axis table commanded over Modbus (TCP or RTU), with the
register map, encoding, limits and timeouts of a `TurntableProfile`.

Every failure raises its own `drivers.errors` class; a failure during a move or homing
always sends stop first. Limits are checked before anything is sent.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from drivers.errors import (
    EmergencyStop,
    FollowingError,
    HeartbeatFrozen,
    LimitReached,
    ModbusExceptionError,
    MoveInterrupted,
    MoveTimeout,
    NoResponse,
    NotHomed,
    TargetOutOfLimits,
    TurntableError,
    TurntableFault,
)
from drivers.modbus_link import Client, call, make_client, where
from drivers.numeric import is_number
from drivers.profiles import TurntableProfile
from drivers.registers import bit, decode_angle, encode_angle
from drivers.types import Attitude, TurntableStatus

AXES = ("alpha", "theta", "phi")


class Turntable:
    """A three-axis turntable behind a Modbus controller, described by a profile."""

    def __init__(self, profile: TurntableProfile) -> None:
        self.profile = profile
        self._client: Client | None = None
        self._lock = threading.RLock()
        self._hb_value: int | None = None
        self._hb_changed = 0.0
        self._in_span = _span(profile.inputs)
        self.on_status: Callable[[TurntableStatus], None] | None = None
        self._target: tuple[float, float, float] | None = None
        # Set by interrupt() from another thread: the move in progress ends, none starts.
        self._interrupted = threading.Event()

    # --- connection ----------------------------------------------------------------
    def connect(self, configure: bool = True) -> Turntable:
        """Open the Modbus link, check the controller answers, and set the profile speed
        (`configure=False`: write nothing, e.g. for a pre-flight that only looks)."""
        p = self.profile
        self._client = make_client(p)
        self._interrupted.clear()
        if not self._client.connect():
            self._client = None
            raise NoResponse(f"turntable: cannot connect to {where(p)}")
        self.status()
        if configure:
            self.set_speed(p.speed_deg_s)
        return self

    def close(self) -> None:
        """Close the Modbus link (does not move or stop the table)."""
        with self._lock:
            if self._client is not None:
                self._client.close()
                self._client = None

    def __enter__(self) -> Turntable:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- raw Modbus --------------------------------------------------------------------
    def _call(self, what: str, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
        if self._client is None:
            raise NoResponse("turntable: not connected (call connect() first)")
        with self._lock:
            return call(self.profile, "turntable", what, fn, *args, no_response=NoResponse,
                        modbus_exception=ModbusExceptionError, **kw)

    def _write(self, address: int, values: list[int], what: str) -> None:
        client = self._client
        if client is None:
            raise NoResponse("turntable: not connected (call connect() first)")
        if len(values) == 1:
            self._call(what, client.write_register, address, values[0])
        else:
            self._call(what, client.write_registers, address, values)

    def _command(self, name: str) -> None:
        p = self.profile
        self._write(p.holding["command"], [p.commands[name]], f"command {name}")

    def _angle_words(self, value: float) -> list[int]:
        p = self.profile
        return encode_angle(value, p.angle_encoding, p.word_order, p.angle_scale)

    # --- reading -------------------------------------------------------------------
    def status(self) -> TurntableStatus:
        """Read attitude, status bits, fault code and heartbeat in one request."""
        p = self.profile
        client = self._client
        if client is None:
            raise NoResponse("turntable: not connected (call connect() first)")
        start, count = self._in_span
        rr = self._call("read status", client.read_input_registers, start, count=count)
        regs = list(rr.registers)

        def word(key: str) -> int:
            return int(regs[p.inputs[key] - start])

        def angle(key: str) -> float:
            a = p.inputs[key] - start
            return decode_angle(regs[a:a + 2], p.angle_encoding, p.word_order, p.angle_scale)

        raw = word("status")
        sb = p.status_bits
        st = TurntableStatus(
            homed=bit(raw, sb["homed"]), moving=bit(raw, sb["moving"]),
            in_position=bit(raw, sb["in_position"]), fault=bit(raw, sb["fault"]),
            estop=bit(raw, sb["estop"]), limit=bit(raw, sb["limit"]),
            fault_code=word("fault_code"), heartbeat=word("heartbeat"),
            attitude=Attitude(angle("actual_alpha"), angle("actual_theta"),
                              angle("actual_phi")),
            raw_status=raw,
        )
        self._watch_heartbeat(st.heartbeat)
        if self.on_status is not None:
            self.on_status(st)
        return st

    def attitude(self) -> Attitude:
        """The actual attitude, degrees."""
        return self.status().attitude

    def _watch_heartbeat(self, value: int) -> None:
        now = time.monotonic()
        if value != self._hb_value:
            self._hb_value, self._hb_changed = value, now
            return
        stale = now - self._hb_changed
        if stale > self.profile.heartbeat_timeout_s:
            raise HeartbeatFrozen(
                f"turntable: heartbeat stuck at {value} for {stale:.2f} s "
                f"(limit {self.profile.heartbeat_timeout_s:g} s): controller not updating")

    def check_heartbeat(self) -> None:
        """Watch the heartbeat for up to the profile's limit; raise HeartbeatFrozen if it
        does not move."""
        p = self.profile
        t0 = time.monotonic()
        first = self.status().heartbeat
        while time.monotonic() - t0 <= p.heartbeat_timeout_s:
            time.sleep(p.poll_interval_s)
            if self.status().heartbeat != first:
                return
        raise HeartbeatFrozen(
            f"turntable: heartbeat stuck at {first} for {time.monotonic() - t0:.2f} s "
            f"(limit {p.heartbeat_timeout_s:g} s): controller not updating")

    def raise_for_fault(self, st: TurntableStatus) -> None:
        """Turn a status word's fault into its exception."""
        fc = self.profile.fault_codes
        att = st.attitude
        where = (f" at alpha={att.alpha_deg:.3f} theta={att.theta_deg:.3f} "
                 f"phi={att.phi_deg:.3f} deg")
        if st.estop or (st.fault and st.fault_code == fc["estop"]):
            raise EmergencyStop("turntable: emergency stop" + where
                                + "; release it, then reset()", st.fault_code)
        if not st.fault and not st.limit:
            return
        code = st.fault_code
        if code == fc["following_error"]:
            raise FollowingError("turntable: following error" + where, code)
        if code == fc["limit"] or st.limit:
            raise LimitReached("turntable: limit switch hit" + where, code)
        if code == fc["not_homed"]:
            raise NotHomed("turntable: not homed; call home() first", code)
        if code == fc["target_out_of_range"]:
            raise TurntableFault("turntable: controller rejected the target as out of range",
                                 code)
        raise TurntableFault(f"turntable: fault code {code}" + where, code)

    # --- motion --------------------------------------------------------------------
    def set_speed(self, deg_s: float) -> None:
        """Set the speed limit for every axis, deg/s (capped by the profile's axes)."""
        top = min(ax.max_speed_deg_s for ax in self.profile.axes)
        if not is_number(deg_s):
            raise TargetOutOfLimits(f"turntable: speed {deg_s!r} is not a number; expected "
                                    f"deg/s in 0..{top:g}")
        if not 0 < deg_s <= top:
            raise TargetOutOfLimits(f"turntable: speed {deg_s} deg/s outside 0..{top:g}")
        self._write(self.profile.holding["speed"], self._angle_words(deg_s), "set speed")

    @property
    def speed_deg_s(self) -> float:
        """The controller's speed limit for every axis, deg/s (read back from it)."""
        p = self.profile
        client = self._client
        if client is None:
            raise NoResponse("turntable: not connected (call connect() first)")
        rr = self._call("read speed", client.read_holding_registers, p.holding["speed"],
                        count=2)
        return decode_angle(list(rr.registers), p.angle_encoding, p.word_order, p.angle_scale)

    @speed_deg_s.setter
    def speed_deg_s(self, value: float) -> None:
        self.set_speed(value)

    def check_target(self, alpha_deg: float, theta_deg: float, phi_deg: float) -> None:
        """Raise TargetOutOfLimits if a target lies outside the profile's limits."""
        for ax, value in zip(self.profile.axes, (alpha_deg, theta_deg, phi_deg), strict=True):
            if not is_number(value):
                raise TargetOutOfLimits(
                    f"turntable: {ax.name}={value!r} is not a number; expected deg within "
                    f"the profile's limits {ax.min_deg:g}..{ax.max_deg:g} ({self.profile.path})")
            if not (math.isfinite(value)
                    and ax.min_deg <= value <= ax.max_deg):
                raise TargetOutOfLimits(
                    f"turntable: {ax.name}={value!r} deg outside the profile's limits "
                    f"{ax.min_deg:g}..{ax.max_deg:g} deg ({self.profile.path})")

    def start_move(self, alpha_deg: float, theta_deg: float, phi_deg: float) -> None:
        """Check limits, write the target and command the move; returns without waiting."""
        self.check_target(alpha_deg, theta_deg, phi_deg)
        self._refuse_if_interrupted("move")
        p = self.profile
        target = (float(alpha_deg), float(theta_deg), float(phi_deg))
        keys = ("target_alpha", "target_theta", "target_phi")
        with self._guard():
            if [p.holding[k] for k in keys] == [p.holding[keys[0]] + 2 * i for i in range(3)]:
                words = [w for v in target for w in self._angle_words(v)]
                self._write(p.holding[keys[0]], words, "write target")
            else:   # not contiguous: one write per axis
                for key, value in zip(keys, target, strict=True):
                    self._write(p.holding[key], self._angle_words(value), f"write {key}")
            self._command("move")
        self._target = target

    def wait_in_position(self, timeout: float | None = None) -> Attitude:
        """Wait for the move started by start_move() to end in position, or raise."""
        if self._target is None:
            raise MoveTimeout("turntable: no move to wait for (call start_move() first)")
        with self._guard():
            return self._wait(self._target, timeout or self.profile.move_timeout_s, "move")

    def move_to(self, alpha_deg: float, theta_deg: float, phi_deg: float,
                timeout: float | None = None) -> Attitude:
        """Move to a target and return the actual attitude once in position, or raise."""
        self.start_move(alpha_deg, theta_deg, phi_deg)
        return self.wait_in_position(timeout)

    def home(self, timeout: float | None = None) -> Attitude:
        """Home every axis and wait until the controller reports homed and at rest."""
        self._refuse_if_interrupted("homing")
        with self._guard():
            self.raise_for_fault(self.status())
            self._command("home")
            return self._wait(None, timeout or self.profile.home_timeout_s, "homing")

    def stop(self, wait: bool = True) -> None:
        """Stop every axis (decelerate to rest); `wait=False` sends without awaiting a reply."""
        if wait:
            self._command("stop")
            return
        p = self.profile
        client = self._client
        if client is not None:
            self._call("command stop", client.write_register, p.holding["command"],
                       p.commands["stop"], no_response_expected=True)

    def interrupt(self) -> None:
        """Stop the table now, from any thread: a move or homing being waited for raises
        MoveInterrupted at its next poll, and every later move or homing is refused until
        `connect()` (an operator's Ctrl-C must not be followed by another move)."""
        self._interrupted.set()
        try:
            self.stop()
        except TurntableError:
            # Silent or closed line: one more try without waiting for the answer.
            with contextlib.suppress(TurntableError):
                self.stop(wait=False)
            raise

    def _refuse_if_interrupted(self, what: str) -> None:
        if self._interrupted.is_set():
            raise MoveInterrupted(f"turntable: {what} refused: the table was interrupted")

    def reset(self) -> None:
        """Clear a latched fault (after the emergency stop is released)."""
        self._command("reset")

    @contextlib.contextmanager
    def _guard(self) -> Iterator[None]:
        """On any failure while moving, send stop (best effort) and re-raise."""
        try:
            yield
        except (TurntableError, KeyboardInterrupt) as exc:
            # A silent controller gets its stop without waiting for an answer, so the
            # caller hears of the failure within the profile's timeout.
            with contextlib.suppress(TurntableError):
                self.stop(wait=not isinstance(exc, NoResponse))
            raise

    def _wait(self, target: tuple[float, float, float] | None, timeout: float,
              what: str) -> Attitude:
        """Poll until in position at `target` (None: homed), raising on any fault."""
        p = self.profile
        t0 = time.monotonic()
        deadline = t0 + timeout
        self._hb_changed = max(self._hb_changed, t0)   # fresh heartbeat window per move
        while True:
            st = self.status()
            self.raise_for_fault(st)
            if self._interrupted.is_set():
                att = st.attitude
                raise MoveInterrupted(
                    f"turntable: {what} interrupted; stopped at alpha={att.alpha_deg:.3f} "
                    f"theta={att.theta_deg:.3f} phi={att.phi_deg:.3f}")
            if target is None:
                if st.homed and st.in_position and not st.moving:
                    return st.attitude
            elif st.in_position and not st.moving and _close(st.attitude, target, p):
                return st.attitude
            if time.monotonic() > deadline:
                att = st.attitude
                raise MoveTimeout(
                    f"turntable: {what} not in position after {timeout:g} s (at alpha="
                    f"{att.alpha_deg:.3f} theta={att.theta_deg:.3f} phi={att.phi_deg:.3f})")
            time.sleep(p.poll_interval_s)


def _close(att: Attitude, target: tuple[float, float, float], p: TurntableProfile) -> bool:
    for ax, a, t in zip(p.axes, att.as_tuple(), target, strict=True):
        d = a - t
        if ax.wraps:
            d = (d + 180.0) % 360.0 - 180.0
        if abs(d) > p.in_position_tol_deg:
            return False
    return True


def _span(inputs: Any) -> tuple[int, int]:
    """First address and count of one read that covers every input register in the map."""
    lo = min(inputs.values())
    hi = max(addr + (2 if key.startswith("actual_") else 1) for key, addr in inputs.items())
    return lo, hi - lo
