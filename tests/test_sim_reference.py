"""The simulated bench with a reference magnetometer (issue 12): the probe's truth and the
reference see one field variation on one world clock, through the real ptys and drivers;
the options that choose it are stored and old stored options still load."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from calibration.kinematics import dcm
from drivers.probe import Probe
from drivers.refmag import Refmag
from drivers.sim.field_variation import VARIATION_PRESETS, Step, variation_preset
from procedures import simbench
from procedures.bench import sim_bench
from procedures.simbench import SimOptions

#: the world runs this many times real time, so a few seconds cross the "steps" preset's
#: two steps (60 s and 140 s in); both streams at 1 and 2 frames per world second keep
#: their lines far below 115200 baud
SCALE = 40.0


def _frames(sim, world_s: float):
    """Probe and reference frames over `world_s` world seconds from now, through the
    drivers on the simulators' ptys."""
    probe = Probe(sim.probe_profile).open()
    ref = Refmag(sim.refmag_profile).open()
    try:
        probe.set_rate(1)
        ref.set_rate(2)
        sim.world.set_time_scale(SCALE)
        probe.start()
        ref.start()
        real_s = world_s / SCALE
        got_ref = ref.collect(duration=real_s)
        got_probe = []
        while not probe.samples.empty():
            got_probe.append(probe.samples.get())
        probe.stop()
        ref.stop()
    finally:
        probe.close()
        ref.close()
    return got_probe, got_ref


def test_the_probe_and_the_reference_see_the_same_variation_at_the_same_world_time():
    bench = sim_bench(reference=True)          # its reference is mounted east-north-up
    opt = SimOptions(variation="steps", mag_noise_nt=0.0, acc_noise_ms2=0.0)
    serial = "SIMREF-T1"
    with simbench.start(serial, bench, opt, seed=5) as sim:
        assert sim.refmag is not None and sim.refmag.world is sim.world
        assert sim.world.variation is variation_preset("steps")
        alpha, theta, phi = sim.world.attitude()   # the table stands where it powered up
        probe_frames, ref_frames = _frames(sim, world_s=170.0)
        assert sim.world.attitude() == (alpha, theta, phi)
        utc0 = sim.refmag.utc_at_world_zero
    assert len(probe_frames) > 100 and len(ref_frames) > 200

    # The reference: its frames rotated to NED with the bench's own ReferenceSetup, minus
    # the first, on world time (its clock is the host's UTC plus the stated offset).
    assert bench.reference is not None
    ned = np.array([bench.reference.to_ned() @ f.field_nt for f in ref_frames])
    ref_var = ned - ned[0]
    ref_t = np.array([f.utc_ms / 1000.0 for f in ref_frames]) - utc0 \
        - opt.reference_clock_offset_s
    # Its steady part is the bench's site field, in NED (so the field check agrees).
    total = float(np.linalg.norm(ned[0]))
    assert total == pytest.approx(bench.field.total_nt, abs=50.0)
    assert math.degrees(math.asin(ned[0][2] / total)) == pytest.approx(bench.field.dip_deg,
                                                                      abs=0.1)

    # The probe: its raw field change since its first frame, back through its own truth
    # (K of its magnetometer, the attitude's rotation with the bench's azimuth zero) to R0.
    truth = simbench.unit_truth(serial)
    c = dcm(math.radians(alpha + opt.alpha0_deg), math.radians(theta), math.radians(phi))
    mag = np.array([s.mag for s in probe_frames])
    probe_var = (np.linalg.solve(truth.mag.matrix, (mag - mag[0]).T).T) @ c  # C^T dm
    probe_t = np.array([s.t_ms / 1000.0 for s in probe_frames])   # its clock: world time

    # the reference's variation (minus its first) interpolated at each probe frame, minus
    # its value at the probe's first frame: both are then "the change since t0"
    inside = (probe_t > ref_t[0]) & (probe_t < ref_t[-1])
    edges = [e for st in VARIATION_PRESETS["steps"].steps  # type: ignore[union-attr]
             for e in (st.start_s, st.start_s + st.duration_s)]
    # a frame within one reference period of a sharp step sits between two frames
    # that straddle it: interpolation is right only away from the edges
    away = np.all([np.abs(probe_t - e) > 0.6 for e in edges], axis=0)
    keep = inside & away
    assert keep.sum() > 50
    interp = np.column_stack([np.interp(probe_t, ref_t, ref_var[:, k]) for k in range(3)])
    base = interp[np.argmax(inside)]
    diff = (interp - base - (probe_var - probe_var[np.argmax(inside)]))[keep]
    assert np.abs(diff).max() < 0.6, np.abs(diff).max()
    # and the run crossed the 30 nT steps (the comparison is not of two steady fields)
    assert np.ptp(probe_var[keep], axis=0).max() > 25.0


def test_a_variation_step_reaches_the_probe_through_its_truth():
    # The probe alone (no reference) in the "steps" variation: its field jumps by the
    # step's 30 nT, rotated into its case frame.
    opt = SimOptions(variation="steps", mag_noise_nt=0.0, acc_noise_ms2=0.0)
    with simbench.start("SIMREF-T2", sim_bench(), opt, seed=1) as sim:
        assert sim.refmag is None and sim.refmag_path == ""
        source = sim.probe.source
        before = np.array(source(0.0, 0.0, 0.0, 59.0)[0])
        during = np.array(source(0.0, 0.0, 0.0, 61.0)[0])
    step = VARIATION_PRESETS["steps"].steps[0]  # type: ignore[union-attr]
    assert isinstance(step, Step)
    assert np.linalg.norm(during - before) == pytest.approx(30.0, abs=1.0)


def test_set_unit_keeps_the_worlds_variation():
    opt = SimOptions(variation="storm", mag_noise_nt=0.0, acc_noise_ms2=0.0)
    with simbench.start("SIMREF-T3", sim_bench(), opt, seed=1) as sim:
        simbench.set_unit(sim, "SIMREF-T4", sim_bench(), opt, seed=1)
        # an hour into the storm the field is ~190 nT lower in north than at its start
        a = np.array(sim.probe.source(0.0, 0.0, 0.0, 0.0)[0])
        b = np.array(sim.probe.source(0.0, 0.0, 0.0, 3600.0)[0])
    assert np.linalg.norm(b - a) > 150.0


def test_the_reference_simulator_uses_the_benchs_profile_faults_and_clock_offset():
    opt = SimOptions(reference_clock_offset_s=-3.25,
                     faults=(("reference.bad_checksum", 0.5),))
    with simbench.start("SIMREF-T5", sim_bench(reference=True), opt, seed=2) as sim:
        assert sim.refmag is not None
        assert sim.refmag_profile is not None and sim.refmag_profile.port == sim.refmag_path
        assert sim.refmag.faults == {"bad_checksum": 0.5}
        assert sim.refmag.config.clock_offset_s == -3.25
        assert sim.probe.faults == {}


def test_an_unknown_reference_fault_is_refused_naming_the_choices():
    opt = SimOptions(faults=(("reference.melt", 1.0),))
    with pytest.raises(ValueError, match="reference.silence"):
        simbench.start("SIMREF-T6", sim_bench(reference=True), opt)


def test_sim_options_round_trip_and_old_records_still_load():
    new = SimOptions(variation="steps", reference=True, reference_clock_offset_s=-2.0,
                     chamber=True, soak_time_scale=50.0)
    assert SimOptions.from_dict(new.to_dict()) == new
    # a record stored before issue 12 (no variation, no reference) loads as before, and
    # a session without them stores what it always did (its digest unchanged)
    old = {"mag_noise_nt": 10.0, "acc_noise_ms2": 0.002, "alpha0_deg": 1.5,
           "speed_scale": 10.0, "model": "MB-3", "firmware": "1.2.0", "faults": []}
    loaded = SimOptions.from_dict(old)
    assert loaded == SimOptions()
    assert loaded.to_dict() == old
    assert loaded.variation == "none" and not loaded.reference


@pytest.mark.parametrize(("kw", "says"), [
    ({"variation": "hurricane"}, "quiet"),
    ({"reference_clock_offset_s": 6.0}, "5"),
    ({"reference_clock_offset_s": float("nan")}, "5"),
])
def test_sim_options_out_of_range_are_refused(kw, says):
    with pytest.raises(ValueError, match=says):
        SimOptions(**kw)


def test_the_default_bench_follows_the_options():
    assert simbench.default_bench(SimOptions(reference=True)).reference is not None
    assert simbench.default_bench(SimOptions()).reference is None
    assert simbench.default_bench(SimOptions(), thermal=True).chamber


@pytest.mark.parametrize("name", list(VARIATION_PRESETS))
def test_the_presets_have_the_magnitudes_they_are_named_for(name):
    v = variation_preset(name)
    if name == "none":
        assert v is None
        return
    assert v is not None
    t = np.arange(0.0, 86400.0, 60.0)
    day = np.array([v.variation_ned(x) for x in t])
    span = np.ptp(day, axis=0).max()
    if name == "quiet":
        assert 30.0 < span < 60.0        # ~40 nT over the day
    if name == "storm":
        hour = np.array([v.variation_ned(x) for x in np.arange(0.0, 3600.0, 10.0)])
        assert 170.0 < np.ptp(hour[:, 0]) < 240.0      # ~200 nT within its hour
    if name == "steps":
        jumps = np.linalg.norm(np.diff(np.array(
            [v.variation_ned(x) for x in np.arange(0.0, 300.0, 0.5)]), axis=0), axis=1)
        assert int((jumps > 25.0).sum()) == 4      # two steps, on and off, 30 nT each


def test_a_shared_world_with_no_variation_gives_the_reference_a_steady_field():
    from drivers.sim import RefmagSimConfig, RefmagSimulator, World

    world = World()
    sim = RefmagSimulator(dataclasses.replace(RefmagSimConfig(), sensor_noise_nt=0.0),
                          world=world)
    assert sim.true_field_ned(0.0) == sim.true_field_ned(5000.0)
    own = RefmagSimulator(RefmagSimConfig())
    assert own.true_field_ned(0.0) != own.true_field_ned(5000.0)


@pytest.mark.parametrize("axes", [
    ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)),   # left-handed
    ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 2.0)),    # not unit vectors
    ((1.0, 0.0, 0.0), (0.7071, 0.7071, 0.0), (0.0, 0.0, 1.0)),   # not orthogonal
    ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),                     # two axes
])
def test_the_reference_simulators_axes_must_be_a_right_handed_orthonormal_set(axes):
    from drivers.sim import RefmagSimConfig

    with pytest.raises(ValueError, match="axes_ned"):
        RefmagSimConfig(axes_ned=axes)
