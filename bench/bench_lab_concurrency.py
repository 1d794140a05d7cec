"""Four benches recording at once into one store: PostgreSQL, then one SQLite file.

Each bench is a process of its own recording one session the way the engine's recorder
does through the Store API: a probe producing 1000 readings/s (host-timed), drained every
10 ms into one `add_readings` commit, an attempt per attitude (start_attempt, readings,
finish_attempt) every 5 s. A bench stops as the engine would at its first store fault.
Afterwards every session is read back through a new connection: readings lost (produced
but not stored), and the raw-data digest recomputed from what the bench sent (its own
readings with the stored identity, plan and attempts) against the store's.

Two recorders (`--variants`, run in alternating pairs on the same server, each run in a new
database, so a comparison sees the same load): `engine` is the engine's own recorder
(procedures.engine._Recorder, with its wait for a first sample, or `engine:SECONDS` for
another wait) draining a queue that a probe thread fills at the rate, stamping each reading
with the time it became due; `sleep` is a loop that stores what is due, then sleeps
10 ms (what this benchmark did before: it adds up to 10 ms to every arrival-to-commit);
`overlap` (PostgreSQL only) is a prototype, not the product: the engine recorder's drain
handing each batch to one of two committer threads with connections of their own, the ids
reserved in blocks in arrival order (`record_overlap`), so a reading arriving during a
commit does not wait for it.

Printed per backend and run: readings produced/stored/lost, digests correct, commit latency
p50/p99/max of one add_readings, readings committed later than 50 ms after they arrived
(the store's contract), where a batch's first reading spent that time (the probe thread
late putting it on the queue; queued, and of that the recorder's own time rather than the
wait for the previous commit; then the commit), and the faults (where SQLite stops
serving: locked, late). The
PostgreSQL cluster is a throwaway local one with PostgreSQL's durable defaults (fsync on,
tests/pg_cluster.py); SQLite is WAL with synchronous=NORMAL. Timing is printed, never
asserted.

Usage: python bench/bench_lab_concurrency.py [--seconds 60] [--benches 4] [--rate 1000]
                                             [--backends postgres,sqlite]
                                             [--variants engine,overlap] [--pairs 1]
"""

from __future__ import annotations

import argparse
import contextlib
import math
import multiprocessing
import os
import queue
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import psycopg

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.types import Sample  # noqa: E402
from procedures.engine import _Recorder  # noqa: E402
from procedures.events import Reading  # noqa: E402
from procedures.store import ReadingRow, Store, digest  # noqa: E402
from procedures.store.rows import RawData, StoredReading  # noqa: E402
from procedures.store.select import open_store  # noqa: E402
from tests import pg_cluster  # noqa: E402

DRAIN_S = 0.010  # the `sleep` recorder's drain period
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
    # where a batch's first reading spent its arrival-to-commit: from its due time to its
    # put on the queue (the probe thread late), from there to add_readings (queued), in it
    late: list[float] = field(default_factory=list)
    queued: list[float] = field(default_factory=list)
    # of `queued`: from the later of its put and the previous commit's return to the call
    # (the recorder's own time between commits, not the wait for the previous commit)
    between: list[float] = field(default_factory=list)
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
                    c, entered = time.perf_counter(), time.time()
                    ids = store.add_readings(att, rows)
                    done = time.perf_counter()
                    out.commits.append(done - c)
                    out.delays.append(time.time() - rows[0][1].host_time)
                    out.late.append(now - rows[0][1].host_time)  # noticed due at `now`
                    out.queued.append(entered - now)
                    out.between.append(entered - now)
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


class _Timed:
    """A store whose add_readings records its commit time and the batch's arrival-to-
    commit (its first reading's host time to the commit's return)."""

    def __init__(self, store: Store, out: BenchResult, probe: _Probe) -> None:
        self._store, self._out, self._probe = store, out, probe
        self._returned = 0.0  # when the previous add_readings returned

    def add_readings(self, attempt_id: int, rows: Sequence[tuple[str, ReadingRow]]
                     ) -> list[int]:
        c, entered = time.perf_counter(), time.time()
        ids = self._store.add_readings(attempt_id, rows)
        self._out.commits.append(time.perf_counter() - c)
        first = rows[0][1]
        self._out.delays.append(time.time() - first.host_time)
        put = self._probe.put_at[first.seq]
        self._out.late.append(put - first.host_time)
        self._out.queued.append(entered - put)
        self._out.between.append(entered - max(put, self._returned))
        self._returned = time.time()
        return ids

    def __getattr__(self, name: str) -> Any:
        return getattr(self._store, name)


class _Probe:
    """A probe streaming `rate` readings/s onto `samples` from a thread of its own, each
    stamped with the time it became due (so a late thread shows as delay, as a late
    serial reader would)."""

    def __init__(self, rate: float, seconds: float) -> None:
        self.samples: queue.Queue[Sample] = queue.Queue()
        self.produced = 0
        self.put_at: list[float] = []  # when each reading (by seq) was put on the queue
        self._rate, self._seconds = rate, seconds
        self._stop = threading.Event()
        self.t0 = time.time()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        rate, n_max = self._rate, int(self._seconds * self._rate)
        while not self._stop.is_set() and self.produced < n_max:
            due = min(int((time.time() - self.t0) * rate), n_max)
            for k in range(self.produced, due):
                self.put_at.append(time.time())  # before the put: the recorder may read it
                self.samples.put(Sample(self.t0 + k / rate, k, int(k * 1000 / rate),
                                         (21000.0 + k % 97, -3.0, 44000.0), (0.1, -9.8, 0.5),
                                         23.0))
            self.produced = max(self.produced, due)
            time.sleep(0.001)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def _finish(store: Store, sid: int, atts: list[int], sent: list[StoredReading],
            out: BenchResult) -> None:
    """The end of a recorded session (the `engine` and `overlap` variants): each attempt that
    stored readings finished at its attitude over its first..last reading, then the digest
    recomputed from what the bench sent; a store fault here is the bench's fault unless it
    already had one."""
    try:
        for idx, att in enumerate(atts):
            ids = [r.id for r in sent if r.attempt_id == att]
            if ids:
                store.finish_attempt(att, (float(idx * 30 % 360), 90.0, 0.0), {}, ids[0],
                                     ids[-1])
        raw = store.raw_data(sid)
        out.stored = len(sent)
        out.digest = digest.raw_digest(RawData(raw.session, raw.plan, raw.attempts, sent,
                                               raw.plateaus))
    except Exception as exc:
        out.fault = out.fault or f"{type(exc).__name__}: {exc}"


def record_engine(db: str, bench: int, seconds: float, rate: float, wait: float | None
                  ) -> BenchResult:
    """One bench's session recorded by the engine's recorder thread (the `engine` variant):
    attempts opened every ATTITUDE_S as the engine does, finished once all is stored."""
    store = open_store(db)
    n_att = int(math.ceil(seconds / ATTITUDE_S))
    sid = store.create_session(
        operator="bench", unit_serial=f"SN-{bench}", probe_model="MB-3",
        probe_serial=f"SN-{bench}", probe_firmware="1", bench_id=f"B{bench}", bench={},
        procedure_name="concurrency", procedure_text="concurrency",
        plan=[(f"a{i}", "fit", float(i * 30 % 360), 90.0, 0.0) for i in range(n_att)])
    out = BenchResult(bench, sid, 0, 0)
    probe = _Probe(rate, seconds)
    rec = _Recorder(_Timed(store, out, probe), probe, lambda _event: None)  # type: ignore[arg-type]
    if wait is not None:
        rec.WAIT_S = wait
    atts = [store.start_attempt(sid, 0)]
    rec.phase(atts[0], "acquire", at=probe.t0)
    rec.start()
    probe.start()
    try:
        for idx in range(1, n_att):
            time.sleep(max(0.0, probe.t0 + idx * ATTITUDE_S - time.time()))
            if rec.error is not None:
                break
            att = store.start_attempt(sid, idx)
            rec.phase(att, "acquire", at=probe.t0 + idx * ATTITUDE_S)
            atts.append(att)
        time.sleep(max(0.0, probe.t0 + seconds - time.time()))
    finally:
        probe.stop()
        rec.close()  # halts after a last drain of the queue
    out.produced = probe.produced
    sent: list[StoredReading] = []
    while not rec.stored.empty():
        rid, att, phase, row = rec.stored.get_nowait()
        sent.append(StoredReading(rid, att, phase, row))
    sent.sort(key=lambda r: r.id)
    if rec.error is not None:
        out.fault = f"{type(rec.error).__name__}: {str(rec.error).splitlines()[0]}"
    _finish(store, sid, atts, sent, out)
    store.close()
    return out


# the `overlap` prototype: the batch's explicit ids (reserved from the table's sequence in
# blocks, so they are ascending in arrival order whichever batch commits first)
_INSERT_WITH_IDS = (
    "INSERT INTO readings (id, attempt_id, phase, host_time, seq, t_ms, mx, my, mz, ax, ay, "
    "az, temp_c) SELECT u.id, %s, 'acquire', u.host_time, u.seq, u.t_ms, u.mx, u.my, u.mz, "
    "u.ax, u.ay, u.az, u.temp_c FROM unnest(%b::bigint[], %b::float8[], %b::bigint[], "
    "%b::bigint[], %b::float8[], %b::float8[], %b::float8[], %b::float8[], %b::float8[], "
    "%b::float8[], %b::float8[]) AS u(id, host_time, seq, t_ms, mx, my, mz, ax, ay, az, "
    "temp_c)")
OVERLAP_CONNECTIONS = 2  # commits in flight at once
ID_BLOCK = 4096  # ids reserved per round trip


def record_overlap(db: str, bench: int, seconds: float, rate: float) -> BenchResult:
    """The `overlap` prototype (PostgreSQL only; not the product): the recorder drains the
    queue as the engine's does but hands each batch to one of OVERLAP_CONNECTIONS committer
    threads, each on a connection of its own, and drains again at once: a reading arriving
    while a batch commits no longer waits for that commit, its own commit shares the
    server's WAL flush with it (group commit). The ids are reserved in blocks and given in
    arrival order, so the stored order (and the digest) is the arrival order whichever
    commit lands first. What it would change: a failed batch with a later one committed
    leaves a hole in the raw data of an attempt the fault leaves unfinished."""
    store = open_store(db)
    n_att = int(math.ceil(seconds / ATTITUDE_S))
    sid = store.create_session(
        operator="bench", unit_serial=f"SN-{bench}", probe_model="MB-3",
        probe_serial=f"SN-{bench}", probe_firmware="1", bench_id=f"B{bench}", bench={},
        procedure_name="concurrency", procedure_text="concurrency",
        plan=[(f"a{i}", "fit", float(i * 30 % 360), 90.0, 0.0) for i in range(n_att)])
    out = BenchResult(bench, sid, 0, 0)
    probe = _Probe(rate, seconds)
    atts = [store.start_attempt(sid, 0)]
    stored: queue.Queue[StoredReading] = queue.Queue()
    # committer threads, each with its connection and its jobs; `idle`: those free
    conns = [psycopg.connect(db, autocommit=True) for _ in range(OVERLAP_CONNECTIONS)]
    jobs: list[queue.Queue[tuple[Any, ...] | None]] = [queue.Queue() for _ in conns]
    idle: queue.Queue[int] = queue.Queue()
    for w in range(len(conns)):
        idle.put(w)
    ids_conn = psycopg.connect(db, autocommit=True)
    free_ids: list[int] = []
    errors: list[BaseException] = []
    done = threading.Event()
    returned = [0.0]
    lock = threading.Lock()

    def committer(w: int) -> None:
        while (job := jobs[w].get()) is not None:
            commit(w, *job)

    def commit(w: int, att: int, batch: list[tuple[int, Sample]], entered: float,
               put: float, between: float) -> None:
        conn = conns[w]
        try:
            cols: list[list[Any]] = [[] for _ in range(11)]
            for rid, smp in batch:
                for col, v in zip(cols, (rid, float(smp.host_time), int(smp.seq),
                                         int(smp.t_ms), *map(float, smp.mag),
                                         *map(float, smp.acc), float(smp.temp_c)),
                                  strict=True):
                    col.append(v)
            c = time.perf_counter()
            conn.execute(_INSERT_WITH_IDS, (att, *cols), prepare=True)
            with lock:
                out.commits.append(time.perf_counter() - c)
                out.delays.append(time.time() - batch[0][1].host_time)
                out.late.append(put - batch[0][1].host_time)
                out.queued.append(entered - put)
                out.between.append(between)
                returned[0] = time.time()
            for rid, smp in batch:  # the engine recorder's work per stored reading
                row = ReadingRow(float(smp.host_time), int(smp.seq), int(smp.t_ms),
                                 tuple(float(x) for x in smp.mag),  # type: ignore[arg-type]
                                 tuple(float(x) for x in smp.acc),  # type: ignore[arg-type]
                                 float(smp.temp_c))
                stored.put(StoredReading(rid, att, "acquire", row))
                Reading(id=rid, attempt=att, phase="acquire", seq=row.seq, t_ms=row.t_ms,
                        host_time=row.host_time, mag=list(row.mag), acc=list(row.acc),
                        temp_c=row.temp_c)  # its event, which nothing hears here
        except BaseException as exc:  # the run stops at the first store fault
            errors.append(exc)
        finally:
            idle.put(w)

    def drain() -> None:
        while not errors:
            try:
                first = probe.samples.get(timeout=0.05)
            except queue.Empty:
                if done.is_set():
                    return
                continue
            # a committer free (the drain waits here when all are busy)
            w: int | None = idle.get()
            batch = [first]
            with contextlib.suppress(queue.Empty):
                while True:
                    batch.append(probe.samples.get_nowait())
            if len(free_ids) < len(batch):
                free_ids.extend(sorted(int(r[0]) for r in ids_conn.execute(
                    "SELECT nextval(pg_get_serial_sequence('readings', 'id')) "
                    "FROM generate_series(1, %s)", (max(ID_BLOCK, len(batch)),))))
            rids = free_ids[:len(batch)]
            del free_ids[:len(batch)]
            entered, put = time.time(), probe.put_at[first.seq]
            by_att: dict[int, list[tuple[int, Sample]]] = {}
            for rid, smp in zip(rids, batch, strict=True):
                idx = min(len(atts) - 1, int((smp.host_time - probe.t0) / ATTITUDE_S))
                by_att.setdefault(atts[idx], []).append((rid, smp))
            for att, part in by_att.items():
                w = idle.get() if w is None else w
                jobs[w].put((att, part, entered, put, entered - max(put, returned[0])))
                w = None

    committers = [threading.Thread(target=committer, args=(w,), daemon=True)
                  for w in range(len(conns))]
    drainer = threading.Thread(target=drain, daemon=True)
    for t in (*committers, drainer):
        t.start()
    probe.start()
    try:
        for idx in range(1, n_att):
            time.sleep(max(0.0, probe.t0 + idx * ATTITUDE_S - time.time()))
            if errors:
                break
            atts.append(store.start_attempt(sid, idx))
        time.sleep(max(0.0, probe.t0 + seconds - time.time()))
    finally:
        probe.stop()
        done.set()
        drainer.join()
        for w, t in enumerate(committers):  # each ends after its last commit returned
            jobs[w].put(None)
            t.join()
        for conn in (*conns, ids_conn):
            conn.close()
    out.produced = probe.produced
    sent: list[StoredReading] = []
    while not stored.empty():
        sent.append(stored.get_nowait())
    sent.sort(key=lambda r: r.id)
    if errors:
        out.fault = f"{type(errors[0]).__name__}: {str(errors[0]).splitlines()[0]}"
    _finish(store, sid, atts, sent, out)
    store.close()
    return out


def engine_wait(variant: str) -> float | None:
    """The engine recorder's wait (s) a variant names (None: the engine's own; also for
    `sleep`); ValueError naming the variant when it is none of sleep, engine,
    engine:SECONDS with SECONDS > 0."""
    if variant in ("sleep", "overlap"):
        return None
    kind, colon, wait = variant.partition(":")
    problem = (f"--variants: {variant!r} is not sleep, overlap, engine or engine:SECONDS "
               "(SECONDS > 0)")
    if kind != "engine" or (colon and not wait):
        raise ValueError(problem)
    if not wait:
        return None
    try:
        seconds = float(wait)
    except ValueError:
        raise ValueError(problem) from None
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(problem)
    return seconds


def _record(db: str, bench: int, seconds: float, rate: float, variant: str) -> BenchResult:
    if variant == "sleep":
        return record(db, bench, seconds, rate)
    if variant == "overlap":
        return record_overlap(db, bench, seconds, rate)
    return record_engine(db, bench, seconds, rate, engine_wait(variant))


def _q(values: list[float], p: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(p * len(s)))] * 1e3 if s else float("nan")


def run(name: str, db: str, benches: int, seconds: float, rate: float,
        variant: str = "engine") -> None:
    open_store(db).close()  # the schema made once, before the benches start
    ctx = multiprocessing.get_context("spawn")
    load = os.getloadavg()[0]
    with ctx.Pool(benches) as pool:
        results = pool.starmap(_record, [(db, b, seconds, rate, variant)
                                         for b in range(benches)])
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
    late = [d for r in results for d in r.late]
    queued = [d for r in results for d in r.queued]
    between = [d for r in results for d in r.between]
    n_late = sum(d > LATE_S for d in delays)
    print(f"{name}, {variant} recorder: {benches} benches x {rate:g} readings/s x "
          f"{seconds:g} s (load {load:.1f} -> {os.getloadavg()[0]:.1f})")
    print(f"  readings produced {produced}, stored {stored} (sent and acknowledged {sent}), "
          f"lost {produced - stored}")
    print(f"  digests recomputed from what each bench sent: {good}/{benches} correct")
    print(f"  commit latency p50 {_q(commits, 0.5):.2f} ms  p99 {_q(commits, 0.99):.2f} ms  "
          f"max {_q(commits, 1.0):.2f} ms over {len(commits)} commits")
    print(f"  arrival to commit p50 {_q(delays, 0.5):.2f} ms  p99 {_q(delays, 0.99):.2f} ms; "
          f"{n_late} of {len(delays)} batches later than {LATE_S * 1e3:.0f} ms")
    print(f"  of which: probe thread late p50 {_q(late, 0.5):.2f} p99 {_q(late, 0.99):.2f} ms, "
          f"queued p50 {_q(queued, 0.5):.2f} p99 {_q(queued, 0.99):.2f} ms (the recorder's "
          f"own p50 {_q(between, 0.5):.2f} p99 {_q(between, 0.99):.2f} ms), then the commit")
    slow = [(lt, qd, b, c) for r in results
            for lt, qd, b, c, d in zip(r.late, r.queued, r.between, r.commits, r.delays,
                                       strict=True)
            if d > LATE_S]
    if slow:
        print(f"  in the batches later than {LATE_S * 1e3:.0f} ms, median: probe thread late "
              f"{_q([x[0] for x in slow], 0.5):.2f} ms, queued {_q([x[1] for x in slow], 0.5):.2f}"
              f" ms (the recorder's own {_q([x[2] for x in slow], 0.5):.2f} ms), commit "
              f"{_q([x[3] for x in slow], 0.5):.2f} ms")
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
    ap.add_argument("--variants", default="engine",
                    help="recorders to compare, comma-separated: engine, engine:SECONDS "
                    "(its wait for a first sample), sleep, overlap (a PostgreSQL prototype)")
    ap.add_argument("--pairs", type=int, default=1,
                    help="rounds of the variants, every other one in reverse order")
    a = ap.parse_args()
    variants = a.variants.split(",")
    # checked here: in the pool's workers a wrong variant hung the pool or ended in a trace
    for variant in variants:
        try:
            engine_wait(variant)
        except ValueError as exc:
            ap.exit(2, f"{ap.prog}: {exc}\n")
    if a.pairs < 1:
        ap.exit(2, f"{ap.prog}: --pairs: expected at least 1, got {a.pairs}\n")
    order = [v for i in range(a.pairs) for v in (variants if i % 2 == 0 else variants[::-1])]
    for backend in a.backends.split(","):
        if backend == "sqlite":
            for variant in order:
                if variant == "overlap":
                    print("SQLite (one file), overlap recorder: skipped (a PostgreSQL "
                          "prototype)\n")
                    continue
                d = Path(tempfile.mkdtemp(prefix="magbench-bench-"))
                try:
                    run("SQLite (one file)", str(d / "lab.sqlite"), a.benches, a.seconds,
                        a.rate, variant)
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
                for i, variant in enumerate(order):
                    with psycopg.connect(url, autocommit=True) as conn:  # a new database
                        conn.execute(f"CREATE DATABASE run_{i}")
                    run("PostgreSQL", pg_cluster.url(pg, f"run_{i}"), a.benches, a.seconds,
                        a.rate, variant)
            finally:
                pg_cluster.stop(pg)
                shutil.rmtree(pg, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
