"""The turntable driver against the simulated controller over real Modbus TCP and RTU."""

from __future__ import annotations

import dataclasses
import struct
import time
from pathlib import Path

import pytest
from pymodbus.client import ModbusTcpClient

from drivers.errors import (
    EmergencyStop,
    FollowingError,
    HeartbeatFrozen,
    LimitReached,
    ModbusExceptionError,
    MoveTimeout,
    NoResponse,
    NotHomed,
    TargetOutOfLimits,
    TurntableFault,
)
from drivers.profiles import load_turntable_profile, reference_profile
from drivers.sim import TurntableSimConfig, start_simulated_bench
from drivers.turntable import Turntable

FAST = TurntableSimConfig(speed_scale=20.0)


@pytest.fixture
def bench():
    b = start_simulated_bench(config=FAST)
    yield b
    b.stop()


@pytest.fixture
def table(bench):
    t = Turntable(bench.turntable_profile).connect()
    yield t
    t.close()


def _stop_reached_server(bench, since: float) -> bool:
    """Whether a stop command reached the server after `since` (it may lag the raise by
    the server's own processing, so wait a moment)."""
    prof = bench.turntable_profile
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        if (prof.commands["stop"],) in bench.server.writes(prof.holding["command"], since):
            return True
        time.sleep(0.02)
    return False


def _stops_after(bench, t_inject: float) -> list[str]:
    return [name for t, name in bench.turntable.log.entries if t >= t_inject and name == "stop"]


@pytest.mark.parametrize("transport", ["tcp", "rtu"])
def test_home_then_move_arrives_within_tolerance(transport):
    with start_simulated_bench(config=FAST, transport=transport) as b:
        with Turntable(b.turntable_profile) as t:
            t.home()
            assert t.status().homed
            att = t.move_to(350.0, 91.5, 12.25)
            tol = b.turntable_profile.in_position_tol_deg
            assert abs((att.alpha_deg - 350.0 + 180) % 360 - 180) <= tol
            assert abs(att.theta_deg - 91.5) <= tol
            assert abs(att.phi_deg - 12.25) <= tol
            st = t.status()
            assert st.in_position and not st.moving and not st.fault


def test_move_before_home_raises_not_homed_and_sends_stop(bench, table):
    with pytest.raises(NotHomed, match="home"):
        table.move_to(10, 10, 10)
    assert bench.turntable.log.names()[-2:] == ["move", "stop"]


def test_target_outside_limits_is_refused_before_anything_is_sent(bench, table):
    table.home()
    before = list(bench.turntable.log.names())
    hr_before = list(bench.turntable.hr)
    for bad in [(10, 180.5, 0), (-1, 10, 0), (10, 10, 360.1), (float("nan"), 0, 0)]:
        with pytest.raises(TargetOutOfLimits, match="limits"):
            table.move_to(*bad)
    assert bench.turntable.log.names() == before
    assert bench.turntable.hr == hr_before


def test_profile_limits_narrower_than_the_protocol_are_enforced(bench):
    prof = bench.turntable_profile
    axes = (prof.axes[0], dataclasses.replace(prof.axes[1], max_deg=120.0), prof.axes[2])
    with Turntable(dataclasses.replace(prof, axes=axes)) as t:
        t.home()
        with pytest.raises(TargetOutOfLimits, match="theta=130"):
            t.move_to(0, 130, 0)
        t.move_to(0, 120, 0)


def test_move_timeout_raises_and_sends_stop(bench, table):
    table.home()
    t0 = bench.world.now()
    with pytest.raises(MoveTimeout, match="not in position after 0.05 s"):
        table.move_to(180, 170, 180, timeout=0.05)
    assert _stops_after(bench, t0)


def _move_in_background_and_inject(bench, table, fault, exc_type, limit_s):
    """Start a long move, inject `fault` mid-move; the move must raise exc_type within
    limit_s of the injection, and stop must have been sent after the injection."""
    import threading

    table.home()
    result: dict[str, object] = {}

    def run() -> None:
        try:
            table.move_to(180, 170, 180, timeout=30)
        except Exception as exc:  # noqa: BLE001 - the test inspects it
            result["exc"] = exc
            result["t"] = time.monotonic()

    th = threading.Thread(target=run)
    th.start()
    time.sleep(0.1)
    assert bench.turntable.moving
    t_inject = time.monotonic()
    w_inject = bench.world.now()
    bench.turntable.inject(fault)
    th.join(timeout=10)
    assert isinstance(result.get("exc"), exc_type), result
    assert float(result["t"]) - t_inject <= limit_s  # type: ignore[arg-type]
    return result["exc"], w_inject


def test_emergency_stop_during_move(bench, table):
    prof = bench.turntable_profile
    exc, w = _move_in_background_and_inject(bench, table, "estop", EmergencyStop,
                                            2 * prof.timeout_s)
    assert "emergency stop" in str(exc) and exc.fault_code == 5
    assert _stops_after(bench, w)
    # the fault holds until the stop is released and reset
    table.reset()
    with pytest.raises(EmergencyStop):
        table.move_to(1, 1, 1)
    bench.turntable.clear("estop")
    table.reset()
    table.move_to(1, 1, 1)


def test_following_error_during_move(bench, table):
    exc, w = _move_in_background_and_inject(bench, table, "following_error", FollowingError,
                                            2 * bench.turntable_profile.timeout_s)
    assert exc.fault_code == 2 and "following error" in str(exc)
    assert _stops_after(bench, w)


def test_limit_switch_during_move(bench, table):
    exc, w = _move_in_background_and_inject(bench, table, "limit", LimitReached,
                                            2 * bench.turntable_profile.timeout_s)
    assert exc.fault_code == 3
    assert _stops_after(bench, w)


def test_frozen_heartbeat_during_move(bench, table):
    prof = bench.turntable_profile
    _, w = _move_in_background_and_inject(bench, table, "frozen_heartbeat", HeartbeatFrozen,
                                          2 * prof.heartbeat_timeout_s)
    assert _stops_after(bench, w)


def test_silent_controller_during_move(bench, table):
    prof = bench.turntable_profile
    since = time.monotonic()
    exc, _ = _move_in_background_and_inject(bench, table, "silence", NoResponse,
                                            2 * prof.timeout_s)
    assert "no answer" in str(exc)
    # the controller did not answer, but it was told to stop all the same
    assert _stop_reached_server(bench, since)
    # and once it answers again the same driver carries on
    bench.turntable.clear("silence")
    assert table.status().homed


def test_modbus_exception_during_move(bench, table):
    prof = bench.turntable_profile
    since = time.monotonic()
    exc, _ = _move_in_background_and_inject(bench, table, "modbus_exception",
                                            ModbusExceptionError, 2 * prof.timeout_s)
    assert exc.exception_code == 4 and "device failure" in str(exc)
    assert _stop_reached_server(bench, since)


def test_controller_rejecting_a_target_raises_turntable_fault(tmp_path: Path):
    """The controller's own range check (fault code 1) when its limits are narrower than
    the driver's profile says: a TurntableFault with the code, and stop is sent."""
    text = reference_profile("turntable-tcp").read_text()
    narrow = tmp_path / "narrow.toml"
    narrow.write_text(text.replace("max_deg = 180.0", "max_deg = 120.0"))
    with start_simulated_bench(config=FAST, turntable_profile=narrow) as b:
        wide = dataclasses.replace(load_turntable_profile(reference_profile("turntable-tcp")),
                                   port=b.server.port)
        with Turntable(wide) as t:
            t.home()
            with pytest.raises(TurntableFault, match="rejected the target") as err:
                t.move_to(10, 150, 10)
            assert err.value.fault_code == 1
            assert b.turntable.log.names()[-2:] == ["move", "stop"]
            t.reset()
            t.move_to(10, 110, 10)


def test_set_speed_writes_the_speed_register_and_checks_the_axes(bench, table):
    table.set_speed(7.5)
    assert table.speed_deg_s == 7.5
    table.speed_deg_s = 12.0
    assert table.speed_deg_s == 12.0
    table.set_speed(7.5)
    prof = bench.turntable_profile
    a = prof.holding["speed"]
    assert struct.unpack(">f", struct.pack(">HH", *bench.turntable.hr[a:a + 2]))[0] == 7.5
    with pytest.raises(TargetOutOfLimits, match="speed 31 deg/s outside 0..30"):
        table.set_speed(31)


def test_simulators_shut_down_every_thread_and_descriptor():
    import os
    import threading

    def fds() -> int:
        return len(os.listdir("/proc/self/fd"))

    before_threads = {t.name for t in threading.enumerate()}
    before_fds = fds()
    for transport in ("tcp", "rtu"):
        with start_simulated_bench(config=FAST, transport=transport) as b, \
                Turntable(b.turntable_profile) as t:
            t.home()
    time.sleep(0.1)
    assert {t.name for t in threading.enumerate()} == before_threads
    assert fds() == before_fds


def test_nothing_listening_raises_no_response():
    prof = load_turntable_profile(reference_profile("turntable-tcp"))
    prof = dataclasses.replace(prof, port=1)   # nothing listens on port 1
    with pytest.raises(NoResponse, match="cannot connect to 127.0.0.1:1"):
        Turntable(prof).connect()


def test_int32_scaled_low_word_first_profile(tmp_path: Path):
    """A controller that sends angles as int32 millidegrees, low word first: the sim and
    the driver both follow the profile, and a plain Modbus read decodes by the rule."""
    text = reference_profile("turntable-tcp").read_text()
    text = text.replace('angle = "float32"', 'angle = "int32"\nscale = 1000.0')
    text = text.replace('word_order = "big"', 'word_order = "little"')
    path = tmp_path / "int32.toml"
    path.write_text(text)
    prof = load_turntable_profile(path)
    with start_simulated_bench(config=FAST, turntable_profile=prof) as b, \
            Turntable(b.turntable_profile) as t:
        t.home()
        t.move_to(123.456, 78.9, 300.0)
        c = ModbusTcpClient("127.0.0.1", port=b.server.port, timeout=1)
        c.connect()
        regs = c.read_input_registers(0, count=6, device_id=1).registers
        c.close()
        lo, hi = regs[0], regs[1]
        counts = struct.unpack(">i", struct.pack(">HH", hi, lo))[0]
        assert abs(counts - 123456) <= 10    # millidegrees, within the 0.01 deg tolerance
        assert abs(t.attitude().theta_deg - 78.9) <= 0.01


def test_check_heartbeat_passes_on_a_live_controller_and_raises_on_a_frozen_one(bench, table):
    table.check_heartbeat()
    bench.turntable.inject("frozen_heartbeat")
    t0 = time.monotonic()
    with pytest.raises(HeartbeatFrozen, match="heartbeat stuck"):
        table.check_heartbeat()
    assert time.monotonic() - t0 <= 2 * bench.turntable_profile.heartbeat_timeout_s
