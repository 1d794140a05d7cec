"""The lab register under contention: PROCESSES processes, each as a bench, reserving and
issuing PER numbers at once in one PostgreSQL (a throwaway local cluster with PostgreSQL's
durable defaults, tests/pg_cluster.py). Prints the wall time, the numbers per second and
the p50/p99 time of one reservation, and checks the numbers are 1..N with no gap and no
duplicate; timing is printed, never asserted.

Usage: python bench/bench_lab_register.py [processes, default 8] [per process, default 50]
"""

from __future__ import annotations

import multiprocessing
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from procedures.store.postgres import PostgresStore  # noqa: E402
from reports.lab_register import LabRegister  # noqa: E402
from reports.register import format_number  # noqa: E402
from tests import pg_cluster  # noqa: E402


def bench(url: str, worker: int, per: int, start: Any, out: Any) -> None:
    reg = LabRegister(url, "bench")
    start.wait()
    taken, waits = [], []
    for i in range(per):
        t = time.perf_counter()
        number = reg.reserve("LAB", f"uid-{worker}-{i}", 1)
        waits.append(time.perf_counter() - t)
        reg.mark_issued(number, f"{worker:032x}{i:032x}")
        taken.append(number)
    reg.close()
    out.put((taken, waits))


def main() -> int:
    processes = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    per = int(sys.argv[2]) if len(sys.argv) > 2 else 50
    pg = Path(tempfile.mkdtemp(prefix="magbench-bench-pg-"))  # reachable by postgres
    try:
        try:
            url = pg_cluster.start(pg, durable=True)
        except pg_cluster.ClusterUnavailable as exc:
            print(f"PostgreSQL skipped: {exc}")
            return 0
        try:
            PostgresStore(url).close()  # the schema, with the register's tables
            ctx = multiprocessing.get_context("spawn")
            start = ctx.Barrier(processes + 1)
            out = ctx.Queue()
            procs = [ctx.Process(target=bench, args=(url, w, per, start, out))
                     for w in range(processes)]
            for p in procs:
                p.start()
            start.wait()
            t = time.perf_counter()
            got = [out.get() for _ in procs]
            dt = time.perf_counter() - t
            for p in procs:
                p.join()
        finally:
            pg_cluster.stop(pg)
    finally:
        shutil.rmtree(pg, ignore_errors=True)
    numbers = sorted(n for taken, _ in got for n in taken)
    waits = sorted(w for _, ws in got for w in ws)
    total = processes * per
    ok = numbers == [format_number("LAB", k) for k in range(1, total + 1)]
    q = statistics.quantiles(waits, n=100)
    print(f"{processes} processes x {per} certificates: {total} numbers in {dt:.2f} s "
          f"({total / dt:.0f}/s reserved and issued), reserve p50 {q[49] * 1e3:.1f} ms, "
          f"p99 {q[98] * 1e3:.1f} ms; 1..{total} without gap or duplicate: "
          f"{'yes' if ok else 'NO'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
