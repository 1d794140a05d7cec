"""Reanalysis at lab scale: `magbench reanalyze --all` over many stored sessions, with 1 and
with 2 processes (`--jobs`), on an SQLite file and on PostgreSQL (a throwaway local cluster
with PostgreSQL's durable defaults, tests/pg_cluster.py, over loopback TCP).

The sessions are synthesised through the Store API the way the engine records them
(tests/bulk_sessions.py: 12 fit + 4 held-out attitudes of the synthetic probe, 5 settle and
25 acquisition readings each, one add_readings per attitude, as quick-12 records), not by
running the simulators. Each pass is the CLI in a subprocess, timed from start to exit (so
its start-up and the pool's start-up are counted), and adds one revision to every session.
One run prints, for each backend, every number of jobs side by side: sessions per second,
its ratio to the first number of jobs's, the cores the pass kept busy (CPU seconds of the
CLI and its pool per second, and PostgreSQL's server processes' apart: on a loaded machine
the rate alone hides whether the second core was used) and the load average before and
after it. Timing is printed, never asserted.

On a shared machine a pass may not finish: with `--budget S` a pass still running after S
seconds is interrupted (SIGINT, as Ctrl-C: the CLI stops at a session boundary, every
session it printed is stored) and its rate is the sessions it printed over the time it ran,
reported as "N of M sessions" (a pass that printed none in its budget has no ratio), with
the time it took to stop after the interrupt apart.
PostgreSQL is filled by `--fill-procs` processes at once (each call waits on the server;
the SQLite file has one writer, so it is filled by one).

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
from dataclasses import dataclass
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


def _server_cpu(pg_dir: Path | None) -> float:
    """CPU seconds of a PostgreSQL server and of its connections' processes that have
    ended (the postmaster's own and reaped children's times, /proc/PID/stat): a pass's
    share is the difference around it, once its connections are closed."""
    if pg_dir is None:
        return 0.0
    try:
        pid = int((pg_dir / "data" / "postmaster.pid").read_text().split()[0])
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, ValueError, IndexError):
        return math.nan
    # after the ")" of the command name: state is field 3, utime..cstime fields 14..17
    return sum(int(x) for x in fields[11:15]) / os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class Pass:
    """One timed `reanalyze --all` pass."""

    jobs: int
    done: int  # sessions it printed (all of them unless the budget interrupted it)
    n: int
    wall_s: float  # until it exited, or until the budget's interrupt
    stop_s: float  # from the interrupt to its exit (the refits under way finishing)
    cores: float  # CPU seconds of the CLI and its pool per second of the pass
    server_cores: float  # the database server's, PostgreSQL only (0 for SQLite)
    load: tuple[float, float]  # 1-minute load average before, after

    @property
    def rate(self) -> float:
        """Sessions per second (0 when the pass printed none in its budget)."""
        return self.done / self.wall_s if self.wall_s > 0 else 0.0


def reanalyze(db: str, jobs: int, n: int, budget: float | None,
              pg_dir: Path | None = None) -> Pass:
    """One `magbench reanalyze --all --jobs N` pass: sessions refitted (all `n`, or those
    done when `budget` seconds ran out), how long it took, and the cores it kept busy
    (CPU seconds of the CLI and its pool per second: on a loaded machine the rate alone
    hides whether the second core was used)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryFile("w+") as out:
        c0, s0, t0 = _cpu(), _server_cpu(pg_dir), time.perf_counter()
        p = subprocess.Popen([sys.executable, "-m", "app.cli", "reanalyze", "--all", "--jobs",
                              str(jobs), "--db", db], cwd=ROOT, env=env, stdout=out,
                             stderr=subprocess.PIPE, text=True,
                             preexec_fn=_hear_sigint)
        interrupted = False
        try:
            _, err = p.communicate(timeout=budget)
            ran = time.perf_counter() - t0
        except subprocess.TimeoutExpired:
            ran = time.perf_counter() - t0  # what it printed, it printed by now
            p.send_signal(signal.SIGINT)  # the CLI's Ctrl-C: its pool shuts down cleanly
            _, err = p.communicate()
            interrupted = True
        dt = time.perf_counter() - t0
        cpu, server = _cpu() - c0, _server_cpu(pg_dir) - s0
        out.seek(0)
        done = sum(line.startswith("session ") for line in out)
    # 130: the CLI heard the Ctrl-C; -SIGINT: it came before Python's handler was set
    stopped = interrupted and p.returncode in (130, -signal.SIGINT)
    if p.returncode not in (0, 1) and not stopped:
        raise SystemExit(f"reanalyze --jobs {jobs} failed: {err.strip()}")
    if not stopped and done != n:
        raise SystemExit(f"reanalyze --jobs {jobs} refitted {done} of {n} sessions "
                         f"(exit code {p.returncode}: {err.strip()})")
    return Pass(jobs, done, n, ran, dt - ran, cpu / dt, server / dt,
                (load0, os.getloadavg()[0]))


def _hear_sigint() -> None:
    """In the CLI's process before it starts: SIGINT back to its default (a shell without
    job control starts a background command with SIGINT ignored, and Python then installs
    no KeyboardInterrupt), so the budget's interrupt is heard."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


def describe(p: Pass, base: Pass | None) -> str:
    """A pass in one cell: its rate, how far it got, the cores it used, the ratio of its
    rate to `base`'s (none when `base` printed no session: nothing to compare with)."""
    ratio = ("" if base is None or base is p else
             f" = {p.rate / base.rate:.2f}x jobs {base.jobs}" if base.rate > 0 else
             f" (jobs {base.jobs} refitted none: no ratio)")
    server = f" + server {p.server_cores:.2f}" if p.server_cores else ""
    stop = f", stopped in {p.stop_s:.0f} s" if p.stop_s else ""
    return (f"{p.rate:6.2f} sessions/s{ratio} ({p.done} of {p.n} in {p.wall_s:.0f} s{stop}; "
            f"{p.cores:.2f} cores busy{server}; load {p.load[0]:.1f} -> {p.load[1]:.1f})")


def run_backend(name: str, db: str, n: int, jobs: list[int], budget: float | None,
                fill_procs: int, pg_dir: Path | None = None) -> list[Pass]:
    """Fill a store and time a pass for each number of jobs, one after the other."""
    load = _load()
    print(f"{name}: synthesised {n} sessions in {fill(db, n, fill_procs):.1f} s "
          f"({load} -> {_load()})", flush=True)
    passes: list[Pass] = []
    for j in jobs:
        passes.append(reanalyze(db, j, n, budget, pg_dir))
        print(f"  {name} --jobs {j}: {describe(passes[-1], passes[0])}", flush=True)
    return passes


def table(results: dict[str, list[Pass]]) -> str:
    """Every backend's passes side by side, one line a pass."""
    head = (f"{'':<10} {'jobs':>4} {'sessions/s':>10} {'vs first':>8} {'refitted':>11} "
            f"{'wall s':>6} {'cores busy':>10} {'server':>6}  load before -> after")
    lines = ["", "reanalyze --all side by side (cores busy: CPU seconds of the CLI and its "
             "pool per second; server: the database server's)", head]
    for name, passes in results.items():
        base = passes[0]
        for p in passes:
            ratio = f"{p.rate / base.rate:7.2f}x" if base.rate > 0 else f"{'n/a':>8}"
            server = f"{p.server_cores:6.2f}" if p.server_cores else f"{'-':>6}"
            lines.append(f"{name:<10} {p.jobs:>4} {p.rate:>10.2f} {ratio} "
                         f"{f'{p.done}/{p.n}':>11} {p.wall_s:>6.0f} {p.cores:>10.2f} {server}"
                         f"  {p.load[0]:.1f} -> {p.load[1]:.1f}")
    return "\n".join(lines)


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
    results: dict[str, list[Pass]] = {}
    if "sqlite" in backends:
        d = Path(tempfile.mkdtemp(prefix="magbench-bench-"))
        try:
            results["SQLite"] = run_backend("SQLite", str(d / "lab.sqlite"), a.sessions, jobs,
                                            a.budget, 1)
        finally:
            shutil.rmtree(d, ignore_errors=True)
    if "postgres" in backends:
        pg = Path(tempfile.mkdtemp(prefix="magbench-bench-pg-"))  # reachable by postgres
        try:
            url = pg_cluster.start(pg, durable=True)
        except pg_cluster.ClusterUnavailable as exc:
            print(f"PostgreSQL  skipped: {exc}")
            url = None
        if url is not None:
            try:
                results["PostgreSQL"] = run_backend("PostgreSQL", url, a.sessions, jobs,
                                                    a.budget, a.fill_procs, pg)
            finally:
                pg_cluster.stop(pg)
                shutil.rmtree(pg, ignore_errors=True)
    print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
