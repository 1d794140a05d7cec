"""Plateaus in the session store, on each backend: stored with the plan, append-only, in
the raw digest of a thermal session and absent from a room-temperature session's (its text
is unchanged)."""

from __future__ import annotations

import sqlite3

import pytest

from procedures.store import PlateauRow, SessionStore, Store

PLAN = [("T025.A", "fit", 0.0, 45.0, 0.0), ("T025.B", "fit", 60.0, 90.0, 120.0),
        ("T090.A", "verify", 0.0, 45.0, 0.0)]
SOAK = {"band_c": 1.0, "max_slope_c_per_min": 0.05, "window_s": 300.0, "timeout_s": 7200.0}


def thermal(store: Store, hot_c: float = 90.0) -> int:
    return store.create_session(
        operator="t", unit_serial="SN1", probe_model="MB", probe_serial="SN1",
        probe_firmware="1", bench_id="B1", bench={}, procedure_name="p", procedure_text="x",
        plan=PLAN, plateaus=[PlateauRow(0, "T025", "fit", 25.0, SOAK),
                             PlateauRow(1, "T090", "verify", hot_c, SOAK)],
        plan_plateaus=[0, 0, 1])


def test_plateaus_round_trip_with_the_plateau_of_each_plan_entry(store):
    sid = thermal(store)
    assert [q.setpoint_c for q in store.plateaus(sid)] == [25.0, 90.0]
    assert store.plateaus(sid)[1].soak == SOAK
    assert [e.plateau for e in store.plan(sid)] == [0, 0, 1]


def test_a_session_without_plateaus_has_none(store):
    sid = store.create_session(
        operator="t", unit_serial="SN1", probe_model="MB", probe_serial="SN1",
        probe_firmware="1", bench_id="B1", bench={}, procedure_name="p", procedure_text="x",
        plan=PLAN)
    assert store.plateaus(sid) == [] and {e.plateau for e in store.plan(sid)} == {None}
    assert not any(line.startswith("plateau") or line.startswith("plan-plateau")
                   for line in store.raw_lines(sid))


def test_plateaus_are_append_only(tmp_path):
    path = tmp_path / "s.sqlite"
    store = SessionStore(path)
    thermal(store)
    store.close()
    db = sqlite3.connect(path)
    for sql in ("UPDATE plateaus SET setpoint_c = 30", "DELETE FROM plateaus",
                "UPDATE plan_plateau SET plateau_idx = 0", "DELETE FROM plan_plateau"):
        with pytest.raises(sqlite3.DatabaseError, match="append-only"):
            db.execute(sql)


def test_the_raw_digest_covers_the_plateaus(store):
    a, b = thermal(store), thermal(store, hot_c=95.0)
    lines = list(store.raw_lines(a))
    plateau = [x for x in lines if x.startswith("plateau|")]
    assert plateau[1].split("|")[:5] == ["plateau", "1", "T090", "verify", "90.0"]
    assert [x for x in lines if x.startswith("plan-plateau|")] == [
        "plan-plateau|0|0", "plan-plateau|1|0", "plan-plateau|2|1"]
    # the same session with another setpoint: another digest (uids differ too, so compare
    # the lines without the session line)
    other = [x for x in store.raw_lines(b) if not x.startswith("session|")]
    assert other != [x for x in lines if not x.startswith("session|")]


def test_a_plateau_index_per_plan_entry_or_none(store):
    with pytest.raises(ValueError, match="one plateau index per plan entry"):
        store.create_session(
            operator="t", unit_serial="SN1", probe_model="MB", probe_serial="SN1",
            probe_firmware="1", bench_id="B1", bench={}, procedure_name="p",
            procedure_text="x", plan=PLAN, plateaus=[PlateauRow(0, "T", "fit", 25.0, SOAK)],
            plan_plateaus=[0])


def test_a_thermal_session_copied_to_postgresql_keeps_its_plateaus_and_digest(tmp_path, pg_url):
    from procedures.store.postgres import PostgresStore

    src = SessionStore(tmp_path / "s.sqlite")
    sid = thermal(src)
    dst = PostgresStore(pg_url)
    new = dst.copy_session(src, sid)
    assert dst.plateaus(new) == src.plateaus(sid)
    assert [e.plateau for e in dst.plan(new)] == [0, 0, 1]
    assert dst.raw_digest(new) == src.raw_digest(sid)
