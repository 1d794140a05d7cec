"""The simulated chamber's thermal behaviour, read through the driver over real Modbus:
the ramp limit holds, the air settles at setpoint in the time its lag implies, the probe
lags the air, the chamber drifts to ambient when off, and the probe simulator reports the
probe's temperature. Most tests move the world's clock by hand, so the physics is
deterministic; one runs on a fast real clock."""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterator

import pytest
from chamber_helpers import ManualWorld, float32_profile, wait_for

from drivers.chamber import Chamber
from drivers.probe import Probe
from drivers.profiles import load_chamber_profile, reference_profile
from drivers.sim import ChamberSimConfig, ChamberSimulator, start_simulated_bench
from drivers.sim.probe_sim import ideal_source

CFG = ChamberSimConfig()


@pytest.fixture
def rig(tmp_path) -> Iterator[tuple[ManualWorld, ChamberSimulator, Chamber]]:
    world = ManualWorld()
    sim = ChamberSimulator(float32_profile(tmp_path), world, CFG, seed=3)
    server = sim.serve()
    try:
        prof = sim.profile
        import dataclasses
        with Chamber(dataclasses.replace(prof, port=server.port)) as c:
            yield world, sim, c
    finally:
        server.stop()


def run(world: ManualWorld, chamber: Chamber, seconds: float, every: float = 10.0,
        sim: ChamberSimulator | None = None) -> list:
    """Advance the world by `seconds`, reading the status every `every` world seconds:
    [(t, status, true probe temperature or None)]."""
    out = []
    end = world.t + seconds
    while world.t < end - 1e-9:
        world.t = min(end, world.t + every)
        out.append((world.t, chamber.status(), sim.state().probe_c if sim else None))
    return out


def test_working_setpoint_climbs_at_the_ramp_limit_and_no_faster(rig):
    world, sim, c = rig
    c.set_ramp(4.0)
    c.set_setpoint(100.0)
    c.set_mode("auto")
    t0 = world.t
    trace = run(world, c, 900.0, every=30.0)
    wsp = [(t, st.working_setpoint_c) for t, st, _ in trace]
    slopes = [(b - a) / ((tb - ta) / 60.0) for (ta, a), (tb, b) in zip(wsp, wsp[1:], strict=False)]
    assert max(slopes) <= 4.0 * 1.001
    # 23 deg C (ambient) + 4 deg C/min over 15 min
    assert abs(wsp[-1][1] - (CFG.ambient_c + 4.0 * (world.t - t0) / 60.0)) < 0.1
    assert all(st.ramping and not st.at_setpoint for _, st, _ in trace)
    # the air follows behind the ramp, never ahead of it
    assert all(st.air_c is not None and st.air_c < st.working_setpoint_c + 0.3
               for _, st, _ in trace)


def test_air_settles_at_setpoint_in_the_time_its_lag_implies_and_the_probe_lags(rig):
    world, sim, c = rig
    ramp, sp = 5.0, 80.0
    c.set_ramp(ramp)
    c.set_setpoint(sp)
    c.set_mode("auto")
    ramp_s = (sp - CFG.ambient_c) / ramp * 60.0
    trace = run(world, c, 3 * 3600.0, every=10.0, sim=sim)
    probe = {t: p for t, _, p in trace}
    first = next(t for t, st, _ in trace if st.at_setpoint)
    # the air trails the ramp by about rate x tau; it then closes in exponentially
    lag = ramp / 60.0 * CFG.air_tau_s
    expect = ramp_s + CFG.air_tau_s * math.log(lag / CFG.band_c)
    assert ramp_s < first < expect + 2 * CFG.air_tau_s, (first, expect)
    # once there, it stays there and the heater holds a steady, partial output
    late = [st for t, st, _ in trace if t > first + 600.0]
    assert all(st.at_setpoint for st in late)
    assert all(abs(st.air_c - sp) < 0.3 for st in late)
    assert 5.0 < statistics.mean(st.heater_pct for st in late) < 95.0
    # the probe is still far behind when the air arrives, and soaks with its own lag
    assert probe[first] < sp - 15.0
    assert abs(trace[-1][2] - sp) < 0.1
    warming = [p for _, _, p in trace]
    assert all(b >= a for a, b in zip(warming, warming[1:], strict=False))
    # first order: once the air is steady, the probe's deficit shrinks by e per tau
    t1 = min(probe, key=lambda t: abs(t - (first + 600.0)))
    t2 = min(probe, key=lambda t: abs(t - (t1 + CFG.probe_tau_s)))
    d1, d2 = sp - probe[t1], sp - probe[t2]
    assert abs(d2 / d1 - math.exp(-(t2 - t1) / CFG.probe_tau_s)) < 0.03


def test_the_probe_temperature_of_a_moment_ago_is_what_it_was_then(rig):
    # the probe simulator asks about frame times a Modbus read may have integrated past
    world, sim, c = rig
    c.set_ramp(0.0)
    c.set_setpoint(150.0)
    c.set_mode("auto")
    then = {t: p for t, _, p in run(world, c, 1200.0, every=10.0, sim=sim)}
    assert sim.world.now() == 1200.0
    for t in (600.0, 905.0, 1195.0):
        expect = then[t] if t in then else (then[t - 5.0] + then[t + 5.0]) / 2
        assert abs(sim.probe_temp_at(t) - expect) < 0.01
    assert sim.probe_temp_at(600.0) < sim.probe_temp_at(1200.0) - 5.0


def test_sensor_noise_is_about_its_configured_size(rig):
    world, sim, c = rig
    c.set_ramp(0.0)
    c.set_setpoint(50.0)
    c.set_mode("auto")
    run(world, c, 3600.0, every=60.0)
    readings = [st.air_c for _, st, _ in run(world, c, 60.0, every=0.15)]
    truth = sim.state().air_c
    sd = statistics.stdev(readings)
    assert 0.6 * CFG.noise_c < sd < 1.4 * CFG.noise_c
    assert abs(statistics.mean(readings) - truth) < 0.02


def test_mode_off_drifts_back_to_ambient_with_the_heater_off(rig):
    world, sim, c = rig
    c.set_ramp(0.0)
    c.set_setpoint(120.0)
    c.set_mode("auto")
    run(world, c, 4 * 3600.0, every=60.0)
    hot = sim.state().air_c
    assert abs(hot - 120.0) < 0.2
    c.safe()
    after = run(world, c, CFG.loss_tau_s, every=60.0)
    assert all(st.heater_pct == 0.0 and not st.at_setpoint for _, st, _ in after)
    excess = (sim.state().air_c - CFG.ambient_c) / (hot - CFG.ambient_c)
    assert abs(excess - math.exp(-1.0)) < 0.02


def test_controller_limits_a_setpoint_written_outside_its_range(rig):
    # the driver refuses these; a raw client writing them meets the controller's SP limits
    world, sim, c = rig
    prof = sim.profile
    words = [0x4400, 0x0000]   # float32 512.0
    stored = sim.write_holding(prof.holding["setpoint"], words)
    assert sim.setpoint_c == prof.max_c and stored != words


def test_the_probe_simulator_reports_the_chamber_probe_temperature():
    # a fast clock for the heat, a slow frame rate so the probe's line keeps up with it
    with start_simulated_bench(chamber=True, time_scale=100.0) as b:
        assert b.chamber is not None and b.chamber_profile is not None
        with Chamber(b.chamber_profile) as c:
            c.set_ramp(0.0)
            c.set_setpoint(70.0)
            c.set_mode("auto")
            wait_for("probe warming", lambda: b.world.probe_temp_c() > 30.0, timeout=20.0)
        with Probe(b.probe_profile) as probe:
            probe.set_rate(1)
            probe.start()
            samples = probe.collect(n=20)
            probe.stop()
        truth = b.world.probe_temp_c()
        assert truth is not None
        # frames carry the probe's temperature (0.01 deg C resolution), a moment ago
        assert all(30.0 < s.temp_c <= truth + 0.02 for s in samples)
        assert samples[-1].temp_c > samples[0].temp_c   # still warming


def test_a_source_without_probe_temp_c_keeps_its_own_temperature_next_to_a_chamber():
    fixed = ideal_source(temp_c=31.5)

    def legacy(alpha: float, theta: float, phi: float, t: float, n: int = 1):
        assert n == 1   # a fifth parameter of another meaning is never handed a temperature
        return fixed(alpha, theta, phi, t)

    with start_simulated_bench(legacy, chamber=True, time_scale=1.0) as b, \
            Probe(b.probe_profile) as probe:
        probe.start()
        samples = probe.collect(n=5)
        probe.stop()
    assert {s.temp_c for s in samples} == {31.5}


def test_without_a_chamber_the_world_has_no_probe_temperature():
    with start_simulated_bench() as b:
        assert b.chamber is None and b.chamber_address == ""
        assert b.world.probe_temp_c() is None and not b.world.has_thermal
    # refused before anything starts
    with pytest.raises(ValueError, match="without a chamber"):
        start_simulated_bench(chamber_faults=("alarm",))
    with pytest.raises(ValueError, match="unknown chamber fault 'fire'; expected one of alarm"):
        start_simulated_bench(chamber=True, chamber_faults=("fire",))


def test_reference_profile_serves_over_rtu_with_int16_values():
    prof = load_chamber_profile(reference_profile("chamber-rtu"))
    with start_simulated_bench(chamber=prof, chamber_faults=("alarm",)) as b:
        assert b.chamber_profile is not None and b.chamber_profile.transport == "rtu"
        assert b.chamber_address.startswith("/dev/")
        with Chamber(b.chamber_profile) as c:
            st = c.status()
            assert st.alarm and st.air_c is not None
            assert abs(st.air_c - CFG.ambient_c) < 0.5
