"""A run with a reference magnetometer: the engine against the real simulators (turntable
over loopback TCP, probe and reference on ptys) and a real SQLite store.

The reference's frames are stored covering the run with its line status (clock offset,
counters); its faults stop the table and leave the session resumable, unless it is
optional; a total field that disagrees with the bench's is a fault."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Iterator

import numpy as np
import pytest

from calibration.disturbance import RATE_WINDOW_S, field_rates, trailing_rates
from drivers.refmag import Refmag
from drivers.sim.field_variation import FieldVariation, Step
from drivers.sim.refmag_sim import RefmagSimConfig, RefmagSimulator
from procedures import events as ev
from procedures.engine import Engine
from procedures.reference_setup import DEFAULT_RATE_LIMIT_NT_PER_S, ReferenceSetup
from tests.store_helpers import Rig, rig

RATE_HZ = 20


def site_field(r: Rig) -> tuple[float, float, float]:
    """The bench's stated field in north, east, down (nT)."""
    f = r.store.session(r.session_id).bench["field"]
    dip = math.radians(f["dip_deg"])
    return (f["total_nt"] * math.cos(dip), 0.0, f["total_nt"] * math.sin(dip))


@contextlib.contextmanager
def reference_sim(r: Rig, **config: object) -> Iterator[RefmagSimulator]:
    cfg = RefmagSimConfig(main_ned_nt=site_field(r), **config)  # type: ignore[arg-type]
    with RefmagSimulator(cfg) as sim:
        yield sim


@contextlib.contextmanager
def connected(sim: RefmagSimulator, silence_timeout_s: float = 0.6) -> Iterator[Refmag]:
    """A reference driver on the simulator's pty, streaming at RATE_HZ once started."""
    prof = dataclasses.replace(sim.profile, port=sim.path, rate_hz=RATE_HZ,
                               silence_timeout_s=silence_timeout_s)
    with Refmag(prof) as ref:
        ref.set_rate(RATE_HZ)
        yield ref


def engine(r: Rig, ref: Refmag, listeners=(), optional: bool = False,
           total_nt: float | None = None) -> Engine:
    setup = ReferenceSetup(profile="refmag", port=ref.port, optional=optional)
    bench_total = r.store.session(r.session_id).bench["field"]["total_nt"]
    return Engine(r.store, r.session_id, r.turntable, r.probe, r.procedure.settle,
                  r.procedure.acquisition, listeners=list(listeners), reference=ref,
                  reference_setup=setup,
                  field_total_nt=bench_total if total_nt is None else total_nt)


def readings_span(r: Rig) -> tuple[float, float]:
    times = [row.host_time for _, _, rows in r.store.acquisition(r.session_id)
             for row in rows]
    return min(times), max(times)


def fault_after(r: Rig, n_done: int, act) -> list[ev.Event]:
    """A listener list whose listener runs `act` once when `n_done` attitudes are recorded."""
    heard: list[ev.Event] = []
    fired = []

    def listener(e: ev.Event) -> None:
        heard.append(e)
        if isinstance(e, ev.Recorded) and not fired and \
                len([1 for _, _, d in r.store.attempts(r.session_id) if d]) == n_done:
            fired.append(1)
            act()

    return [heard, listener]  # type: ignore[list-item]


def test_a_run_stores_frames_covering_it_and_the_clock_offset(tmp_path):
    with rig(tmp_path) as r, reference_sim(r, clock_offset_s=2.5) as sim, \
            connected(sim) as ref:
        heard: list[ev.Event] = []
        t0 = time.time()
        out = engine(r, ref, [heard.append]).run()
        t1 = time.time()
        assert out.status == "completed" and out.done == 14
        frames = r.store.reference_samples(r.session_id)
        first, last = readings_span(r)
        # the frames cover every reading, at the reference's rate, none lost or repeated
        assert frames[0].host_time <= first + 0.2 and frames[-1].host_time >= last - 0.2
        seqs = [f.seq for f in frames]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
        assert len(frames) >= 0.8 * RATE_HZ * (last - first)
        # the field as the reference sent it: its model at each frame's own time
        for f in frames[::50]:
            t = f.utc_ms / 1000.0 - sim.utc_at_world_zero - 2.5
            assert f.field_nt == pytest.approx(sim.true_field_ned(t), abs=0.5)
        status = r.store.reference_status(r.session_id)
        assert status and status[-1].frames >= len(frames)
        assert status[-1].lost_frames == 0 and status[-1].checksum_errors == 0
        # host minus reference clock: the simulated reference runs 2.5 s ahead
        assert status[-1].offset_s == pytest.approx(-2.5, abs=0.010)
        # listeners hear the field at most 5 times a second, quiet and undisturbed
        readings = [e for e in heard if isinstance(e, ev.ReferenceReading)]
        assert 0 < len(readings) <= 5 * (t1 - t0) + 1
        assert all(not e.disturbed and max(map(abs, e.variation_nt)) < 5.0 for e in readings)
        kinds = [k for _, k, _, _ in r.store.events(r.session_id)]
        assert "disturbed" not in kinds and "fault" not in kinds


def test_a_step_in_the_field_is_one_disturbed_spell_with_its_end(tmp_path):
    with rig(tmp_path) as r:
        step = Step(start_s=3.0, duration_s=2.0, delta_ned=(0.0, 30.0, 0.0))
        with reference_sim(r, variation=FieldVariation(steps=(step,))) as sim, \
                connected(sim) as ref:
            heard: list[ev.Event] = []
            out = engine(r, ref, [heard.append]).run()
        assert out.status == "completed"
        spells = [d for _, k, _, d in r.store.events(r.session_id) if k == "disturbed"]
        assert len(spells) >= 1
        for d in spells:
            assert d["end_host_time"] is not None and d["end_host_time"] > d["start_host_time"]
            assert d["max_rate_nt_per_s"] > d["limit_nt_per_s"] == 2.0
        readings = [e for e in heard if isinstance(e, ev.ReferenceReading)]
        assert any(e.disturbed for e in readings)
        # the live rate is calibration.disturbance's windowed rate over the stored frames
        frames = r.store.reference_samples(r.session_id)
        at = {f.host_time: f.utc_ms / 1000.0 for f in frames}
        live = trailing_rates([at[e.host_time] for e in readings],
                              [f.utc_ms / 1000.0 for f in frames],
                              [f.field_nt for f in frames])
        assert [e.rate_nt_per_s for e in readings] == pytest.approx(
            np.nan_to_num(live), rel=1e-6, abs=1e-9)
        assert [e.disturbed for e in readings] == list(live > 2.0)


@pytest.mark.parametrize("hz", [10, 50])
def test_sensor_noise_alone_does_not_reach_the_rate_limit(hz):
    """0.05 nT of noise (the simulator's): the windowed rate stays far below the default
    limit, where the rate between consecutive frames does not."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 120.0, 1.0 / hz)
    f = np.array([20000.0, 0.0, 45000.0]) + rng.normal(0.0, 0.05, (t.size, 3))
    at = t[t >= RATE_WINDOW_S]
    assert np.nanmax(trailing_rates(at, t, f)) < DEFAULT_RATE_LIMIT_NT_PER_S / 4
    assert np.max(field_rates(t, f)) > DEFAULT_RATE_LIMIT_NT_PER_S


def test_the_windowed_rate_of_a_ramp_is_its_slope():
    t = np.arange(0.0, 10.0, 0.05)
    f = np.outer(t, [3.0, -4.0, 0.0]) + 48000.0
    r = trailing_rates([0.0, 0.05, 0.1, 5.0, 9.95], t, f)
    assert np.isnan(r[0]) and np.isnan(r[1])      # one and two frames: no slope
    assert r[2:] == pytest.approx(5.0, rel=1e-9)


def test_a_reference_that_stops_stops_the_run_and_resume_continues(tmp_path):
    with rig(tmp_path) as r, reference_sim(r) as sim:
        with connected(sim) as ref:
            heard, listener = fault_after(r, 4, lambda: sim.inject("silence"))
            out = engine(r, ref, [listener]).run()
        assert out.status == "failed" and 4 <= out.done < 14, out
        assert "refmag" in (out.error or "") and sim.path in (out.error or "")
        faults = [d for _, k, _, d in r.store.events(r.session_id) if k == "fault"]
        assert len(faults) == 1 and faults[0]["type"] == "RefmagSilent"
        assert not r.sim.turntable.moving
        assert r.store.status(r.session_id) == "failed"
        assert r.store.next_plan_index(r.session_id) is not None
        kept_readings = r.store.readings_fingerprint(r.session_id)
        kept_frames = r.store.reference_samples(r.session_id)
        assert kept_frames and kept_readings
        sim.clear("silence")
        with connected(sim) as ref2:  # a resumed run opens the line again
            out2 = engine(r, ref2).run()
        assert out2.status == "completed" and out2.done == 14
        after = r.store.readings_fingerprint(r.session_id)
        assert all(after[k] == v for k, v in kept_readings.items())
        frames = r.store.reference_samples(r.session_id)
        assert frames[:len(kept_frames)] == kept_frames  # nothing lost or changed
        resumed = frames[len(kept_frames):]
        assert len(resumed) >= RATE_HZ  # the resumed segment recorded its own frames
        assert resumed[0].host_time > kept_frames[-1].host_time
        assert readings_span(r)[1] <= resumed[-1].host_time + 0.2


def test_garbage_on_the_reference_line_is_its_fault(tmp_path):
    with rig(tmp_path) as r, reference_sim(r) as sim, connected(sim) as ref:
        _, listener = fault_after(r, 3, lambda: sim.inject("garbage"))
        out = engine(r, ref, [listener]).run()
        assert out.status == "failed" and out.done >= 3
        faults = [d for _, k, _, d in r.store.events(r.session_id) if k == "fault"]
        assert [d["type"] for d in faults] == ["RefmagGarbage"]
        assert "garbage" in faults[0]["error"]
        assert not r.sim.turntable.moving
        assert r.store.reference_samples(r.session_id)


def test_an_optional_reference_that_stops_is_lost_and_the_run_completes(tmp_path):
    with rig(tmp_path) as r, reference_sim(r) as sim, connected(sim) as ref:
        heard, listener = fault_after(r, 4, lambda: sim.inject("silence"))
        out = engine(r, ref, [listener], optional=True).run()
        assert out.status == "completed" and out.done == 14
        stored = r.store.events(r.session_id)
        lost = [d for _, k, _, d in stored if k == "reference_lost"]
        assert len(lost) == 1 and "no valid frame" in lost[0]["error"]
        assert "fault" not in [k for _, k, _, _ in stored]
        assert any(isinstance(e, ev.ReferenceLost) for e in heard)
        frames = r.store.reference_samples(r.session_id)
        first, last = readings_span(r)
        # frames until it stopped are kept; none after
        assert frames and frames[0].host_time <= first + 0.2
        assert frames[-1].host_time < last


def test_a_field_that_moves_away_from_the_bench_mid_run_is_a_fault(tmp_path):
    with rig(tmp_path) as r, reference_sim(r) as sim, connected(sim) as ref:
        n, e, d = site_field(r)

        def magnet() -> None:  # something magnetic put beside the reference: +3000 nT down
            sim.config = dataclasses.replace(sim.config, main_ned_nt=(n, e, d + 3000.0))

        _, listener = fault_after(r, 3, magnet)
        out = engine(r, ref, [listener]).run()
        assert out.status == "failed" and out.done >= 3
        faults = [d for _, k, _, d in r.store.events(r.session_id) if k == "fault"]
        assert [f["type"] for f in faults] == ["ReferenceFieldError"]
        msg = faults[0]["error"]
        bench_total = r.store.session(r.session_id).bench["field"]["total_nt"]
        assert f"{bench_total:.0f} nT" in msg and "2000 nT" in msg and "[field]" in msg
        assert not r.sim.turntable.moving
        assert r.store.next_plan_index(r.session_id) is not None


def test_a_store_that_refuses_the_frames_stops_the_run(tmp_path):
    import sqlite3

    with rig(tmp_path) as r, reference_sim(r) as sim, connected(sim) as ref:
        def refuse() -> None:  # the store starts refusing reference frames (a real SQLite error)
            con = sqlite3.connect(r.store.path)
            con.execute("CREATE TRIGGER refuse BEFORE INSERT ON reference_samples "
                        "BEGIN SELECT RAISE(ABORT, 'no room for frames'); END")
            con.commit()
            con.close()

        _, listener = fault_after(r, 3, refuse)
        out = engine(r, ref, [listener]).run()
        assert out.status == "failed" and 3 <= out.done < 14, out
        assert "no room for frames" in (out.error or "")
        assert not r.sim.turntable.moving
        assert r.store.next_plan_index(r.session_id) is not None
        assert r.store.reference_samples(r.session_id)  # those stored before are kept
