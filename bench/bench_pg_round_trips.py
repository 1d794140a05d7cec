"""Where one PostgreSQL `add_readings` spends its time: round trips, waiting, the client.

N bench processes (1, then 4 by default) each record batches of 10 readings every 10 ms
(1000 readings/s, as bench_lab_concurrency's recorder does) into one throwaway durable
cluster (tests/pg_cluster.py). Each store's connection is traced by libpq (protocol
messages with timestamps) and logs each statement's server duration
(log_min_duration_statement = 0). Printed per run, per add_readings:

- round trips: the server's ReadyForQuery messages (each one a wait for the server);
- waiting: from the client's first message after a ReadyForQuery to the next ReadyForQuery
  (server work, the WAL flush of the commit, and waiting for a CPU on both sides);
- server: the statements' durations in the server log (execution; the WAL flush is inside
  an explicit COMMIT's duration, but an autocommit statement's implicit commit at Sync is
  not logged in any statement's duration);
- client: the call's wall time less the waiting (Python, psycopg, the lock).

Timing is printed, never asserted. Run it on two checkouts to compare two versions.

Usage: python bench/bench_pg_round_trips.py [--seconds 10] [--procs 1,4]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import re
import shutil
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from procedures.store import ReadingRow  # noqa: E402
from procedures.store.select import open_store  # noqa: E402
from tests import pg_cluster  # noqa: E402

DRAIN_S = 0.010
BATCH = 10
_TS = r"(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d+)"


def _parse_trace(path: Path) -> tuple[int, float]:
    """(ReadyForQuery count, seconds waited for them) in one libpq trace file."""
    rfq, waited, first_sent = 0, 0.0, None
    for line in path.read_text(errors="replace").splitlines():
        m = re.match(_TS + r"\t([FB])\t\d+\t(\w+)", line)
        if not m:
            continue
        t = datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S.%f").timestamp()
        if m.group(2) == "F" and first_sent is None:
            first_sent = t
        elif m.group(2) == "B" and m.group(3) == "ReadyForQuery":
            rfq += 1
            if first_sent is not None:
                waited += t - first_sent
            first_sent = None
    return rfq, waited


def record(url: str, proc: int, seconds: float, trace: str) -> tuple[int, float]:
    """One bench: returns (add_readings calls, their summed wall seconds)."""
    store = open_store(url)
    sid = store.create_session(
        operator="bench", unit_serial=f"SN-{proc}", probe_model="MB-3",
        probe_serial=f"SN-{proc}", probe_firmware="1", bench_id=f"B{proc}", bench={},
        procedure_name="rt", procedure_text="rt", plan=[("a0", "fit", 0.0, 90.0, 0.0)])
    att = store.start_attempt(sid, 0)
    db = store._db  # type: ignore[attr-defined]  # the store's one connection
    db.execute("SET log_min_duration_statement = 0")
    calls, wall, k = 0, 0.0, 0
    with open(trace, "w") as f:
        db.pgconn.trace(f.fileno())
        end = time.time() + seconds
        while time.time() < end:
            now = time.time()
            rows = [("acquire", ReadingRow(now, k + i, k + i, (21000.0, -3.0, 44000.0),
                                           (0.1, -9.8, 0.5), 23.0)) for i in range(BATCH)]
            c = time.perf_counter()
            store.add_readings(att, rows)
            wall += time.perf_counter() - c
            calls, k = calls + 1, k + BATCH
            time.sleep(max(0.0, DRAIN_S - (time.time() - now)))
        db.pgconn.untrace()
    store.close()
    return calls, wall


def _server_ms(log: Path, start: int) -> float:
    text = log.read_bytes()[start:].decode(errors="replace")
    return sum(float(x) for x in re.findall(r"duration: ([\d.]+) ms", text))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--procs", default="1,4")
    a = ap.parse_args()
    pg = Path(tempfile.mkdtemp(prefix="magbench-bench-pg-"))
    url = pg_cluster.start(pg, durable=True)
    log = pg / "server.log"
    try:
        open_store(url).close()
        for n in (int(x) for x in a.procs.split(",")):
            traces = [str(pg / f"trace-{n}-{i}.txt") for i in range(n)]
            start = log.stat().st_size
            with multiprocessing.get_context("spawn").Pool(n) as pool:
                res = pool.starmap(record, [(url, i, a.seconds, traces[i]) for i in range(n)])
            time.sleep(0.5)  # the server's log catches up
            calls = sum(c for c, _ in res)
            wall = sum(w for _, w in res)
            rfq, waited = map(sum, zip(*(_parse_trace(Path(t)) for t in traces), strict=True))
            server = _server_ms(log, start) / 1e3
            print(f"{n} process(es) x {a.seconds:g} s, {calls} add_readings of {BATCH}: "
                  f"round trips {rfq / calls:.2f}, wall {wall / calls * 1e3:.2f} ms = "
                  f"waiting {waited / calls * 1e3:.2f} ms + client "
                  f"{(wall - waited) / calls * 1e3:.2f} ms; server statements "
                  f"{server / calls * 1e3:.2f} ms (pid {os.getpid()})", flush=True)
    finally:
        pg_cluster.stop(pg)
        shutil.rmtree(pg, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
