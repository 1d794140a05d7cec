"""The chamber driver against the simulated controller over real Modbus TCP and RTU:
commands round-trip in both encodings, a setpoint outside the rating never leaves the
host, and every fault raises its own class with the heater sent to its safe state."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Iterator

import pytest
from chamber_helpers import float32_profile, wait_for

from drivers.chamber import CHAMBER_DRIVERS, Chamber, open_chamber
from drivers.errors import (
    ChamberAlarm,
    ChamberFault,
    ChamberHeartbeatFrozen,
    ChamberModbusException,
    ChamberNoResponse,
    DriverError,
    OverTemperatureTrip,
    ProfileError,
    SensorBreak,
    SetpointOutOfRange,
)
from drivers.guard import safe_on_fault
from drivers.profiles import load_chamber_profile, reference_profile
from drivers.sim import SimulatedBench, TurntableSimConfig, start_simulated_bench
from drivers.turntable import Turntable

FAST_TABLE = TurntableSimConfig(speed_scale=20.0)


@pytest.fixture
def bench() -> Iterator[SimulatedBench]:
    with start_simulated_bench(config=FAST_TABLE, chamber=True, time_scale=200.0) as b:
        yield b


@pytest.fixture
def chamber(bench: SimulatedBench) -> Iterator[Chamber]:
    assert bench.chamber_profile is not None
    with Chamber(bench.chamber_profile) as c:
        yield c


def _mode_off_reached_server(bench: SimulatedBench, since: float) -> bool:
    """Whether a write of mode := off reached the chamber's server after `since` (answered
    or not: a silent controller still receives it)."""
    prof, server = bench.chamber_profile, bench.chamber_server
    assert prof is not None and server is not None
    off = (prof.modes["off"],)
    try:
        wait_for("mode off written", lambda: off in server.writes(prof.holding["mode"], since),
                 timeout=1.0)
    except AssertionError:
        return False
    return True


def _heat(chamber: Chamber, celsius: float = 60.0) -> None:
    chamber.set_ramp(0.0)
    chamber.set_setpoint(celsius)
    chamber.set_mode("auto")


@pytest.mark.parametrize("transport", ["tcp", "rtu"])
@pytest.mark.parametrize("encoding", ["int16", "float32"])
def test_commands_round_trip_and_negative_temperatures_decode(transport, encoding, tmp_path):
    prof = (float32_profile(tmp_path) if encoding == "float32"
            else load_chamber_profile(reference_profile("chamber-tcp")))
    with start_simulated_bench(config=FAST_TABLE, chamber=prof, chamber_transport=transport,
                               time_scale=600.0) as b:
        assert b.chamber_profile is not None and b.chamber is not None
        assert b.chamber_profile.device_id == 2
        with Chamber(b.chamber_profile) as c:
            c.set_ramp(6.5)
            c.set_setpoint(-20.5)
            c.set_mode("auto")
            s = c.settings()
            assert s.mode == "auto"
            assert abs(s.setpoint_c + 20.5) < 1e-3 and abs(s.ramp_c_min - 6.5) < 1e-3
            assert abs(b.chamber.setpoint_c + 20.5) < 1e-3   # what the controller holds
            st = wait_for("air below -15 deg C",
                          lambda: (st := c.status()).air_c is not None
                          and st.air_c < -15.0 and st)
            assert st.heater_pct < 0          # cooling reads as negative output
            assert st.working_setpoint_c < -15.0
            truth = b.chamber.state()
            assert st.air_c is not None and abs(st.air_c - truth.air_c) < 1.0


def test_out_of_range_setpoint_or_ramp_is_refused_before_anything_is_sent(bench, chamber):
    prof, server = bench.chamber_profile, bench.chamber_server
    since = time.monotonic()
    for bad in (180.5, -40.1, math.nan, math.inf):
        with pytest.raises(SetpointOutOfRange, match=r"rated range -40\.\.180 deg C"):
            chamber.set_setpoint(bad)
    for bad in (10.5, -1.0, math.nan):
        with pytest.raises(SetpointOutOfRange, match=r"ramp limit .* outside 0\.\.10"):
            chamber.set_ramp(bad)
    with pytest.raises(SetpointOutOfRange, match="expected one of off, auto"):
        chamber.set_mode("manual")
    with pytest.raises(SetpointOutOfRange):
        chamber.set_setpoint("50")   # type: ignore[arg-type]  # hostile input, not a number
    assert server.writes(prof.holding["setpoint"], since) == []
    assert server.writes(prof.holding["ramp_rate"], since) == []
    assert server.writes(prof.holding["mode"], since) == []
    chamber.set_setpoint(180.0)   # the rating's edges are allowed
    chamber.set_setpoint(-40.0)
    assert len(server.writes(prof.holding["setpoint"], since)) == 2


@pytest.mark.parametrize("fault, cls, text", [
    ("alarm", ChamberAlarm, "alarm latched"),
    ("sensor_break", SensorBreak, "sensor broken"),
    ("over_temperature", OverTemperatureTrip, "over-temperature trip"),
])
def test_each_status_fault_raises_its_class_and_the_heater_goes_off(bench, chamber, fault,
                                                                    cls, text):
    _heat(chamber)
    chamber.check()   # healthy: nothing raised
    since = time.monotonic()
    bench.chamber.inject(fault)
    with pytest.raises(cls, match=text) as err, safe_on_fault(None, chamber):
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            chamber.check()
            time.sleep(chamber.profile.poll_interval_s)
    assert isinstance(err.value, ChamberFault) and isinstance(err.value, DriverError)
    assert "reset_alarm()" in str(err.value)   # the message says what to do
    assert _mode_off_reached_server(bench, since)
    assert bench.chamber.mode == "off" and chamber.settings().mode == "off"
    if fault == "sensor_break":
        assert chamber.status().air_c is None and err.value.air_c is None


def test_over_temperature_trip_keeps_the_heater_off_until_reset(bench, chamber):
    _heat(chamber, 80.0)
    bench.chamber.inject("over_temperature")
    chamber.set_mode("auto")   # asking again does not re-arm a tripped heater
    st = wait_for("heater off after the trip",
                  lambda: (s := chamber.status()).over_temperature and s.heater_pct == 0 and s)
    assert st.over_temperature
    time.sleep(0.2)
    assert chamber.status().heater_pct == 0.0
    chamber.reset_alarm()
    assert not chamber.status().over_temperature
    wait_for("heater back on", lambda: chamber.status().heater_pct > 0)
    chamber.check()


def test_alarm_is_latched_until_reset(bench, chamber):
    bench.chamber.inject("alarm")
    time.sleep(0.1)
    assert chamber.status().alarm
    chamber.reset_alarm()
    assert not chamber.status().alarm
    assert bench.chamber.hr[chamber.profile.holding["command"]] == 0   # command taken


def test_silent_controller_is_detected_within_twice_the_timeout_and_still_sent_mode_off(
        bench, chamber):
    _heat(chamber)
    bench.chamber.inject("silence")
    since = time.monotonic()
    with pytest.raises(ChamberNoResponse, match="no answer to read status"), \
            safe_on_fault(None, chamber):
        chamber.check()
    elapsed = time.monotonic() - since
    assert elapsed <= 2 * chamber.profile.timeout_s + 0.5, elapsed
    assert _mode_off_reached_server(bench, since)


def test_frozen_heartbeat_raises_its_class(bench, chamber):
    chamber.check_heartbeat()   # a live controller passes
    bench.chamber.inject("frozen_heartbeat")
    t0 = time.monotonic()
    with pytest.raises(ChamberHeartbeatFrozen, match="heartbeat stuck"):
        chamber.check_heartbeat()
    assert time.monotonic() - t0 <= 2 * chamber.profile.heartbeat_timeout_s + 0.5
    # polling status alone notices it too
    with pytest.raises(ChamberHeartbeatFrozen):
        wait_for("polls", lambda: chamber.check() and None, timeout=3.0, every=0.1)


def test_modbus_exception_reply_raises_its_class(bench, chamber):
    bench.chamber.inject("modbus_exception")
    with pytest.raises(ChamberModbusException, match="exception 4 .device failure") as err:
        chamber.status()
    assert err.value.exception_code == 4


def test_nothing_listening_is_a_chamber_no_response(bench):
    prof = dataclasses.replace(bench.chamber_profile, port=1)   # nothing on port 1
    with pytest.raises(ChamberNoResponse, match="cannot connect to 127.0.0.1:1"):
        Chamber(prof).connect()
    with pytest.raises(ChamberNoResponse, match="not connected"):
        Chamber(prof).status()


def test_a_fault_anywhere_stops_the_table_and_turns_the_heater_off(bench, chamber):
    with Turntable(bench.turntable_profile) as table:
        table.home()
        _heat(chamber)
        since = time.monotonic()
        with pytest.raises(RuntimeError, match="probe"), safe_on_fault(table, chamber):
            table.start_move(90.0, 90.0, 0.0)
            raise RuntimeError("probe went quiet")   # stands for any failure in the body
    prof = bench.turntable_profile
    wait_for("stop sent", lambda: (prof.commands["stop"],)
             in bench.server.writes(prof.holding["command"], since), timeout=1.0)
    assert _mode_off_reached_server(bench, since)
    assert bench.chamber.mode == "off"


def test_the_profile_names_the_driver_and_an_unknown_one_is_refused_in_one_line(bench):
    prof = bench.chamber_profile
    assert isinstance(open_chamber(prof), Chamber)
    assert CHAMBER_DRIVERS[prof.driver] is Chamber
    with pytest.raises(ProfileError) as err:
        open_chamber(dataclasses.replace(prof, driver="eurotherm-3216"))
    assert str(err.value).endswith("device.driver: unknown chamber driver 'eurotherm-3216'; "
                                   "expected one of modbus-pid")
    assert "\n" not in str(err.value)
