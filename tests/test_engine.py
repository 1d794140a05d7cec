"""The run engine against the real simulators (Modbus TCP on loopback, probe on a pty)."""

from __future__ import annotations

import json
import threading
import time

from procedures import events as ev
from procedures.engine import Acquire, Checkpoint, Engine, Move, Record, Settle, steps
from procedures.store import PlanEntry


def make_engine(r, listeners=()):
    return Engine(r.store, r.session_id, r.turntable, r.probe, r.procedure.settle,
                  r.procedure.acquisition, listeners=list(listeners))


def test_steps_put_a_checkpoint_before_every_move():
    plan = [PlanEntry(i, f"k{i}", "fit", 0.0, 90.0, 0.0) for i in range(3)]
    kinds = [type(s) for s in steps(plan, None, None)]  # type: ignore[arg-type]
    assert kinds == [Checkpoint, Move, Settle, Acquire, Record] * 3


def test_full_run_records_every_attitude_once(tmp_path):
    from tests.store_helpers import rig

    with rig(tmp_path) as r:
        events = []
        out = make_engine(r, [events.append]).run()
        assert out.status == "completed" and out.done == out.total == 14
        attempts = r.store.attempts(r.session_id)
        assert [idx for _, idx, _ in attempts] == list(range(14))
        assert all(done for _, _, done in attempts)
        for entry, done, rows in r.store.acquisition(r.session_id):
            assert done.n_readings == len(rows) == 10
            # the actual attitude is where the table really stopped
            assert abs(done.actual[1] - entry.theta_deg) < 0.02
            assert done.settle["stable"] is True
        # every reading the engine announced is in the store, none twice
        announced = [e.id for e in events if isinstance(e, ev.Reading)]
        assert len(announced) == len(set(announced)) == r.store.count_readings(r.session_id)
        kinds = [k for _, k, _, _ in r.store.events(r.session_id)]
        assert kinds[0] == "start" and kinds[-1] == "stop"
        assert r.store.status(r.session_id) == "acquired"
        # the stored (and logged) form of the typed events is what stores have always held
        stored = r.store.events(r.session_id)
        assert stored[0][3] == {"resumed": False, "done": 0, "total": 14, "next": 0}
        assert stored[-1][3] == {"status": "completed", "done": 14, "total": 14}
        settle = [e.to_dict() for e in events if e.kind == "settle"]
        assert {d["state"] for d in settle} >= {"dwell", "stable"}
        assert set(settle[0]) == {"state", "dwell_s"}
        first = next(e for e in events if isinstance(e, ev.AttitudeStarted)).to_dict()
        assert set(first) == {"idx", "key", "role", "commanded", "attempt", "estimated_move_s"}
        reading = next(e for e in events if isinstance(e, ev.Reading)).to_dict()
        assert set(reading) == {"id", "attempt", "phase", "seq", "t_ms", "host_time", "mag",
                                "acc", "temp_c"}
        for e in events:  # every event is plain JSON data
            json.dumps(e.to_dict())
        # progress reaches the end with no time left
        last = [e for e in events if isinstance(e, ev.Progress)][-1]
        assert (last.done, last.total, last.eta_s) == (14, 14, 0)


def test_pause_takes_effect_at_the_next_checkpoint(tmp_path):
    from tests.store_helpers import rig

    with rig(tmp_path) as r:
        events = []
        engine = make_engine(r)

        def listener(e):
            events.append(e)
            if isinstance(e, ev.Recorded) and e.idx == 1:
                engine.pause()

        engine.add_listener(listener)
        engine.start()
        deadline = time.time() + 20
        while not any(isinstance(e, ev.Paused) for e in events) and time.time() < deadline:
            time.sleep(0.02)
        moves_at_pause = sum(isinstance(e, ev.AttitudeStarted) for e in events)
        assert moves_at_pause == 2  # paused before the third move
        time.sleep(0.5)
        assert sum(isinstance(e, ev.AttitudeStarted) for e in events) == moves_at_pause
        assert not r.sim.turntable.moving
        engine.resume()
        out = engine.wait(60)
        assert out is not None and out.status == "completed"
        kinds = [k for _, k, _, _ in r.store.events(r.session_id)]
        assert kinds.count("pause") == 1 and kinds.count("resume") == 1


def test_abort_stops_the_table_keeps_data_and_resume_continues(tmp_path):
    from tests.store_helpers import rig

    with rig(tmp_path) as r:
        engine = make_engine(r)
        fired = threading.Event()

        def listener(e):
            # abort while the table is moving to the 4th attitude
            if isinstance(e, ev.AttitudeStarted) and e.idx == 3 and not fired.is_set():
                fired.set()
                engine.abort()

        engine.add_listener(listener)
        engine.start()
        out = engine.wait(60)
        assert out is not None and out.status == "aborted" and out.done == 3
        assert not r.sim.turntable.moving
        kept = r.store.readings_fingerprint(r.session_id)
        assert kept and r.store.status(r.session_id) == "aborted"
        assert r.store.next_plan_index(r.session_id) == 3
        # resume on the same drivers: finished attitudes are not replayed
        out2 = make_engine(r).run()
        assert out2.status == "completed" and out2.done == 14
        attempts = r.store.attempts(r.session_id)
        assert [idx for _, idx, done in attempts if done] == list(range(14))
        assert [idx for _, idx, done in attempts if not done] == [3]  # the aborted attempt
        after = r.store.readings_fingerprint(r.session_id)
        assert all(after[k] == v for k, v in kept.items())  # nothing changed or lost


def test_turntable_fault_stops_and_leaves_the_session_resumable(tmp_path):
    from tests.store_helpers import rig

    with rig(tmp_path) as r:
        engine = make_engine(r)
        heard = []

        def listener(e):
            heard.append(e)
            if isinstance(e, ev.Recorded) and e.idx == 4:
                r.sim.turntable.inject("following_error")  # the next move stalls

        engine.add_listener(listener)
        out = engine.run()
        # listeners (the CLI's progress line, the GUI's error banner) hear the fault once
        said = [e for e in heard if isinstance(e, ev.Fault)]
        assert len(said) == 1 and said[0].type == "FollowingError"
        assert out.status == "failed" and "following" in (out.error or "").lower()
        assert out.done == 5
        assert not r.sim.turntable.moving
        assert r.store.status(r.session_id) == "failed"
        faults = [d for _, k, _, d in r.store.events(r.session_id) if k == "fault"]
        assert len(faults) == 1 and faults[0]["type"] == "FollowingError"
        r.turntable.reset()
        out2 = make_engine(r).run()
        assert out2.status == "completed"
        done_idx = [idx for _, idx, done in r.store.attempts(r.session_id) if done]
        assert done_idx == list(range(14))


def test_probe_unplugged_stops_the_run_and_resume_completes(tmp_path):
    from tests.store_helpers import rig

    with rig(tmp_path) as r:
        engine = make_engine(r)

        def listener(e):
            if isinstance(e, ev.Acquiring) and not r.sim.probe.faults:
                if len([1 for _, _, d in r.store.attempts(r.session_id) if d]) == 6:
                    r.sim.probe.inject("unplug")

        engine.add_listener(listener)
        out = engine.run()
        assert out.status == "failed" and out.done == 6, out
        assert "probe" in (out.error or "")
        assert not r.sim.turntable.moving
        kept = r.store.readings_fingerprint(r.session_id)
        r.sim.probe.clear("unplug")
        time.sleep(0.5)  # the driver reopens the line
        out2 = make_engine(r).run()
        assert out2.status == "completed" and out2.done == 14
        after = r.store.readings_fingerprint(r.session_id)
        assert all(after[k] == v for k, v in kept.items())
        for _, done, _ in r.store.acquisition(r.session_id):
            assert done.settle["lost_frames"] >= 0 and "checksum_errors" in done.settle


def test_settle_timeout_is_recorded_and_acquisition_goes_on(tmp_path):
    from procedures.procedure import SettleRule
    from tests.store_helpers import rig

    with rig(tmp_path) as r:
        # 0.001 nT spread is never reached with 10 nT noise: every settle times out
        strict = SettleRule(dwell_s=0.0, window=5, mag_spread_nt=0.001, acc_spread_ms2=1.0,
                            timeout_s=0.2)
        engine = Engine(r.store, r.session_id, r.turntable, r.probe, strict,
                        r.procedure.acquisition)

        def listener(e):
            if isinstance(e, ev.Recorded) and e.idx == 1:
                engine.abort()

        engine.add_listener(listener)
        out = engine.run()
        assert out.status == "aborted" and out.done == 2
        timeouts = [d for _, k, _, d in r.store.events(r.session_id) if k == "settle_timeout"]
        assert len(timeouts) == 2 and all(d["mag_spread_nt"] > 0.001 for d in timeouts)
        for _, done, rows in r.store.acquisition(r.session_id):
            assert done.settle["stable"] is False and len(rows) == 10


def test_the_store_keeps_exactly_the_stored_kinds(tmp_path):
    from tests.store_helpers import rig

    with rig(tmp_path) as r:
        engine = make_engine(r)

        def listener(e):
            if isinstance(e, ev.Recorded) and e.idx == 0:
                engine.pause()
            elif isinstance(e, ev.Paused):
                engine.resume()
            elif isinstance(e, ev.Recorded) and e.idx == 1:
                engine.abort()

        engine.add_listener(listener)
        assert engine.run().status == "aborted"
        kinds = [k for _, k, _, _ in r.store.events(r.session_id)]
        assert kinds == ["start", "pause", "resume", "abort", "stop"]
        assert set(kinds) <= {e.kind for e in ev.STORED}


def test_steps_take_the_plan_one_entry_at_a_time():
    """A stop rule chooses each next entry after the last one is recorded (its plan is a
    generator): the steps must not read ahead. They once listed the plan first, and every
    [stop] run went through its whole plan ("the target was not reached: no prediction")."""
    from procedures.procedure import Acquisition, SettleRule

    pulled: list[int] = []

    def plan():
        for i in range(3):
            pulled.append(i)
            yield PlanEntry(i, f"A{i}", "fit", 0.0, 90.0, 30.0 * i)

    it = steps(plan(), SettleRule(), Acquisition())
    assert isinstance(next(it), Checkpoint) and pulled == [0]
    kinds = [type(next(it)) for _ in range(4)]
    assert kinds == [Move, Settle, Acquire, Record] and pulled == [0]
    assert isinstance(next(it), Checkpoint) and pulled == [0, 1]
