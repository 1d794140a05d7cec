"""The engine at temperature plateaus, against the simulators over real sockets and ptys:
plateau order, soak events in the store, and chamber faults (over-temperature trip, sensor
break, a silent chamber) stopping the run safely and leaving it resumable."""

from __future__ import annotations

from collections import Counter

import pytest

from procedures import events as ev
from tests.thermal_helpers import thermal_rig


def test_plateaus_run_in_order_each_after_its_soak(tmp_path):
    with thermal_rig(tmp_path) as rig:
        heard: list[ev.Event] = []
        out = rig.engine([heard.append]).run()
        assert out.status == "completed", out.error
        store, sid = rig.store, rig.session_id
        plan = store.plan(sid)
        plateaus = store.plateaus(sid)
        assert [q.setpoint_c for q in plateaus] == [24.0, 27.0]
        # plateau by plateau, as written: 6 entries at T24, then 3 at T27
        assert [e.plateau for e in plan] == [0] * 6 + [1] * 3
        assert [e.key.split(".")[0] for e in plan] == ["T24"] * 6 + ["T27"] * 3
        # every entry done exactly once
        attempts = store.attempts(sid)
        assert Counter(idx for _, idx, ok in attempts if ok) == Counter(range(len(plan)))
        # the store's record: a soak start and its end before each plateau's first move
        kinds = [(k, d) for _, k, _, d in store.events(sid)
                 if k in ("soak_start", "soaked", "soak_timeout")]
        assert [k for k, _ in kinds] == ["soak_start", "soaked", "soak_start", "soaked"]
        ends = [d for k, d in kinds if k == "soaked"]
        for q, d in zip(plateaus, ends, strict=True):
            assert d["key"] == q.key and d["soaked"] is True
            assert abs(d["last_c"] - q.setpoint_c) <= 1.0
            assert abs(d["slope_c_per_min"]) <= 0.5
            assert d["soak_s"] >= 30  # a full window of bench time
        order = [type(e).__name__ for e in heard
                 if isinstance(e, ev.SoakStarted | ev.Soaked | ev.AttitudeStarted)]
        assert order[:3] == ["SoakStarted", "Soaked", "AttitudeStarted"]
        assert order[8:11] == ["SoakStarted", "Soaked", "AttitudeStarted"]
        # the probe's temperature at acquisition is the plateau's, within the band
        for entry, _done, rows in store.acquisition(sid):
            sp = plateaus[entry.plateau].setpoint_c
            assert all(abs(r.temp_c - sp) <= 1.5 for r in rows), (entry.key, rows[0].temp_c)
        # the first attempt of each plateau keeps its soak record with the attitude
        first = store.done(sid)[0].settle
        assert first["soak"]["key"] == "T24" and store.done(sid)[1].settle.get("soak") is None
        # the run is over: the heater is off
        assert rig.sim.chamber.mode == "off"


def _inject_at_second_plateau(rig, fault):
    """A listener that injects `fault` into the chamber once the second soak has begun."""
    def listener(e):
        if isinstance(e, ev.SoakStarted) and e.plateau == 1:
            rig.sim.chamber.inject(fault)
    return listener


@pytest.mark.parametrize(("fault", "error"), [
    ("over_temperature", "OverTemperatureTrip"),
    ("sensor_break", "SensorBreak"),
    ("silence", "ChamberNoResponse"),
    ("frozen_heartbeat", "ChamberHeartbeatFrozen"),
])
def test_a_chamber_fault_stops_the_table_makes_the_heater_safe_and_keeps_everything(
        tmp_path, fault, error):
    with thermal_rig(tmp_path) as rig:
        out = rig.engine([_inject_at_second_plateau(rig, fault)]).run()
        assert out.status == "failed" and error in (out.error or ""), out.error
        store, sid = rig.store, rig.session_id
        # the first plateau is recorded, the rest resumable
        assert out.done == 6
        assert store.next_plan_index(sid) == 6 and store.status(sid) != "complete"
        faults = [d for _, k, _, d in store.events(sid) if k == "fault"]
        assert len(faults) == 1 and faults[0]["type"] == error
        # the table was told to stop and is at rest
        assert "stop" in rig.sim.turntable.log.names()
        assert not rig.sim.turntable.moving
        # every reading the engine took is in the store, the soak's too
        assert store.count_readings(sid) > sum(d.n_readings for d in store.done(sid).values())
        if fault == "frozen_heartbeat":
            rig.sim.chamber.clear(fault)
            assert rig.sim.chamber.log.names()[-1] == "mode:off"  # heard, then frozen again
        elif fault != "silence":
            # heater safe: the controller was switched off (a silent one cannot be asked)
            assert rig.sim.chamber.mode == "off"
            assert rig.sim.chamber.log.names()[-1] == "mode:off"
        else:
            rig.sim.chamber.clear("silence")
        # resumable: the fault cleared, the same session runs to the end, nothing repeated
        if fault in ("over_temperature", "sensor_break"):
            rig.sim.chamber.clear(fault)
            rig.chamber.reset_alarm()
        again = rig.engine().run()
        assert again.status == "completed", again.error
        done = [idx for _, idx, ok in store.attempts(sid) if ok]
        assert sorted(done) == list(range(len(store.plan(sid))))
        soaks = [d["key"] for _, k, _, d in store.events(sid) if k == "soak_start"]
        assert soaks == ["T24", "T27", "T27"]  # the interrupted plateau is soaked again
