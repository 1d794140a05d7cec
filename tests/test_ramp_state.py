"""Where a session's record leaves each ramp (procedures.store.derived.ramp_state), on each
backend: the stage its last ramp event names, "done" once its ramp_done is recorded (a
later resume does not undo it), plateaus never started absent; the next attitude to record
and the attempts the fit uses follow it."""

from __future__ import annotations

from procedures.events import RampDone, RampStage, RampStarted
from procedures.store import PlateauRow, ReadingRow, Store, derived

SOAK = {"band_c": 1.0, "max_slope_c_per_min": 0.05, "window_s": 300.0, "timeout_s": 7200.0}
PLAN = [("T025.A", "fit", 0.0, 45.0, 0.0), ("RAMP.A", "fit", 60.0, 90.0, 120.0),
        ("HOT.A", "fit", 0.0, 45.0, 0.0)]


def ramp_session(store: Store) -> int:
    return store.create_session(
        operator="t", unit_serial="SN1", probe_model="MB", probe_serial="SN1",
        probe_firmware="1", bench_id="B1", bench={}, procedure_name="p", procedure_text="x",
        plan=PLAN, plateaus=[PlateauRow(0, "T025", "fit", 25.0, SOAK),
                             PlateauRow(1, "RAMP", "fit", 25.0, SOAK),
                             PlateauRow(2, "HOT", "fit", 90.0, SOAK)],
        plan_plateaus=[0, 1, 2])


def started(store: Store, sid: int, plateau: int, stage: str = "up") -> None:
    store.add_event(sid, RampStarted.kind, {
        "plateau": plateau, "key": "RAMP", "from_c": 25.0, "to_c": 150.0,
        "rate_c_per_min": 5.0, "hold_min": 40.0, "down_to_c": 25.0, "readings": 10,
        "rate_hz": 100.0, "stage": stage, "resumed": stage != "up"})


def stage(store: Store, sid: int, plateau: int, name: str) -> None:
    store.add_event(sid, RampStage.kind, {"plateau": plateau, "stage": name,
                                          "working_setpoint_c": 150.0, "bench_s": 60.0,
                                          "visits": 3})


def done(store: Store, sid: int, plateau: int) -> None:
    store.add_event(sid, RampDone.kind, {"plateau": plateau, "key": "RAMP", "visits": 9,
                                         "bench_s": 600.0, "min_c": 25.0, "max_c": 150.0})


def test_a_session_without_ramp_events_has_no_ramp_state(store):
    sid = ramp_session(store)
    assert derived.ramp_state(store, sid) == {}
    assert derived.unfinished_ramps(store, sid) == set()
    assert derived.ramp_plateaus(store, sid) == set()


def test_the_last_recorded_stage_then_done(store):
    sid = ramp_session(store)
    started(store, sid, 1)
    assert derived.ramp_state(store, sid) == {1: "up"}
    stage(store, sid, 1, "hold")
    assert derived.ramp_state(store, sid) == {1: "hold"}
    started(store, sid, 1, "hold")  # a stopped run resumed in the hold
    stage(store, sid, 1, "down")
    assert derived.ramp_state(store, sid) == {1: "down"}
    assert derived.unfinished_ramps(store, sid) == {1}
    assert derived.ramp_plateaus(store, sid) == {1}
    done(store, sid, 1)
    assert derived.ramp_state(store, sid) == {1: "done"}
    assert derived.unfinished_ramps(store, sid) == set()
    assert derived.ramp_plateaus(store, sid) == {1}


def test_done_is_not_undone_by_a_later_start(store):
    sid = ramp_session(store)
    started(store, sid, 1)
    done(store, sid, 1)
    started(store, sid, 1, "down")
    assert derived.ramp_state(store, sid) == {1: "done"}
    assert derived.unfinished_ramps(store, sid) == set()


def test_each_plateau_has_its_own_state(store):
    sid = ramp_session(store)
    started(store, sid, 1)
    started(store, sid, 2)
    stage(store, sid, 2, "hold")
    done(store, sid, 1)
    assert derived.ramp_state(store, sid) == {1: "done", 2: "hold"}
    assert derived.unfinished_ramps(store, sid) == {2}
    assert derived.ramp_plateaus(store, sid) == {1, 2}


def visit(store: Store, sid: int, idx: int) -> None:
    att = store.start_attempt(sid, idx)
    ids = store.add_readings(att, [("acquire", ReadingRow(1.0, 0, 0, (21000.0, 0.0, 44000.0),
                                                         (0.0, 0.0, 9.8), 25.0))])
    store.finish_attempt(att, (0.0, 45.0, 0.0), {}, ids[0], ids[-1])


def test_a_ramp_running_is_recorded_again_and_its_visits_all_fit(store):
    sid = ramp_session(store)
    for idx in (0, 1, 1, 2):
        visit(store, sid, idx)
    assert derived.next_plan_index(store, sid) is None
    assert [d.plan_idx for d in derived.fit_attempts(store, sid)] == [0, 1, 2]
    started(store, sid, 1)
    assert derived.next_plan_index(store, sid) == 1  # its entry visited, the ramp not over
    assert [d.plan_idx for d in derived.fit_attempts(store, sid)] == [0, 1, 1, 2]
    done(store, sid, 1)
    assert derived.next_plan_index(store, sid) is None
    assert [d.plan_idx for d in derived.fit_attempts(store, sid)] == [0, 1, 1, 2]
