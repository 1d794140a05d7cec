"""Store commit latency: the recorder's batches of readings committed into SQLite and into
PostgreSQL (a throwaway local cluster with PostgreSQL's durable defaults, fsync on,
tests/pg_cluster.py, over loopback TCP), one process each. SQLite is WAL with
synchronous=NORMAL (a commit is not flushed to disk until a checkpoint).

Prints p50/p99/max of one `add_readings` commit of BATCH readings, and readings per second
sustained, for each backend. Timing is printed, never asserted.

Usage: python bench/bench_store_backends.py [batches, default 500] [batch size, default 10]
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from procedures.store import ReadingRow, Store  # noqa: E402
from procedures.store.select import open_store  # noqa: E402
from tests import pg_cluster  # noqa: E402


def measure(store: Store, batches: int, size: int) -> tuple[list[float], float]:
    sid = store.create_session(
        operator="bench", unit_serial="SN", probe_model="M", probe_serial="SN",
        probe_firmware="1", bench_id="B", bench={}, procedure_name="p", procedure_text="p",
        plan=[("a", "fit", 0.0, 90.0, 0.0)])
    att = store.start_attempt(sid, 0)
    lat: list[float] = []
    t0 = time.perf_counter()
    for b in range(batches):
        rows = [("acquire", ReadingRow(time.time(), b * size + i, 10 * i,
                                       (21000.0 + i, -3.0, 44000.0), (0.1, -9.8, 0.5), 23.0))
                for i in range(size)]
        t = time.perf_counter()
        store.add_readings(att, rows)
        lat.append(time.perf_counter() - t)
    return lat, batches * size / (time.perf_counter() - t0)


def report(name: str, lat: list[float], rate: float) -> None:
    s = sorted(lat)
    q = lambda p: s[min(len(s) - 1, int(p * len(s)))] * 1e3  # noqa: E731
    print(f"{name:<11} commit p50 {q(0.50):6.2f} ms  p99 {q(0.99):6.2f} ms  "
          f"max {s[-1] * 1e3:6.2f} ms  {rate:8.0f} readings/s")


def main() -> int:
    batches = int(sys.argv[1]) if len(sys.argv) > 1 else 500
    size = int(sys.argv[2]) if len(sys.argv) > 2 else 10
    print(f"{batches} commits of {size} readings each")
    d = Path(tempfile.mkdtemp(prefix="magbench-bench-"))
    try:
        store = open_store(str(d / "s.sqlite"))
        report("SQLite", *measure(store, batches, size))
        store.close()
        pg = Path(tempfile.mkdtemp(prefix="magbench-bench-pg-"))  # reachable by postgres
        try:
            url = pg_cluster.start(pg, durable=True)
        except pg_cluster.ClusterUnavailable as exc:
            print(f"PostgreSQL  skipped: {exc}")
            return 0
        try:
            store = open_store(url)
            report("PostgreSQL", *measure(store, batches, size))
            store.close()
        finally:
            pg_cluster.stop(pg)
            shutil.rmtree(pg, ignore_errors=True)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
