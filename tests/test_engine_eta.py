"""The run's ETA counts the soaks and the ramp still to come (issue 10), in wall seconds:
on the simulated bench over real sockets and ptys, whose soaks run SOAK_SCALE times faster
than the wall clock and whose ramps at simbench.ramp_time_scale."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from procedures import api
from procedures import events as ev
from procedures.bench import sim_bench
from procedures.engine import MOVE_GUESS_S
from procedures.estimate import ROOM_C, per_attitude_s, soak_s
from procedures.procedure import load_procedure
from procedures.simbench import ramp_time_scale
from tests.thermal_helpers import SOAK_SCALE, thermal_rig

ROOT = Path(__file__).resolve().parents[1]


def test_the_eta_counts_both_soaks_scaled_and_drops_when_the_first_is_over(tmp_path):
    chamber = sim_bench(thermal=True).chamber
    ramp, lag = chamber["ramp_c_per_min"], chamber["probe_lag_s"]
    with thermal_rig(tmp_path, "SN-ETA1") as rig:
        proc = rig.procedure
        t24, t27 = proc.plateaus
        soaks = (soak_s(ROOM_C, t24.soak, t24.setpoint_c, ramp, lag)
                 + soak_s(t24.setpoint_c, t27.soak, t27.setpoint_c, ramp, lag))
        heard: list[ev.Event] = []
        engine = rig.engine([heard.append])

        def hear(e):  # the run's first soak is what this test needs: stop after it
            if isinstance(e, ev.Recorded):
                engine.abort()

        engine.add_listener(hear)
        out = engine.run()
        assert out.status == "aborted", out.error
        n = len(rig.store.plan(rig.session_id))
        attitudes = n * (per_attitude_s(proc.settle, proc.acquisition) + MOVE_GUESS_S)
        progress = [e for e in heard if isinstance(e, ev.Progress)]
        first = progress[0]
        # minutes of bench soak in seconds of wall time, not left out
        assert abs(first.eta_s - (attitudes + soaks / SOAK_SCALE)) < 0.05 * soaks / SOAK_SCALE
        # a progress right after the first soak, before any attitude is recorded
        i = next(i for i, e in enumerate(heard) if isinstance(e, ev.SoakOutcome))
        after = heard[i + 1]
        assert isinstance(after, ev.Progress) and after.done == 0
        assert after.eta_s < first.eta_s
        # what is left of the soaks is about the second one's, from where the probe is
        left = after.eta_s - attitudes
        second = soak_s(t24.setpoint_c, t27.soak, t27.setpoint_c, ramp, lag) / SOAK_SCALE
        print(f"first ETA {first.eta_s:.1f} s, after the first soak {after.eta_s:.1f} s, "
              f"soaks {soaks / SOAK_SCALE:.1f} s then {left:.1f} s (estimate {second:.1f} s)")
        assert 0.5 * second < left < 1.5 * second, (left, second)


def test_the_eta_after_the_ramps_first_tour_still_has_the_ramps_rest(tmp_path):
    # ramp-short.toml as it is: up 24 -> 40 deg C, a 15-min hold (18 s of wall time at
    # its ramp scale), then a plateau at 36 deg C; stopped after the first tour
    proc = load_procedure(ROOT / "tests" / "data" / "ramp-short.toml")
    spec = proc.ramp
    assert spec is not None and spec.down_to_c is None
    chamber = sim_bench(thermal=True).chamber
    ramp, lag = chamber["ramp_c_per_min"], chamber["probe_lag_s"]
    scale = ramp_time_scale(SOAK_SCALE, proc.acquisition.rate_hz)
    with thermal_rig(tmp_path, "SN-ETA2", proc) as rig:
        ramp_q = next(q.idx for q in rig.store.plateaus(rig.session_id) if q.key == "ramp")
        plan = rig.store.plan(rig.session_id)
        tour = sum(1 for e in plan if e.plateau == ramp_q)
        heard: list[tuple[ev.Event, float]] = []
        engine = rig.engine()

        def hear(e):  # with the simulated world's time when heard (the engine's thread)
            heard.append((e, rig.sim.world.now()))
            if sum(isinstance(x, ev.Recorded) for x, _ in heard) == tour:
                engine.abort()

        engine.add_listener(hear)
        out = engine.run()
        assert out.status == "aborted", out.error
        events = [e for e, _ in heard]
        # after the ramp: the plateau at 36 deg C, soaked from where the ramp ends
        (t36,) = [p for p in proc.plateaus if p.ramp is None]
        after_ramp = ((len(plan) - tour)
                      * (per_attitude_s(proc.settle, proc.acquisition) + MOVE_GUESS_S)
                      + soak_s(spec.end_c, t36.soak, t36.setpoint_c, ramp, lag) / SOAK_SCALE)
        first = next(e for e in events if isinstance(e, ev.Progress))
        assert first.eta_s - after_ramp > spec.schedule_s() / scale
        started = next(t for e, t in heard if isinstance(e, ev.RampStarted))
        i = max(i for i, e in enumerate(events) if isinstance(e, ev.Recorded))
        after, now = heard[i + 1]  # the progress after the first tour's last visit
        assert isinstance(after, ev.Progress) and after.done == tour
        # the ramp's schedule has this much bench time left at least (the up stage may
        # take longer than planned, never less: the chamber's limit is the ramp's rate)
        rest = spec.schedule_s() - (now - started)
        assert rest > 0.5 * spec.schedule_s(), "the tour outlasted the ramp: say nothing"
        print(f"first ETA {first.eta_s:.1f} s, after the first tour {after.eta_s:.1f} s, "
              f"of it the ramp {after.eta_s - after_ramp:.1f} s; its rest {rest / scale:.1f} s")
        assert after.eta_s - after_ramp >= 0.9 * rest / scale
        assert after.eta_s - after_ramp <= 1.1 * spec.schedule_s() / scale


def test_the_eta_soaks_at_the_bench_files_chamber_ramp_and_probe_lag(tmp_path):
    bench = sim_bench(thermal=True)
    slow = dataclasses.replace(bench, chamber={**bench.chamber, "ramp_c_per_min": 0.5,
                                               "probe_lag_s": 1800.0})
    with thermal_rig(tmp_path, "SN-ETA3") as rig:
        t24, t27 = rig.procedure.plateaus

        def first_eta(b):  # the ETA the run starts with, then stopped before its soak
            heard: list[ev.Progress] = []
            engine = api.engine_for(rig.store, rig.session_id, rig.turntable, rig.probe,
                                    [rig.clock], bench=b, chamber=rig.chamber)

            def hear(e):
                if isinstance(e, ev.Progress):
                    heard.append(e)
                    engine.abort()

            engine.add_listener(hear)
            assert engine.run().status == "aborted"
            return heard[0].eta_s

        def soaks(c):
            return (soak_s(ROOM_C, t24.soak, t24.setpoint_c, c["ramp_c_per_min"],
                           c["probe_lag_s"])
                    + soak_s(t24.setpoint_c, t27.soak, t27.setpoint_c, c["ramp_c_per_min"],
                             c["probe_lag_s"])) / SOAK_SCALE

        more = first_eta(slow) - first_eta(bench)
        expected = soaks(slow.chamber) - soaks(bench.chamber)
        assert expected > 5.0
        assert abs(more - expected) < 0.01 * expected, (more, expected)
