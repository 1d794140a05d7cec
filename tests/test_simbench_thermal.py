"""The simulated unit on a bench with a chamber: a thermal truth per serial, and every
frame of the running probe simulator computed at the chamber's simulated probe
temperature (real simulators: the chamber over Modbus TCP, the probe on a pty)."""

from __future__ import annotations

import contextlib
import time

import numpy as np
import pytest

from calibration.reference import FieldReference
from calibration.synthetic import Noise, ProbeTruth, SyntheticProbe
from drivers.chamber import open_chamber
from drivers.probe import Probe
from procedures import simbench
from procedures.bench import sim_bench


def test_a_units_thermal_truth_is_its_room_truth_plus_typical_coefficients():
    room = simbench.unit_truth("SN-A")
    hot = simbench.unit_truth("SN-A", thermal=True)
    assert not room.thermal and hot.thermal
    # the same errors at 25 deg C, and the same truth on every call (a resumed session)
    for a, b in ((room.mag, hot.mag), (room.acc, hot.acc)):
        np.testing.assert_allclose(b.matrix, a.matrix)
        np.testing.assert_allclose(b.offset, a.offset)
    assert hot.to_dict() == simbench.unit_truth("SN-A", thermal=True).to_dict()
    assert hot.to_dict() != simbench.unit_truth("SN-B", thermal=True).to_dict()
    # DOMAIN.md "Temperature": offsets of a few nT/deg C, sensitivities 20-100 ppm/deg C
    t = hot.mag.temperature
    for ax in "xyz":
        assert 1.0 <= abs(t[f"offset_{ax}"][0]) <= 5.0
        assert 20e-6 <= abs(t[f"sensitivity_{ax}"][0]) <= 100e-6
    # the truth file round trip keeps the polynomials (what export --truth writes)
    again = ProbeTruth.from_json(hot.to_json())
    assert again.to_dict() == hot.to_dict()


def test_probe_source_evaluates_the_truth_at_the_probe_temperature():
    truth = simbench.unit_truth("SN-SRC", thermal=True)
    ref = FieldReference(50_000.0, 70.0)
    src = simbench.probe_source(SyntheticProbe(truth, Noise(0.0, 0.0), reference=ref))
    mag25, _, t25 = src(30.0, 60.0, 90.0, 0.0, probe_temp_c=25.0)
    mag120, _, t120 = src(30.0, 60.0, 90.0, 0.0, probe_temp_c=120.0)
    assert (t25, t120) == (25.0, 120.0)
    room = simbench.probe_source(SyntheticProbe(simbench.unit_truth("SN-SRC"), Noise(0.0, 0.0),
                                                reference=ref))
    np.testing.assert_allclose(mag25, room(30.0, 60.0, 90.0, 0.0)[0], atol=1e-6)
    # 95 deg C of drift at a few nT/deg C and tens of ppm/deg C: hundreds of nT
    assert np.linalg.norm(np.subtract(mag120, mag25)) > 100.0


def test_the_running_simulated_probe_follows_the_chamber(tmp_path):
    serial = "SN-FOLLOW"
    bench = sim_bench(thermal=True)
    # no channel lag: the frame is compared with the truth at the temperature it reports
    # (tests/test_rampfit_sim.py checks the lag)
    opt = simbench.SimOptions(mag_noise_nt=0.0, acc_noise_ms2=0.0, chamber=True,
                              channel_lag_s=0.0)
    sim = simbench.start(serial, bench, opt, seed=2)
    probe = Probe(sim.probe_profile).open()
    chamber = open_chamber(sim.chamber_profile)
    chamber.connect()
    try:
        probe.set_rate(1)  # a fast world: keep the line from overrunning
        chamber.set_ramp(10.0)
        chamber.set_setpoint(70.0)
        chamber.set_mode("auto")
        sim.world.set_time_scale(500.0)
        probe.start()
        deadline = time.monotonic() + 120.0
        temp = -1.0
        while temp < 55.0 and time.monotonic() < deadline:
            temp = max([s.temp_c for s in probe.collect(n=1)] + [temp])
        assert temp >= 55.0, "the simulated probe never warmed up"
        sim.world.set_time_scale(1.0)
        probe.stop()
        probe.set_rate(10)
        probe.start()
        samples = probe.collect(n=5)
    finally:
        for close in (probe.close, chamber.close, sim.stop):
            with contextlib.suppress(Exception):
                close()
    ref = FieldReference(bench.field.total_nt, bench.field.dip_deg, bench.field.gravity_ms2)
    hot = SyntheticProbe(simbench.unit_truth(serial, thermal=True), Noise(0.0, 0.0),
                         reference=ref, alpha0_deg=opt.alpha0_deg)
    room = SyntheticProbe(simbench.unit_truth(serial), Noise(0.0, 0.0), reference=ref,
                          alpha0_deg=opt.alpha0_deg)
    att = sim.world.attitude()
    for s in samples:
        assert s.temp_c > 50.0
        # the frame is the thermal truth at the reported temperature (0.1 nT, 0.01 deg C
        # resolution of the ASCII frame), not the room-temperature truth
        want, _, _ = hot.sample(*att, temp_c=s.temp_c)
        np.testing.assert_allclose(s.mag, want, atol=1.0)
        assert np.linalg.norm(np.subtract(s.mag, room.sample(*att)[0])) > 50.0
    assert pytest.approx(samples[-1].temp_c, abs=5.0) == samples[0].temp_c
