"""Four benches recording at once into one store: PostgreSQL, then one SQLite file.

Each bench is a process of its own recording one session the way the engine's recorder
does through the Store API: a probe producing 1000 readings/s (host-timed), drained every
10 ms into one `add_readings` commit, an attempt per attitude (start_attempt, readings,
finish_attempt) every 5 s. A bench stops as the engine would at its first store fault.
Afterwards every session is read back through a new connection: readings lost (produced
but not stored), and the raw-data digest recomputed from what the bench sent (its own
readings with the stored identity, plan and attempts) against the store's.

Printed per backend: readings produced/stored/lost, digests correct, commit latency
p50/p99/max of one add_readings, readings committed later than 50 ms after they arrived
(the store's contract), and the faults (where SQLite stops serving: locked, late). The
PostgreSQL cluster is a throwaway local one with PostgreSQL's durable defaults (fsync on,
tests/pg_cluster.py); SQLite is WAL with synchronous=NORMAL. Timing is printed, never
asserted.

Usage: python bench/bench_lab_concurrency.py [--seconds 60] [--benches 4] [--rate 1000]
                                             [--backends postgres,sqlite]
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from procedures.store import ReadingRow, digest  # noqa: E402
from procedures.store.rows import RawData, StoredReading  # noqa: E402
from procedures.store.select import open_store  # noqa: E402
from tests import pg_cluster  # noqa: E402

DRAIN_S = 0.010  # the recorder's drain period
ATTITUDE_S = 5.0  # one attempt per attitude this long
LATE_S = 0.050  # readings committed within 50 ms of arrival (issue 11)


@dataclass
class BenchResult:
    bench: int
    session_id: int
    produced: int
    stored: int
    commits: list[float] = field(default_factory=list)  # seconds per add_readings
    delays: list[float] = field(default_factory=list)  # arrival of a batch's first -> commit
    fault: str = ""
    digest: str = ""  # computed from what this bench sent


def record(db: str, bench: int, seconds: float, rate: float) -> BenchResult:
    """One bench's session, recorded in this process (see the module's docstring)."""
    store = open_store(db)
    n_att = int(math.ceil(seconds / ATTITUDE_S))
    sid = store.create_session(
        operator="bench", unit_serial=f"SN-{bench}", probe_model="MB-3",
        probe_serial=f"SN-{bench}", probe_firmware="1", bench_id=f"B{bench}", bench={},
        procedure_name="concurrency", procedure_text="concurrency",
        plan=[(f"a{i}", "fit", float(i * 30 % 360), 90.0, 0.0) for i in range(n_att)])
    out = BenchResult(bench, sid, 0, 0)
    sent: list[StoredReading] = []
    t0 = time.time()
    produced = 0  # readings the probe has produced so far (at `rate`, host-timed)
    seq = 0
    try:
        for idx in range(n_att):
            att = store.start_attempt(sid, idx)
            first = None
            end = min(t0 + seconds, t0 + (idx + 1) * ATTITUDE_S)
            while True:
                now = time.time()
                due = min(int((min(now, end) - t0) * rate), int(seconds * rate))
                if due > produced:
                    rows = [("acquire", ReadingRow(t0 + k / rate, k, int(k * 1000 / rate),
                                                   (21000.0 + k % 97, -3.0, 44000.0),
                                                   (0.1, -9.8, 0.5), 23.0))
                            for k in range(produced, due)]
                    c = time.perf_counter()
                    ids = store.add_readings(att, rows)
                    done = time.perf_counter()
                    out.commits.append(done - c)
                    out.delays.append(time.time() - rows[0][1].host_time)
                    sent.extend(StoredReading(i, att, p, r)
                                for i, (p, r) in zip(ids, rows, strict=True))
                    first = ids[0] if first is None else first
                    produced, seq = due, seq + len(rows)
                if now >= end:
                    break
                time.sleep(max(0.0, DRAIN_S - (time.time() - now)))
            if first is not None:
                store.finish_attempt(att, (float(idx * 30 % 360), 90.0, 0.0), {}, first,
                                     sent[-1].id)
    except Exception as exc:  # the engine stops at its first store fault
        out.fault = f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
    out.produced = int(round(min(time.time() - t0, seconds) * rate)) if out.fault \
        else produced
    out.stored = len(sent)
    try:
        raw = store.raw_data(sid)
        out.digest = digest.raw_digest(RawData(raw.session, raw.plan, raw.attempts, sent,
                                               raw.plateaus))
    except Exception as exc:
        out.fault = out.fault or f"{type(exc).__name__}: {exc}"
    store.close()
    return out


def _q(values: list[float], p: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(p * len(s)))] * 1e3 if s else float("nan")


def run(name: str, db: str, benches: int, seconds: float, rate: float) -> None:
    open_store(db).close()  # the schema made once, before the benches start
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(benches) as pool:
        results = pool.starmap(record, [(db, b, seconds, rate) for b in range(benches)])
    store = open_store(db, create=False)  # a new connection reads everything back
    try:
        produced = sum(r.produced for r in results)
        stored = sum(store.count_readings(r.session_id) for r in results)
        sent = sum(r.stored for r in results)
        good = sum(store.raw_digest(r.session_id) == r.digest for r in results)
    finally:
        store.close()
    commits = [c for r in results for c in r.commits]
    delays = [d for r in results for d in r.delays]
    late = sum(d > LATE_S for d in delays)
    print(f"{name}: {benches} benches x {rate:g} readings/s x {seconds:g} s")
    print(f"  readings produced {produced}, stored {stored} (sent and acknowledged {sent}), "
          f"lost {produced - stored}")
    print(f"  digests recomputed from what each bench sent: {good}/{benches} correct")
    print(f"  commit latency p50 {_q(commits, 0.5):.2f} ms  p99 {_q(commits, 0.99):.2f} ms  "
          f"max {_q(commits, 1.0):.2f} ms over {len(commits)} commits")
    print(f"  arrival to commit p50 {_q(delays, 0.5):.2f} ms  p99 {_q(delays, 0.99):.2f} ms; "
          f"{late} of {len(delays)} batches later than {LATE_S * 1e3:.0f} ms")
    for r in results:
        if r.fault:
            print(f"  bench {r.bench} stopped: {r.fault}")
    print(flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--benches", type=int, default=4)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--backends", default="postgres,sqlite")
    a = ap.parse_args()
    for backend in a.backends.split(","):
        if backend == "sqlite":
            d = Path(tempfile.mkdtemp(prefix="magbench-bench-"))
            try:
                run("SQLite (one file)", str(d / "lab.sqlite"), a.benches, a.seconds, a.rate)
            finally:
                shutil.rmtree(d, ignore_errors=True)
        elif backend == "postgres":
            pg = Path(tempfile.mkdtemp(prefix="magbench-bench-pg-"))  # reachable by postgres
            try:
                url = pg_cluster.start(pg, durable=True)
            except pg_cluster.ClusterUnavailable as exc:
                print(f"PostgreSQL skipped: {exc}")
                continue
            try:
                run("PostgreSQL", url, a.benches, a.seconds, a.rate)
            finally:
                pg_cluster.stop(pg)
                shutil.rmtree(pg, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
