"""A reference magnetometer's frames and line status in the session store, on a real SQLite
file and the real PostgreSQL of the suite: they come back in arrival order with every
value as sent, each session keeps its own, a batch holding a number that is not finite is
refused whole with one line, and the database itself refuses a changed or deleted row and
a non-finite number written past the store."""

from __future__ import annotations

import dataclasses
import math
import sqlite3

import psycopg
import pytest

from procedures.errors import StoreError
from procedures.store import Store
from procedures.store.postgres import PostgresStore
from procedures.store.rows import ReferenceRow, ReferenceStatusRow
from procedures.store.sqlite import SessionStore
from tests.test_store_digest import record


def frame(i: int) -> ReferenceRow:
    """A frame as the driver hands one over: host arrival time, seq, its own UTC ms clock,
    field nT in its own axes (values that need every digit of a float64), temperature."""
    return ReferenceRow(1_797_415_000.0 + i / 10 + 1e-7 * i, 1000 + i,
                        1_797_414_998_000 + 100 * i,
                        (19_876.125 + i / 3, -1_234.5e-3 * i - 0.1, 46_001.0 + i / 7),
                        21.5 + i / 11)


def status(at: float, frames: int, offset: float | None = 1.9871) -> ReferenceStatusRow:
    return ReferenceStatusRow(at, offset, None if offset is None else 0.0042, frames,
                              checksum_errors=2, garbage_bytes=17, malformed=1,
                              out_of_range=0, lost_frames=3, reconnects=1)


def test_frames_come_back_in_arrival_order_with_every_value(store: Store):
    sid, other = record(store), record(store, unit="SN-2")
    first, second = [frame(i) for i in range(5)], [frame(i) for i in range(5, 12)]
    store.add_reference_samples(sid, first)
    store.add_reference_samples(other, [frame(100)])  # another session's, in between
    store.add_reference_samples(sid, second)
    store.add_reference_samples(sid, [])  # an empty batch adds nothing
    got = store.reference_samples(sid)
    assert got == first + second  # == on floats: stored exactly (float64 both ends)
    assert all(type(v) is float for r in got for v in (r.host_time, *r.field_nt, r.temp_c))
    assert store.reference_samples(other) == [frame(100)]
    assert store.raw_data(sid).reference == first + second


def test_frames_that_arrive_out_of_seq_order_keep_their_arrival_order(store: Store):
    # a restarted reference counts its seq from 0 again: arrival order, never seq order
    sid = record(store)
    rows = [frame(7), frame(3), frame(0)]
    store.add_reference_samples(sid, rows)
    assert [r.seq for r in store.reference_samples(sid)] == [1007, 1003, 1000]


def test_status_rows_round_trip_in_order(store: Store):
    sid = record(store)
    rows = [status(1_797_415_001.0, 0, offset=None), status(1_797_415_011.0, 100),
            status(1_797_415_021.0, 200)]
    for r in rows:
        store.add_reference_status(sid, r)
    assert store.reference_status(sid) == rows
    assert store.reference_status(record(store, unit="SN-3")) == []


def test_a_session_without_a_reference_has_no_frames(store: Store):
    sid = record(store)
    assert store.reference_samples(sid) == [] == store.raw_data(sid).reference
    assert store.reference_status(sid) == []


BAD_FRAMES = {
    "host_time": ReferenceRow(math.nan, 1, 1_797_414_998_000, (1.0, 2.0, 3.0), 20.0),
    "fy": ReferenceRow(1_797_415_000.0, 1, 1_797_414_998_000, (1.0, math.inf, 3.0), 20.0),
    "fz": ReferenceRow(1_797_415_000.0, 1, 1_797_414_998_000, (1.0, 2.0, -math.inf), 20.0),
    "temp_c": ReferenceRow(1_797_415_000.0, 1, 1_797_414_998_000, (1.0, 2.0, 3.0), math.nan),
    "seq": ReferenceRow(1_797_415_000.0, -1, 1_797_414_998_000, (1.0, 2.0, 3.0), 20.0),
    "utc_ms": ReferenceRow(1_797_415_000.0, 1, 2**64, (1.0, 2.0, 3.0), 20.0),  # > 64 bits
}


@pytest.mark.parametrize("field", sorted(BAD_FRAMES))
def test_a_batch_with_a_non_finite_number_is_refused_whole(store: Store, field: str):
    sid = record(store)
    store.add_reference_samples(sid, [frame(0)])
    with pytest.raises(StoreError) as err:
        store.add_reference_samples(sid, [frame(1), frame(2), BAD_FRAMES[field]])
    msg = str(err.value)
    assert "\n" not in msg and "reference frame 2 of the batch" in msg and field in msg
    assert store.reference_samples(sid) == [frame(0)]  # nothing of the batch


@pytest.mark.parametrize("bad", [
    {"at": math.inf}, {"offset_s": math.nan}, {"median_latency_s": -0.5},
    {"lost_frames": -1}, {"frames": 2.5},
])
def test_a_status_row_with_a_bad_number_is_refused(store: Store, bad: dict[str, float]):
    sid = record(store)
    row = status(1_797_415_001.0, 10)
    with pytest.raises(StoreError, match=f"{next(iter(bad))} = "):
        store.add_reference_status(sid, dataclasses.replace(row, **bad))
    assert store.reference_status(sid) == []


def test_frames_of_a_session_that_does_not_exist_are_refused(store: Store):
    with pytest.raises(StoreError):
        store.add_reference_samples(999, [frame(0)])
    assert store.session_ids() == []


# -- what the database itself enforces, reached past the store (raw SQL)
def _raw_sqlite(store: SessionStore, sql: str) -> None:
    db = sqlite3.connect(store.path)
    try:
        db.execute(sql)
        db.commit()
    finally:
        db.close()


def _raw_pg(url: str, sql: str) -> None:
    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute(sql)


def _raw(store: Store, url: str, sql: str) -> None:
    if isinstance(store, SessionStore):
        _raw_sqlite(store, sql)
    else:
        assert isinstance(store, PostgresStore)
        _raw_pg(url, sql)


RAW_ERRORS = (sqlite3.DatabaseError, psycopg.Error)


@pytest.mark.parametrize("sql", [
    "UPDATE reference_samples SET fx = fx + 1",
    "DELETE FROM reference_samples",
    "UPDATE reference_status SET lost_frames = 0",
    "DELETE FROM reference_status",
])
def test_the_database_refuses_to_change_or_delete_reference_rows(store: Store, store_url: str,
                                                                 sql: str):
    sid = record(store)
    store.add_reference_samples(sid, [frame(0), frame(1)])
    store.add_reference_status(sid, status(1_797_415_001.0, 2))
    with pytest.raises(RAW_ERRORS, match="append-only"):
        _raw(store, store_url, sql)
    assert store.reference_samples(sid) == [frame(0), frame(1)]
    assert store.reference_status(sid) == [status(1_797_415_001.0, 2)]


@pytest.mark.parametrize("values", [
    "1797415000.0, 1, 1797414998000, 1e999, 0.0, 0.0, 20.0",      # fx infinite
    "1797415000.0, 1, 1797414998000, 0.0, 0.0, 0.0, -1e999",      # temp infinite
    "1797415000.0, -4, 1797414998000, 0.0, 0.0, 0.0, 20.0",       # seq negative
    "1797415000.0, 1, 1797414998000, 0.0, 2e7, 0.0, 20.0",        # 20 mT: no magnetometer
])
def test_the_database_refuses_a_frame_out_of_range_written_past_the_store(
        store: Store, store_url: str, values: str):
    sid = record(store)
    if isinstance(store, PostgresStore):  # PostgreSQL's float8 spells them out
        values = values.replace("-1e999", "'-Infinity'").replace("1e999", "'Infinity'")
    with pytest.raises(RAW_ERRORS, match="(?i)check"):
        _raw(store, store_url, "INSERT INTO reference_samples (session_id, host_time, seq, "
             f"utc_ms, fx, fy, fz, temp_c) VALUES ({sid}, {values})")
    assert store.reference_samples(sid) == []


def test_postgres_refuses_nan_written_past_the_store(pg_url: str):
    with PostgresStore(pg_url) as store:
        sid = record(store)
        with pytest.raises(psycopg.errors.CheckViolation):
            _raw_pg(pg_url, "INSERT INTO reference_status (session_id, at, offset_s, "
                    "median_latency_s, frames, checksum_errors, garbage_bytes, malformed, "
                    f"out_of_range, lost_frames, reconnects) VALUES ({sid}, 1797415000.0, "
                    "'NaN', 0.0, 0, 0, 0, 0, 0, 0, 0)")
        assert store.reference_status(sid) == []
