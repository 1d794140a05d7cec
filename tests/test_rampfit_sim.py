"""The simulated bench's temperature channel lag (issue 13): SimOptions stores it with the
session so a resume simulates the same probe, the CLI refuses a bad value in one line, and
the running probe (real chamber simulator over Modbus TCP, the probe on a pty) reports a
temperature that trails its core's by about lag x slope while the chamber ramps and equals
it when soaked."""

from __future__ import annotations

import contextlib
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.commands.sim import load_truth
from app.errors import UserError
from calibration.thermal_lag import MAX_LAG_S
from drivers.chamber import open_chamber
from drivers.probe import Probe
from procedures import simbench
from procedures.bench import sim_bench
from procedures.simbench import DEFAULT_CHANNEL_LAG_S, SimOptions, channel_lag_problem

ROOT = Path(__file__).resolve().parents[1]


def magbench(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)


def test_a_thermal_bench_lags_by_default_and_the_record_round_trips():
    hot = SimOptions(chamber=True, soak_time_scale=50.0)
    assert hot.lag_s == DEFAULT_CHANNEL_LAG_S > 0
    assert hot.to_dict()["channel_lag_s"] == DEFAULT_CHANNEL_LAG_S
    assert SimOptions.from_dict(hot.to_dict()) == hot
    given_lag = SimOptions(chamber=True, channel_lag_s=45.5)
    assert SimOptions.from_dict(given_lag.to_dict()).lag_s == 45.5
    none = SimOptions(chamber=True, channel_lag_s=0.0)
    assert SimOptions.from_dict(none.to_dict()).lag_s == 0.0
    # at room temperature the temperature does not move: no lag, and the record is what
    # it always was (its digest unchanged)
    room = SimOptions()
    assert room.lag_s == 0.0 and "channel_lag_s" not in room.to_dict()
    assert SimOptions.from_dict(room.to_dict()) == room
    # the engine makes a thermal run's options with replace(..., chamber=True)
    import dataclasses
    assert dataclasses.replace(room, chamber=True).lag_s == DEFAULT_CHANNEL_LAG_S


def test_a_thermal_record_from_before_the_lag_loads_without_one():
    old = {"mag_noise_nt": 10.0, "acc_noise_ms2": 0.002, "alpha0_deg": 1.5,
           "speed_scale": 10.0, "model": "MB-3", "firmware": "1.2.0", "faults": [],
           "chamber": True, "soak_time_scale": 100.0}
    loaded = SimOptions.from_dict(old)
    assert loaded.chamber and loaded.lag_s == 0.0
    assert loaded.to_dict() == old  # resumed: the same probe, the same record


@pytest.mark.parametrize("bad", [-1.0, MAX_LAG_S + 1.0, math.nan, math.inf, True, "60"])
def test_a_bad_lag_is_refused(bad):
    with pytest.raises(ValueError, match="channel_lag_s"):
        SimOptions(chamber=True, channel_lag_s=bad)


@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 4000)))
def test_the_lag_check_accepts_exactly_the_seconds_0_to_max(value):
    ok = channel_lag_problem(value) is None
    assert ok == (math.isfinite(value) and 0.0 <= value <= MAX_LAG_S)


@pytest.mark.parametrize(("args", "says"), [
    (["run", "--procedure", "quick-12", "--unit", "SN-L1", "--sim", "--channel-lag", "-5"],
     "--channel-lag: expected a lag in seconds from 0 to 1800, got -5.0"),
    (["run", "--procedure", "quick-12", "--unit", "SN-L1", "--sim", "--channel-lag", "nan"],
     "--channel-lag: expected a lag in seconds from 0 to 1800, got nan"),
    (["run", "--procedure", "quick-12", "--unit", "SN-L1", "--channel-lag", "60"],
     "--channel-lag: only with --sim"),
    (["sim", "--port", "0", "--chamber", "--channel-lag", "3600"],
     "--channel-lag: expected a lag in seconds from 0 to 1800, got 3600.0"),
])
def test_the_cli_refuses_a_bad_lag_in_one_line(tmp_path, args, says):
    out = magbench(*args, *(["--db", str(tmp_path / "s.db")] if args[0] == "run" else []))
    assert out.returncode == 2, out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], out.stderr
    assert not (tmp_path / "s.db").exists()


def test_the_truth_file_states_the_lag(tmp_path):
    truth = simbench.unit_truth("SN-TF", thermal=True).to_dict()
    path = tmp_path / "truth.json"
    path.write_text(json.dumps({**truth, "channel_lag_s": 90.0}))
    assert load_truth(path, seed=0).channel_lag_s == 90.0
    path.write_text(json.dumps(truth))
    assert load_truth(path, seed=0).channel_lag_s == 0.0  # a file from before: no lag
    path.write_text(json.dumps({**truth, "channel_lag_s": -3}))
    with pytest.raises(UserError, match=r"truth.json: channel_lag_s: expected a lag in "
                                        r"seconds from 0 to 1800, got -3"):
        load_truth(path, seed=0)


def _frames(probe: Probe, n: int) -> list:
    return list(probe.collect(n=n))


def test_the_running_probe_reports_a_channel_that_trails_its_core_while_ramping():
    tau = 150.0
    bench = sim_bench(thermal=True)
    opt = simbench.SimOptions(mag_noise_nt=0.0, acc_noise_ms2=0.0, chamber=True,
                              channel_lag_s=tau)
    sim = simbench.start("SN-LAG", bench, opt, seed=4)
    probe = Probe(sim.probe_profile).open()
    chamber = open_chamber(sim.chamber_profile)
    chamber.connect()
    world = sim.world
    try:
        probe.set_rate(1)  # a fast world: keep the line from overrunning
        chamber.set_ramp(2.0)
        chamber.set_setpoint(90.0)
        chamber.set_mode("auto")
        world.set_time_scale(200.0)
        probe.start()
        # 25 min into the 2 deg C/min ramp the core follows at nearly the ramp's rate
        deadline = time.monotonic() + 300.0
        while world.now() < 1500.0 and time.monotonic() < deadline:
            _frames(probe, 5)
        ramping = _frames(probe, 20)
        core = sim.chamber.probe_temp_at  # the world's core temperature (recent history)
        trail, want = [], []
        for s in ramping:
            t = s.t_ms / 1000.0
            slope = (core(t) - core(t - 60.0)) / 60.0  # deg C/s of the core, over a minute
            trail.append(core(t) - s.temp_c)
            want.append(tau * slope)
        # then the setpoint held: two hours in, the core has soaked
        world.set_time_scale(300.0)
        while world.now() < 2 * 3600.0 and time.monotonic() < deadline + 300.0:
            _frames(probe, 5)
        soaked = [(s, core(s.t_ms / 1000.0), core(s.t_ms / 1000.0 - 600.0))
                  for s in _frames(probe, 10)]
    finally:
        for close in (probe.close, chamber.close, sim.stop):
            with contextlib.suppress(Exception):
                close()
    assert world.now() >= 2 * 3600.0, "the simulated world did not get there"
    trail_a, want_a = np.array(trail), np.array(want)
    print(f"ramping: channel trails the core by {trail_a.mean():.2f} deg C, tau x slope "
          f"{want_a.mean():.2f} deg C; soaked: channel - core "
          f"{max(abs(s.temp_c - now) for s, now, _ in soaked):.3f} deg C at most")
    # the core ramps (at least 1 deg C/min here), the channel trails it by tau x slope
    assert want_a.min() > tau * 1.0 / 60.0, want_a
    np.testing.assert_allclose(trail_a, want_a, rtol=0.1, atol=0.05)
    for s, now, before in soaked:
        assert abs(now - before) < 0.05, "not soaked"
        assert s.temp_c == pytest.approx(now, abs=0.03)  # the frame's 0.01 deg C
