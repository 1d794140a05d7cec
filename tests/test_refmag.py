"""The reference magnetometer driver against its simulator over a real pty: identity, a
stream on the World clock, the field it reports, faults, and the clock offset found."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drivers.clock_offset import estimate_clock_offset
from drivers.refmag import (
    Refmag,
    RefmagChecksum,
    RefmagGarbage,
    RefmagSilent,
)
from drivers.sim.field_variation import FieldVariation, Step
from drivers.sim.refmag_sim import RefmagSimConfig, RefmagSimulator


def _driver(sim: RefmagSimulator, **profile: float) -> Refmag:
    return Refmag(dataclasses.replace(sim.profile, port=sim.path, **profile))


def test_identity_stream_and_field_through_the_pty():
    cfg = RefmagSimConfig(serial="REF042", sensor_noise_nt=0.0)
    with RefmagSimulator(cfg) as sim, _driver(sim) as ref:
        ident = ref.identify()
        assert (ident.model, ident.serial) == ("FG-REF", "REF042")
        ref.set_rate(50)
        ref.start()
        got = ref.collect(n=30)
        ref.stop()
    seqs = [s.seq for s in got]
    assert seqs == list(range(seqs[0], seqs[0] + 30))
    assert ref.stats.lost_frames == 0 and ref.stats.checksum_errors == 0
    # 50 Hz on the reference's own clock: 20 ms between stamps
    assert set(np.diff([s.utc_ms for s in got])) <= {19, 20, 21}
    # the field is the simulator's model at each frame's time (2 decimals on the wire)
    for s in got:
        t = (s.utc_ms / 1000.0) - sim.utc_at_world_zero - cfg.clock_offset_s
        assert np.allclose(s.field_nt, sim.true_field_ned(t), atol=0.02)


def test_a_step_in_the_field_shows_in_the_samples():
    step = Step(start_s=0.0, duration_s=1e9, delta_ned=(0.0, 40.0, 0.0))
    quiet = RefmagSimConfig(sensor_noise_nt=0.0)
    stepped = dataclasses.replace(quiet, variation=FieldVariation(steps=(step,)))
    means = []
    for cfg in (quiet, stepped):
        with RefmagSimulator(cfg) as sim, _driver(sim) as ref:
            ref.start()
            means.append(np.mean([s.field_nt for s in ref.collect(n=3)], axis=0))
    assert means[1][1] - means[0][1] == pytest.approx(40.0, abs=1.0)


@pytest.mark.parametrize(("fault", "error"), [("silence", RefmagSilent),
                                              ("bad_checksum", RefmagChecksum),
                                              ("garbage", RefmagGarbage)])
def test_a_fault_is_typed_keeps_the_samples_and_the_stream_recovers(fault, error):
    with RefmagSimulator() as sim, _driver(sim, silence_timeout_s=0.4) as ref:
        ref.set_rate(20)
        ref.start()
        ref.collect(n=3)
        sim.inject(fault)
        with pytest.raises(error) as err:
            ref.collect(duration=5.0)
        assert sim.path in str(err.value)          # the message names the line
        sim.clear(fault)
        after = ref.collect(n=5)
        assert len(after) == 5
        ref.stop()
    if fault == "bad_checksum":
        assert ref.stats.checksum_errors >= 5
    if fault == "garbage":
        assert ref.stats.garbage_bytes > 0


def test_some_bad_frames_are_counted_not_a_fault():
    with RefmagSimulator(seed=3) as sim, _driver(sim) as ref:
        ref.set_rate(100)
        sim.inject("bad_checksum", 0.2)
        ref.start()
        got = ref.collect(n=100)
        ref.stop()
    assert len(got) == 100
    assert 0 < ref.stats.checksum_errors <= sim.frames_corrupted
    # the frames missing between the first and last sample are the corrupted ones
    missing = got[-1].seq - got[0].seq + 1 - len(got)
    assert 0 < missing <= ref.stats.checksum_errors


@pytest.mark.parametrize("offset_s", [-5.0, -1.2345, 0.0, 3.21, 5.0])
def test_the_clock_offset_is_found_within_10_ms(offset_s):
    cfg = RefmagSimConfig(clock_offset_s=offset_s)
    with RefmagSimulator(cfg) as sim, _driver(sim) as ref:
        ref.set_rate(50)
        ref.start()
        got = ref.collect(n=50)
        ref.stop()
    est = estimate_clock_offset([s.utc_ms / 1000.0 for s in got], [s.host_time for s in got])
    # offset_s = host - reference; the simulator's reference runs offset_s ahead of the host
    assert est.offset_s == pytest.approx(-offset_s, abs=0.010)
    assert est.n == 50


def test_a_clock_offset_beyond_5_s_is_refused():
    with pytest.raises(ValueError, match="clock_offset_s"):
        RefmagSimConfig(clock_offset_s=5.5)


def test_a_missing_line_and_a_silent_reference_are_typed(tmp_path):
    from drivers.refmag import RefmagDisconnected, RefmagNoReply
    with RefmagSimulator() as sim:
        with pytest.raises(RefmagDisconnected, match="cannot open"):
            Refmag(dataclasses.replace(sim.profile, port=str(tmp_path / "none"))).open()
        sim.inject("silence")
        with _driver(sim) as ref, pytest.raises(RefmagNoReply, match=r"\$CMD,ID"):
            ref.identify()
