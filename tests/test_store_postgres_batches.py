"""A batch of readings on PostgreSQL: all-or-nothing, and its ids those of its rows in
order (the raw digest lists readings by id, and an attempt's acquisition is an id range),
even with other benches inserting into the same table at the same moment."""

from __future__ import annotations

import threading

import psycopg
import pytest

from procedures.errors import StoreError
from procedures.store import ReadingRow
from procedures.store.postgres import PostgresStore


def _session(store: PostgresStore, serial: str) -> tuple[int, int]:
    sid = store.create_session(
        operator="t", unit_serial=serial, probe_model="MB-3", probe_serial=serial,
        probe_firmware="1", bench_id="B1", bench={}, procedure_name="p",
        procedure_text="p", plan=[("a0", "fit", 0.0, 90.0, 0.0)])
    return sid, store.start_attempt(sid, 0)


def _rows(first_seq: int, n: int, hostile_at: int | None = None) -> list[tuple[str, ReadingRow]]:
    return [("acquire", ReadingRow(1000.0 + k / 1000, k, k, (21000.0 + k, -3.0, 44000.0),
                                   (0.1, -9.8, 0.5), 5000.0 if k == hostile_at else 23.0))
            for k in range(first_seq, first_seq + n)]


def test_a_batch_refused_mid_way_stores_none_of_its_readings(pg_url):
    with psycopg.connect(pg_url, autocommit=True) as conn, PostgresStore(pg_url) as store:
        sid, att = _session(store, "SN-1")
        kept = store.add_readings(att, _rows(0, 5))
        # A constraint of the lab's own refusing a hostile temperature: the 4th of 8.
        conn.execute("ALTER TABLE readings ADD CONSTRAINT lab_temp CHECK (temp_c < 1000)")
        with pytest.raises(StoreError) as err:
            store.add_readings(att, _rows(5, 8, hostile_at=8))
        assert "lab_temp" in str(err.value) and "\n" not in str(err.value)
        assert [r[0] for r in conn.execute(
            "SELECT seq FROM readings WHERE attempt_id = %s ORDER BY id", (att,))] == \
            list(range(5))  # the first batch whole, nothing of the refused one
        # the store goes on recording after the refusal
        more = store.add_readings(att, _rows(13, 3))
        assert kept == sorted(kept) and more[0] > kept[-1]
        assert store.count_readings(sid) == 8


def test_ids_follow_the_rows_of_each_batch_with_benches_inserting_at_once(pg_url):
    PostgresStore(pg_url).close()
    got: dict[int, list[tuple[list[int], list[int]]]] = {}
    faults: list[BaseException] = []

    def bench(n: int) -> None:
        try:
            with PostgresStore(pg_url) as store:
                _, att = _session(store, f"SN-{n}")
                got[att] = []
                for b in range(40):
                    rows = _rows(b * 50, 50)
                    got[att].append((store.add_readings(att, rows), [r.seq for _, r in rows]))
        except BaseException as exc:  # pragma: no cover - shown by the assertion below
            faults.append(exc)

    threads = [threading.Thread(target=bench, args=(n,)) for n in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not faults
    with psycopg.connect(pg_url) as conn:
        stored = {int(i): (int(a), int(s)) for i, a, s in conn.execute(
            "SELECT id, attempt_id, seq FROM readings")}
    assert len(stored) == 3 * 40 * 50
    for att, batches in got.items():
        ids = [i for b, _ in batches for i in b]
        assert ids == sorted(ids) and len(set(ids)) == len(ids)  # ascending in row order
        for b_ids, seqs in batches:
            assert [stored[i] for i in b_ids] == [(att, s) for s in seqs]
