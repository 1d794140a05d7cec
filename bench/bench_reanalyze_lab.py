"""Reanalysis at lab scale: `magbench reanalyze --all` over many stored sessions, with 1 and
with 2 processes (`--jobs`), on an SQLite file and on PostgreSQL (a throwaway local cluster
with PostgreSQL's durable defaults, tests/pg_cluster.py, over loopback TCP).

The sessions are synthesised through the Store API the way the engine records them
(tests/bulk_sessions.py: 12 fit + 4 held-out attitudes of the synthetic probe, 5 settle and
25 acquisition readings each, one add_readings per attitude, as quick-12 records), not by
running the simulators. Each pass is the CLI in a subprocess, timed from start to exit (so
its start-up and the pool's start-up are counted), and adds one revision to every session.
Prints sessions per second for each backend and number of jobs. Timing is printed, never
asserted.

Usage: python bench/bench_reanalyze_lab.py [--sessions 2000] [--jobs 1,2]
                                           [--backends sqlite,postgres]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from procedures.store.select import open_store  # noqa: E402
from tests import pg_cluster  # noqa: E402
from tests.bulk_sessions import synthesise  # noqa: E402

UNITS = 50  # sessions spread over this many probe serials


def fill(db: str, n: int) -> float:
    """Synthesise `n` complete sessions (no fit yet); seconds taken."""
    t0 = time.perf_counter()
    store = open_store(db)
    try:
        for i in range(n):
            synthesise(store, seed=i, serial=f"SN-{i % UNITS:04d}", n_fit=12, n_verify=4,
                       per_attitude=25, settle=5, fit=False)
    finally:
        store.close()
    return time.perf_counter() - t0


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def reanalyze(db: str, jobs: int, n: int) -> tuple[float, float]:
    """One `magbench reanalyze --all --jobs N` pass: sessions per second, and the cores it
    kept busy (CPU seconds of the CLI and its pool per second: on a loaded machine the
    rate alone hides whether the second core was used)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    c0, t0 = _cpu(), time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "app.cli", "reanalyze", "--all", "--jobs",
                        str(jobs), "--db", db], cwd=ROOT, env=env, capture_output=True,
                       text=True)
    dt, cpu = time.perf_counter() - t0, _cpu() - c0
    if r.returncode not in (0, 1):
        raise SystemExit(f"reanalyze --jobs {jobs} failed: {r.stderr.strip()}")
    done = sum(line.startswith("session ") for line in r.stdout.splitlines())
    if done != n:
        raise SystemExit(f"reanalyze --jobs {jobs} refitted {done} of {n} sessions")
    return n / dt, cpu / dt


def run_backend(name: str, db: str, n: int, jobs: list[int]) -> None:
    print(f"{name}: synthesised {n} sessions in {fill(db, n):.1f} s", flush=True)
    base = None
    for j in jobs:
        rate, cores = reanalyze(db, j, n)
        base = base or rate
        print(f"{name:<11} reanalyze --all --jobs {j}: {rate:7.2f} sessions/s "
              f"({rate / base:.2f}x jobs {jobs[0]}), {cores:.2f} cores busy", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=2000)
    ap.add_argument("--jobs", default="1,2")
    ap.add_argument("--backends", default="sqlite,postgres")
    a = ap.parse_args()
    jobs = [int(x) for x in a.jobs.split(",")]
    backends = a.backends.split(",")
    print(f"{a.sessions} sessions of 16 attitudes x 30 readings; {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}")
    if "sqlite" in backends:
        d = Path(tempfile.mkdtemp(prefix="magbench-bench-"))
        try:
            run_backend("SQLite", str(d / "lab.sqlite"), a.sessions, jobs)
        finally:
            shutil.rmtree(d, ignore_errors=True)
    if "postgres" in backends:
        pg = Path(tempfile.mkdtemp(prefix="magbench-bench-pg-"))  # reachable by postgres
        try:
            url = pg_cluster.start(pg, durable=True)
        except pg_cluster.ClusterUnavailable as exc:
            print(f"PostgreSQL  skipped: {exc}")
            return 0
        try:
            run_backend("PostgreSQL", url, a.sessions, jobs)
        finally:
            pg_cluster.stop(pg)
            shutil.rmtree(pg, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
