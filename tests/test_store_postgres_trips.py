"""What a PostgreSQL store's recording calls cost in waits for the server: each write a
recorder makes while a probe streams is one statement on the autocommit connection (its
own transaction, so all-or-nothing), one round trip, not BEGIN, statement, COMMIT. Counted
from libpq's protocol trace (each ReadyForQuery is one wait for the server); the rows are
checked from another connection, so a call that returned is committed."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import psycopg

from procedures.store.postgres import PostgresStore


def _trips(store: PostgresStore, trace: Path, call: Callable[[], object]) -> int:
    """ReadyForQuery messages (server round trips) while `call()` runs on `store`."""
    conn = store._db  # the store's one connection
    with open(trace, "w") as f:
        conn.pgconn.trace(f.fileno())
        try:
            call()
        finally:
            conn.pgconn.untrace()  # flushes the trace
    return sum("\tB\t" in line and "\tReadyForQuery" in line
               for line in trace.read_text(errors="replace").splitlines())


def test_an_event_is_one_round_trip_and_committed_when_it_returns(pg_url, tmp_path):
    with PostgresStore(pg_url) as store:
        sid = store.create_session(
            operator="op", unit_serial="SN-1", probe_model="MB-3", probe_serial="SN-1",
            probe_firmware="1", bench_id="B1", bench={}, procedure_name="p",
            procedure_text="p", plan=[("a0", "fit", 0.0, 90.0, 0.0)])
        store.add_event(sid, "start", {})  # the first call may prepare its statement
        ids: list[int] = []
        n = _trips(store, tmp_path / "trace.txt", lambda: ids.extend(
            store.add_event(sid, "pause", {"why": f"operator {k}"}) for k in range(3)))
        assert n == 3, f"{n} round trips for 3 events"
        with psycopg.connect(pg_url) as other:
            rows = other.execute("SELECT kind, data_json FROM events WHERE id = ANY(%s) "
                                 "ORDER BY id", (ids,)).fetchall()
        assert [(k, json.loads(d)) for k, d in rows] == [
            ("pause", {"why": f"operator {k}"}) for k in range(3)]
