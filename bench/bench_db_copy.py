"""`magbench db copy` of a bench's store onto PostgreSQL (a throwaway local cluster with
PostgreSQL's durable defaults, tests/pg_cluster.py): SESSIONS small sessions of 14
attitudes of READINGS readings each, with a fit and events, written through the store
API; then the copy through the CLI and a second copy (which adds nothing). Prints the
wall time of each and the sessions per second; timing is printed, never asserted.

Usage: python bench/bench_db_copy.py [sessions, default 100] [readings, default 50]
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from procedures.store import ReadingRow, SessionStore  # noqa: E402
from tests import pg_cluster  # noqa: E402

ATTITUDES = 14


def fill(store: SessionStore, sessions: int, readings: int) -> int:
    """Write `sessions` complete sessions; the number of readings written."""
    plan = [(f"A{i}", "fit", 30.0 * i, 45.0, 10.0 * i) for i in range(ATTITUDES)]
    n = 0
    for s in range(sessions):
        sid = store.create_session(
            operator="bench", unit_serial=f"SN-{s}", probe_model="M", probe_serial=f"SN-{s}",
            probe_firmware="1", bench_id="B", bench={}, procedure_name="p",
            procedure_text="[procedure]\nname='p'\n", plan=plan)
        store.add_event(sid, "start", {})
        for idx in range(ATTITUDES):
            att = store.start_attempt(sid, idx)
            ids = store.add_readings(att, [
                ("acquire", ReadingRow(1.7e9 + s * 1e3 + idx + i * 0.01, i, 10 * i,
                                       (21000.0 + i, -3.0 * idx, 44000.0), (0.1, -9.8, 0.5),
                                       23.0)) for i in range(readings)])
            store.finish_attempt(att, plan[idx][2:], {"spread": 0.1}, ids[0], ids[-1])
            n += len(ids)
        store.add_event(sid, "complete", {})
        store.add_fit(sid, {}, "{}", None, True, {})
    return n


def copy(src: Path, url: str) -> tuple[float, str]:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "app.cli", "db", "copy", str(src), "--to", url],
                       cwd=ROOT, capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    dt = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"db copy failed: {r.stderr.strip()}")
    return dt, r.stdout.strip().splitlines()[-1]


def main() -> int:
    sessions = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    readings = int(sys.argv[2]) if len(sys.argv) > 2 else 50
    d = Path(tempfile.mkdtemp(prefix="magbench-bench-"))
    pg = Path(tempfile.mkdtemp(prefix="magbench-bench-pg-"))  # reachable by postgres
    try:
        src = d / "bench.sqlite"
        store = SessionStore(src)
        n = fill(store, sessions, readings)
        store.close()
        print(f"{sessions} sessions, {ATTITUDES} attitudes x {readings} readings "
              f"({n} readings, {src.stat().st_size / 1e6:.1f} MB of SQLite)")
        try:
            url = pg_cluster.start(pg, durable=True)
        except pg_cluster.ClusterUnavailable as exc:
            print(f"PostgreSQL skipped: {exc}")
            return 0
        try:
            dt, line = copy(src, url)
            print(f"first copy   {dt:6.1f} s  {sessions / dt:6.1f} sessions/s  ({line})")
            dt, line = copy(src, url)
            print(f"second copy  {dt:6.1f} s  ({line})")
        finally:
            pg_cluster.stop(pg)
    finally:
        shutil.rmtree(d, ignore_errors=True)
        shutil.rmtree(pg, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
