"""Reanalysis at lab scale: `magbench reanalyze --all` over many stored sessions, with 1 and
with 2 processes (`--jobs`), on an SQLite file and on PostgreSQL (a throwaway local cluster
with PostgreSQL's durable defaults, tests/pg_cluster.py, over loopback TCP).

The sessions are synthesised through the Store API the way the engine records them
(tests/bulk_sessions.py: 12 fit + 4 held-out attitudes of the synthetic probe, 5 settle and
25 acquisition readings each, one add_readings per attitude, as quick-12 records), not by
running the simulators. Each pass is the CLI in a subprocess, timed from start to exit (so
its start-up and the pool's start-up are counted), and adds one revision to every session.
Prints sessions per second for each backend and number of jobs, side by side with the
first number of jobs's rate (the ratio), and the load average around each pass. Timing is
printed, never asserted.

On a shared machine a pass may not finish: with `--budget S` a pass still running after S
seconds is interrupted (SIGINT, as Ctrl-C: the CLI stops at a session boundary, every
session it printed is stored) and its rate is the sessions it printed over the time it ran,
reported as "N of M sessions". PostgreSQL is filled by `--fill-procs` processes at once
(each call waits on the server; the SQLite file has one writer, so it is filled by one).

Usage: python bench/bench_reanalyze_lab.py [--sessions 2000] [--jobs 1,2]
                                           [--backends sqlite,postgres] [--budget S]
                                           [--fill-procs 4]
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import resource
import shutil
import signal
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


def _fill_part(db: str, n: int, part: int, parts: int) -> None:
    store = open_store(db)
    try:
        for i in range(part, n, parts):
            synthesise(store, seed=i, serial=f"SN-{i % UNITS:04d}", n_fit=12, n_verify=4,
                       per_attitude=25, settle=5, fit=False)
    finally:
        store.close()


def fill(db: str, n: int, procs: int = 1) -> float:
    """Synthesise `n` complete sessions (no fit yet) in `procs` processes; seconds taken."""
    t0 = time.perf_counter()
    open_store(db).close()  # create the schema once, before the processes connect
    if procs <= 1:
        _fill_part(db, n, 0, 1)
    else:
        ctx = multiprocessing.get_context("spawn")
        ps = [ctx.Process(target=_fill_part, args=(db, n, k, procs)) for k in range(procs)]
        for p in ps:
            p.start()
        for p in ps:
            p.join()
        if any(p.exitcode != 0 for p in ps):
            raise SystemExit("filling the store failed (see the traceback above)")
    return time.perf_counter() - t0


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def reanalyze(db: str, jobs: int, n: int, budget: float | None) -> tuple[int, float, float]:
    """One `magbench reanalyze --all --jobs N` pass: sessions refitted (all `n`, or those
    done when `budget` seconds ran out), sessions per second, and the cores it kept busy
    (CPU seconds of the CLI and its pool per second: on a loaded machine the rate alone
    hides whether the second core was used)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryFile("w+") as out:
        c0, t0 = _cpu(), time.perf_counter()
        p = subprocess.Popen([sys.executable, "-m", "app.cli", "reanalyze", "--all", "--jobs",
                              str(jobs), "--db", db], cwd=ROOT, env=env, stdout=out,
                             stderr=subprocess.PIPE, text=True,
                             preexec_fn=_hear_sigint)
        try:
            _, err = p.communicate(timeout=budget)
            dt = time.perf_counter() - t0
        except subprocess.TimeoutExpired:
            dt = time.perf_counter() - t0
            p.send_signal(signal.SIGINT)  # the CLI's Ctrl-C: its pool shuts down cleanly
            _, err = p.communicate()
        cpu = _cpu() - c0
        out.seek(0)
        done = sum(line.startswith("session ") for line in out)
    if p.returncode not in (0, 1, 130):
        raise SystemExit(f"reanalyze --jobs {jobs} failed: {err.strip()}")
    if p.returncode != 130 and done != n:
        raise SystemExit(f"reanalyze --jobs {jobs} refitted {done} of {n} sessions")
    return done, done / dt, cpu / (time.perf_counter() - t0)


def _hear_sigint() -> None:
    """In the CLI's process before it starts: SIGINT back to its default (a shell without
    job control starts a background command with SIGINT ignored, and Python then installs
    no KeyboardInterrupt), so the budget's interrupt is heard."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


def run_backend(name: str, db: str, n: int, jobs: list[int], budget: float | None,
                fill_procs: int) -> None:
    load = _load()
    print(f"{name}: synthesised {n} sessions in {fill(db, n, fill_procs):.1f} s "
          f"({load} -> {_load()})", flush=True)
    base = None
    for j in jobs:
        load = _load()
        done, rate, cores = reanalyze(db, j, n, budget)
        base = base or rate
        print(f"{name:<11} reanalyze --all --jobs {j}: {rate:7.2f} sessions/s "
              f"({rate / base:.2f}x jobs {jobs[0]}) over {done} of {n} sessions, "
              f"{cores:.2f} cores busy ({load} -> {_load()})", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=2000)
    ap.add_argument("--jobs", default="1,2")
    ap.add_argument("--backends", default="sqlite,postgres")
    ap.add_argument("--budget", type=float, default=None,
                    help="seconds a pass may run before it is interrupted (default: none)")
    ap.add_argument("--fill-procs", type=int, default=4,
                    help="processes filling PostgreSQL (SQLite: always one)")
    a = ap.parse_args()
    if a.budget is not None and not (math.isfinite(a.budget) and a.budget > 0):
        ap.exit(2, f"{ap.prog}: --budget: expected seconds > 0, got {a.budget:g}\n")
    if a.fill_procs < 1:
        ap.exit(2, f"{ap.prog}: --fill-procs: expected at least 1, got {a.fill_procs}\n")
    jobs = [int(x) for x in a.jobs.split(",")]
    backends = a.backends.split(",")
    print(f"{a.sessions} sessions of 16 attitudes x 30 readings; {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}")
    if "sqlite" in backends:
        d = Path(tempfile.mkdtemp(prefix="magbench-bench-"))
        try:
            run_backend("SQLite", str(d / "lab.sqlite"), a.sessions, jobs, a.budget, 1)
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
            run_backend("PostgreSQL", url, a.sessions, jobs, a.budget, a.fill_procs)
        finally:
            pg_cluster.stop(pg)
            shutil.rmtree(pg, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
