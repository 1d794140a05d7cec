"""The run engine: a procedure as a generator of steps, executed in a worker thread.

    steps(plan) -> Checkpoint, [Soak], Move, Settle, Acquire, Record, Checkpoint, Move, ...

A plan entry at a temperature plateau (a thermal session) is preceded by a Soak when it
is the first entry of its plateau in this run segment: the attempt at the entry opens, the
chamber is set to the setpoint and the engine waits, recording the readings as phase
"soak", until the probe's own temperature meets the plateau's soak rule (judged on the
probe's clock, so a simulated world running faster than real time soaks as fast), or its
timeout is recorded. A resumed run re-soaks the plateau it resumes in, so a kill during a
soak or mid-plateau never records an attitude away from its temperature. While the
chamber is in use it is polled; a chamber fault (ChamberError) stops the table and puts
the heater in its safe state, like a turntable fault; the heater is also made safe when
the run ends.

A ramp (the plateau of a procedure's [ramp], procedures.procedure.RampSpec) is soaked
at from_c like a plateau, then RampStart writes the chamber's ramp limit and setpoint and
the table tours the ramp's entries over and over (Checkpoint, Move, Settle, Acquire of
the ramp's `readings`, Record: each visit one complete attempt at its entry) until the
schedule (procedures.ramp_schedule) is over and every ramp entry has been visited; then
RampEnd records `ramp_done`. A run stopped mid-ramp resumes without a soak, at the stage
its events recorded (a hold starts again from reaching to_c).

Pause takes effect at the next checkpoint (there is one before every move); abort at the
next checkpoint or during a settle or an acquisition, and stops the table. A driver
exception stops the table, records a fault and leaves the session resumable.

A recorder thread drains the probe's sample queue and commits every reading to the store
as it arrives, tagged with the attempt and phase (move, settle, acquire, idle) in force
at the reading's host time. An attitude is complete only when its `attempt_done` row is
written, so a kill at any moment loses at most the attitude in progress; on resume the
engine starts a new attempt at the first plan entry without one.

A reference magnetometer (optional, issue 12) streams from the first move (or soak) to
the end of the segment; its own recorder (procedures.reference_recorder) stores every
frame. Its faults stop the table and leave the session resumable like the probe's, unless
the bench says it is optional: then a `ReferenceLost` is recorded and the run goes on.

Listeners (the CLI's progress bar, the GUI's Qt signals) get typed events
(procedures.events) from the worker threads; they must be thread-safe and quick
(`EventQueue` hands events to another thread). The events the session's record keeps
(start, pause, resume, settle_timeout, abort, fault, stop) are written to the store by
the engine itself, before listeners hear them: a store that cannot record them stops
the run, which a listener's failure must never do.
"""

from __future__ import annotations

import bisect
import contextlib
import itertools
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from procedures.adaptive import AdaptiveStop
from procedures.bench import DEFAULT_PROBE_LAG_S, DEFAULT_RAMP_C_PER_MIN, Kinematics
from procedures.errors import ProceduresError, RunFailed
from procedures.estimate import ROOM_C, PlateauLeft, RampLeft, per_attitude_s, remaining_s
from procedures.events import (
    Acquiring,
    AttitudeStarted,
    ChamberPolled,
    Event,
    Fault,
    Moved,
    Paused,
    Progress,
    RampDone,
    RampStage,
    RampStarted,
    Reading,
    Recorded,
    ReferenceLost,
    Resumed,
    RunAborted,
    RunStarted,
    RunStopped,
    Settled,
    SettleDwell,
    SettleTimeout,
    Soaked,
    Soaking,
    SoakStarted,
    SoakTimeout,
)
from procedures.ordering import move_time
from procedures.procedure import (
    RAMP_KEY,
    Acquisition,
    RampSpec,
    SettleRule,
    SoakRule,
    StopRule,
)
from procedures.ramp_schedule import RampSchedule
from procedures.reference_recorder import ReferenceRecorder, RefmagLike
from procedures.reference_setup import ReferenceSetup
from procedures.store import PlanEntry, PlateauRow, ReadingRow, Store, derived

log = logging.getLogger(__name__)


# -- what the engine needs from the drivers (duck-typed: drivers.Turntable, drivers.Probe) --
class TurntableLike(Protocol):
    """The turntable calls the engine makes."""

    def move_to(self, alpha_deg: float, theta_deg: float, phi_deg: float,
                timeout: float | None = None) -> Any: ...

    def attitude(self) -> Any: ...

    def stop(self) -> Any: ...


class ProbeLike(Protocol):
    """The probe calls the engine makes; samples arrive on `samples`."""

    samples: queue.Queue[Any]

    def start(self) -> Any: ...

    def stop(self) -> Any: ...


class ChamberLike(Protocol):
    """The chamber calls the engine makes (drivers.chamber.ChamberDriver)."""

    def set_setpoint(self, celsius: float) -> None: ...

    def set_ramp(self, c_per_min: float) -> None: ...

    def settings(self) -> Any: ...

    def set_mode(self, mode: str) -> None: ...

    def check(self) -> Any: ...

    def safe(self, wait: bool = True) -> None: ...


#: How often the engine polls the chamber for faults while it is in use, wall seconds.
CHAMBER_POLL_S = 0.5
#: How often a soak tells its listeners the probe's temperature, wall seconds.
SOAK_REPORT_S = 0.5
#: The probe's rate while soaking, Hz: the temperature moves over minutes, so an hour of
#: soak is 3600 readings, not 180,000 (and a simulated soak at 100x stays streamable).
SOAK_RATE_HZ = 1
#: The ETA's guess of one move's wall seconds before two attitudes are timed.
MOVE_GUESS_S = 1.0

#: Bench seconds per wall second during a "soak" or a "ramp" (a simulated world runs
#: faster than real time: procedures.simbench.SoakClock); None on the engine: 1, a real bench.
TimeScale = Callable[[str], float]


# -- events (the types are in procedures.events) -------------------------------------
Listener = Callable[[Event], None]


class EventQueue:
    """A listener that queues events for another thread (e.g. a CLI main loop)."""

    def __init__(self) -> None:
        self.queue: queue.Queue[Event] = queue.Queue()

    def __call__(self, event: Event) -> None:
        self.queue.put(event)


# -- steps ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Checkpoint:
    """A safe place to pause or abort: before every move."""

    entry: PlanEntry


@dataclass(frozen=True)
class Soak:
    """Set the chamber to the entry's plateau and wait until the probe has soaked (opens the
    attempt at the entry)."""

    entry: PlanEntry
    plateau: PlateauRow


@dataclass(frozen=True)
class Move:
    """Move the table to a planned attitude (opens a new attempt)."""

    entry: PlanEntry


@dataclass(frozen=True)
class Settle:
    """Dwell, then wait until the last readings are stable (or time out)."""

    entry: PlanEntry
    rule: SettleRule


@dataclass(frozen=True)
class Acquire:
    """Record the acquisition readings."""

    entry: PlanEntry
    acquisition: Acquisition


@dataclass(frozen=True)
class Record:
    """Mark the attitude complete in the store."""

    entry: PlanEntry


@dataclass(frozen=True)
class RampStart:
    """Write the chamber's ramp limit and setpoint: the tour of the ramp begins."""

    entry: PlanEntry
    plateau: PlateauRow


@dataclass(frozen=True)
class RampEnd:
    """The ramp's schedule is over: record it done."""

    entry: PlanEntry
    plateau: PlateauRow


Step = Checkpoint | Soak | Move | Settle | Acquire | Record | RampStart | RampEnd


@dataclass(frozen=True)
class RampTour:
    """How `steps` runs a ramp: its plateau (index), the acquisition of each visit, whether
    to soak first (not when a resumed run continues a ramp), and `over()`, asked before
    each visit."""

    plateau: int
    acquisition: Acquisition
    soak: bool
    over: Callable[[], bool]


def steps(
    plan: Iterable[PlanEntry], settle: SettleRule, acquisition: Acquisition,
    plateaus: dict[int, PlateauRow] | None = None, ramp: RampTour | None = None,
) -> Iterator[Step]:
    """The steps of a run over `plan` (the entries still to do, in order); a soak before
    the first entry of each plateau (of `plateaus`, by index) met in this segment; the
    entries of `ramp`'s plateau toured over and over until `ramp.over()`."""
    # Listed only for a ramp's tour: a stop rule's plan (procedures.adaptive) is a generator
    # that chooses each next entry after the last one recorded, and must stay lazy (a list
    # here ran all its choices before the first attitude: the rule never stopped a run).
    # A procedure with [ramp] has no [stop] (procedures.procedure refuses the two together).
    if ramp is not None:
        plan = list(plan)
    soaked: int | None = None
    tour = [] if ramp is None else [e for e in plan if e.plateau == ramp.plateau]
    for entry in plan:
        if ramp is not None and entry.plateau == ramp.plateau:
            if entry is not tour[0]:
                continue
            q = (plateaus or {})[ramp.plateau]
            yield Checkpoint(entry)
            if ramp.soak:
                yield Soak(entry, q)
            soaked = q.idx
            yield RampStart(entry, q)
            for e in itertools.cycle(tour):
                if ramp.over():
                    break
                yield Checkpoint(e)
                yield Move(e)
                yield Settle(e, settle)
                yield Acquire(e, ramp.acquisition)
                yield Record(e)
            yield RampEnd(entry, q)
            continue
        yield Checkpoint(entry)
        if entry.plateau is not None and entry.plateau != soaked:
            yield Soak(entry, (plateaus or {})[entry.plateau])
            soaked = entry.plateau
        yield Move(entry)
        yield Settle(entry, settle)
        yield Acquire(entry, acquisition)
        yield Record(entry)


class Aborted(ProceduresError):
    """The operator aborted the run (table stopped, data kept)."""


@dataclass
class RunOutcome:
    """How a run segment ended: completed, aborted or failed (with the error)."""

    status: str
    session_id: int
    done: int
    total: int
    error: str | None = None


def _angles(att: Any) -> tuple[float, float, float]:
    """(alpha, theta, phi) in degrees from a driver Attitude (or a 3-sequence)."""
    if hasattr(att, "alpha_deg"):
        return (float(att.alpha_deg), float(att.theta_deg), float(att.phi_deg))
    a, t, p = att
    return (float(a), float(t), float(p))


class _Recorder(threading.Thread):
    """Drains the probe queue and commits readings, tagged by the phase at their host time."""

    #: How long a drain waits for a first sample. The queue wakes the wait at the sample's
    #: put (a condition), so this only bounds how soon a halt is seen, never a reading's
    #: arrival-to-commit (bench/bench_lab_concurrency.py --variants measures both).
    WAIT_S = 0.05
    #: Most readings in one commit: a backlog is stored in steps, each a sign of progress.
    MAX_BATCH = 5000
    #: `close()` waits for the last samples as long as batches keep being committed, and
    #: gives up (saying how many are left) only after this long without one: a hung store.
    CLOSE_STALL_S = 30.0

    def __init__(self, store: Store, probe: ProbeLike, publish: Listener) -> None:
        super().__init__(name="magbench-recorder", daemon=True)
        self.store = store
        self.probe = probe
        self.publish = publish
        self._bounds_t: list[float] = []
        self._bounds: list[tuple[int, str]] = []
        self._lock = threading.Lock()
        self._halt = threading.Event()
        self.stored: queue.Queue[tuple[int, int, str, ReadingRow]] = queue.Queue()
        self.error: BaseException | None = None
        self.last_reading = time.time()
        # the probe's clock (ms) and temperature of the newest reading: a ramp's bench time
        self.last_t_ms: int | None = None
        self.last_temp_c: float | None = None
        # True while a batch waits on the store: silence then is the store's, not the probe's.
        self.storing = False

    def phase(self, attempt_id: int, phase: str, at: float | None = None) -> float:
        """Readings with host time from `at` (now) on belong to this attempt and phase."""
        t = time.time() if at is None else at
        with self._lock:
            self._bounds_t.append(t)
            self._bounds.append((attempt_id, phase))
        return t

    def _tag(self, host_time: float) -> tuple[int, str] | None:
        with self._lock:
            i = bisect.bisect_right(self._bounds_t, host_time) - 1
            if i < 0:
                # Received before the first attempt opened: keep it with the first one.
                return (self._bounds[0][0], "move") if self._bounds else None
            return self._bounds[i]

    def run(self) -> None:
        try:
            while not self._halt.is_set():
                self._drain(block=True)
            while self._drain(block=False):  # every sample queued before the halt
                pass
        except BaseException as exc:  # surfaced by the engine as a fault
            self.error = exc

    def _drain(self, block: bool) -> int:
        """Store what the probe has queued, at most MAX_BATCH samples; how many it took."""
        batch: list[Any] = []
        try:
            batch.append(self.probe.samples.get(timeout=self.WAIT_S) if block
                         else self.probe.samples.get_nowait())
            while len(batch) < self.MAX_BATCH:
                batch.append(self.probe.samples.get_nowait())
        except queue.Empty:
            pass
        if not batch:
            return 0
        groups: dict[int, list[tuple[str, ReadingRow]]] = {}
        for s in batch:
            row = ReadingRow(float(s.host_time), int(s.seq), int(s.t_ms),
                             tuple(float(x) for x in s.mag),  # type: ignore[arg-type]
                             tuple(float(x) for x in s.acc),  # type: ignore[arg-type]
                             float(s.temp_c))
            tag = self._tag(row.host_time)
            if tag is None:
                continue
            groups.setdefault(tag[0], []).append((tag[1], row))
            self.last_t_ms, self.last_temp_c = row.t_ms, row.temp_c
        for attempt_id, rows in groups.items():
            self.storing = True
            try:
                ids = self.store.add_readings(attempt_id, rows)
            finally:
                self.last_reading = time.time()  # before `storing` drops: no false silence
                self.storing = False
            for rid, (phase, row) in zip(ids, rows, strict=True):
                self.stored.put((rid, attempt_id, phase, row))
                self.publish(Reading(
                    id=rid, attempt=attempt_id, phase=phase, seq=row.seq, t_ms=row.t_ms,
                    host_time=row.host_time, mag=list(row.mag), acc=list(row.acc),
                    temp_c=row.temp_c))
        self.last_reading = time.time()
        return len(batch)

    def close(self) -> None:
        """Halt after every sample already queued is stored. A backlog takes as long as
        the store needs; only a store that commits nothing for CLOSE_STALL_S is left."""
        self._halt.set()
        since = time.time()
        while self.is_alive():
            self.join(timeout=1.0)
            progress = max(since, self.last_reading)
            if self.is_alive() and time.time() - progress > self.CLOSE_STALL_S:
                log.error("the store took no readings for %.0f s; %d probe samples are "
                          "not stored", self.CLOSE_STALL_S, self.probe.samples.qsize())
                return


class Engine:
    """Runs a session's remaining plan on a turntable and a probe, recording everything."""

    def __init__(
        self,
        store: Store,
        session_id: int,
        turntable: TurntableLike,
        probe: ProbeLike,
        settle: SettleRule,
        acquisition: Acquisition,
        kinematics: Kinematics | None = None,
        listeners: Sequence[Listener] = (),
        move_timeout_s: float | None = 120.0,
        silence_s: float = 3.0,
        chamber: ChamberLike | None = None,
        reference: RefmagLike | None = None,
        reference_setup: ReferenceSetup | None = None,
        field_total_nt: float | None = None,
        stop: StopRule | None = None,
        ramp: RampSpec | None = None,
        ramp_c_per_min: float = DEFAULT_RAMP_C_PER_MIN,
        probe_lag_s: float = DEFAULT_PROBE_LAG_S,
        time_scale: TimeScale | None = None,
    ) -> None:
        self.store = store
        self.session_id = session_id
        self.turntable = turntable
        self.probe = probe
        self.settle_rule = settle
        self.acquisition = acquisition
        self.kinematics = kinematics or Kinematics()
        self.listeners: list[Listener] = list(listeners)
        self.move_timeout_s = move_timeout_s
        self.silence_s = silence_s
        self._pause = threading.Event()
        self._resume = threading.Event()
        self._abort = threading.Event()
        self._thread: threading.Thread | None = None
        self.outcome: RunOutcome | None = None
        self._recorder: _Recorder | None = None
        self._attempt: int | None = None
        # the ETA: wall seconds between attitudes recorded one after the other (no soak,
        # ramp or pause between), the bench's chamber ramp and probe lag for the soaks
        # still to come, and how much faster than the wall clock soaks and ramps run
        self._intervals: list[float] = []
        self._last_done: float | None = None
        self._visit_intervals: list[float] = []  # the same of a ramp's visits
        self._last_visit: float | None = None
        self.ramp_c_per_min = ramp_c_per_min
        self.probe_lag_s = probe_lag_s
        self.time_scale = time_scale
        # what the run has left, for the ETA: the plan of this segment, the entries
        # counted done, the plateaus soaked in this segment, the ramp's plateau and stage
        self._todo: list[PlanEntry] = []
        self._counted: set[int] = set()
        self._total = self._n_done = 0
        self._plateau_rows: dict[int, PlateauRow] = {}
        self._soaked_here: set[int] = set()
        self._ramp_left_at: str | None = None  # the stage an unstarted ramp starts in
        self._acq_quality: dict[str, int] = {}
        self.chamber = chamber
        self._chamber_used = False
        self._chamber_polled = 0.0
        self._chamber_status: Any = None  # the newest poll's ChamberStatus
        self._open_entry: int | None = None  # the plan entry whose attempt is open
        self._soak_data: dict[str, Any] | None = None
        # the reference magnetometer: its setup, the bench's stated total field it is
        # checked against, and its recorder while it streams in this segment
        self.reference = reference
        self.reference_setup = reference_setup or (
            ReferenceSetup(profile="") if reference is not None else None)
        self.field_total_nt = field_total_nt
        self._ref_recorder: ReferenceRecorder | None = None
        # the procedure's [stop] rule: refits after each attitude in its own thread
        self.adaptive = None if stop is None else AdaptiveStop(store, session_id, stop,
                                                                self._publish)
        if self.adaptive is not None:
            self.listeners.append(self.adaptive.hear)
        # the procedure's [ramp]: its schedule while touring, the plan entries it tours and
        # those visited at least once, visits and probe temperatures in this segment
        self.ramp = ramp
        self._sched: RampSchedule | None = None
        self._ramp_entries: set[int] = set()
        self._ramp_visited: set[int] = set()
        self._ramp_visits = 0
        self._ramp_t0_ms: int | None = None
        self._ramp_temps: list[float] = []
        self._ramp_plateau = -1
        self._ramp_limit_back: float | None = None  # the lab's limit, to write back

    # -- control (any thread) --------------------------------------------------------
    def add_listener(self, listener: Listener) -> None:
        """Hear every event from now on."""
        self.listeners.append(listener)

    def pause(self) -> None:
        """Pause at the next checkpoint (before the next move)."""
        self._resume.clear()
        self._pause.set()

    def resume(self) -> None:
        """Continue after a pause."""
        self._pause.clear()
        self._resume.set()

    def abort(self) -> None:
        """Stop at the next checkpoint, settle or acquisition; the table is stopped."""
        self._abort.set()
        self._resume.set()

    def start(self) -> threading.Thread:
        """Run in a worker thread; `wait()` for the outcome."""
        self._thread = threading.Thread(target=self.run, name="magbench-engine", daemon=True)
        self._thread.start()
        return self._thread

    def wait(self, timeout: float | None = None) -> RunOutcome | None:
        """Wait for the worker thread; the outcome, or None if still running."""
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                return None
        return self.outcome

    # -- plumbing --------------------------------------------------------------------
    def _publish(self, event: Event) -> None:
        for listener in list(self.listeners):
            try:
                listener(event)
            except Exception:  # a broken listener must not stop a calibration
                log.exception("listener failed on %s", event.kind)

    def _record(self, event: Event) -> None:
        """Store an event in the session's record, then tell the listeners."""
        self.store.add_event(self.session_id, event.kind, event.to_dict(), self._attempt)
        self._publish(event)

    def _check_recorder(self) -> None:
        """Raise a fault the recorder or the probe's reader thread noticed."""
        rec = self._recorder
        if rec is not None and rec.error is not None:
            raise rec.error
        check = getattr(self.probe, "check", None)
        if check is not None:
            check()  # a lost or silent line: stop, keep the data, resume later
        self._check_reference()
        if self._chamber_used and self.chamber is not None:
            now = time.monotonic()
            if now - self._chamber_polled >= CHAMBER_POLL_S:
                self._chamber_polled = now
                # an alarm, trip, sensor break or silence: a fault; else heard by listeners
                self._chamber_status = self.chamber.check()
                self._publish(ChamberPolled.of(self._chamber_status))

    def _interruptible_sleep(self, seconds: float) -> None:
        end = time.time() + seconds
        while True:
            if self._abort.is_set():
                raise Aborted("aborted by the operator")
            self._check_recorder()
            left = end - time.time()
            if left <= 0:
                return
            time.sleep(min(left, 0.02))

    def _next_stored(self, attempt: int, phases: tuple[str, ...], deadline: float,
                     what: str) -> tuple[int, ReadingRow] | None:
        """The next committed reading of this attempt in `phases`, or None at the deadline."""
        assert self._recorder is not None
        while True:
            if self._abort.is_set():
                raise Aborted("aborted by the operator")
            self._check_recorder()
            now = time.time()
            if now >= deadline:
                return None
            if now - self._recorder.last_reading > self.silence_s and not self._recorder.storing:
                raise RunFailed(f"the probe sent no readings for {self.silence_s:g} s "
                                f"while {what}")
            try:
                rid, att, phase, row = self._recorder.stored.get(timeout=min(0.05,
                                                                            deadline - now))
            except queue.Empty:
                continue
            if att == attempt and phase in phases:
                return rid, row

    def _per_attitude_s(self) -> float:
        """Wall seconds per attitude: the mean of those timed, else the procedure's
        estimate and a guess of the move."""
        if self._intervals:
            return sum(self._intervals) / len(self._intervals)
        return per_attitude_s(self.settle_rule, self.acquisition) + MOVE_GUESS_S

    def _eta(self) -> float:
        """Wall seconds left: the attitudes to do, the soaks to come, the ramp's rest
        (procedures.estimate.remaining_s, the estimate `magbench procedures` makes)."""
        ramp_q = self._ramp_plateau if self._ramp_left_at is not None else None
        # while a ramp is unfinished its entries are all to tour again, in its schedule
        touring = set() if ramp_q is None else self._ramp_entries
        left = [e for e in self._todo if e.idx not in self._counted or e.idx in touring]
        attitudes = sum(1 for e in left if e.idx not in touring)
        order = list(dict.fromkeys(e.plateau for e in left if e.plateau is not None))
        plateaus = []
        for i in order:
            q = self._plateau_rows[i]
            ramp = self.ramp if i == ramp_q else None
            plateaus.append(PlateauLeft(
                SoakRule(**{k: float(q.soak[k]) for k in
                            ("band_c", "max_slope_c_per_min", "window_s", "timeout_s")}),
                q.setpoint_c, soak=i not in self._soaked_here,
                end_c=None if ramp is None else ramp.end_c))
        rec = self._recorder
        here = ROOM_C if rec is None or rec.last_temp_c is None else float(rec.last_temp_c)
        return remaining_s(attitudes, self._per_attitude_s(), here, plateaus,
                           self._ramp_left(), ramp_c_per_min=self.ramp_c_per_min,
                           probe_lag_s=self.probe_lag_s, soak_scale=self._scale("soak"),
                           ramp_scale=self._scale("ramp"))

    def _scale(self, kind: str) -> float:
        """Bench seconds per wall second during a "soak" or a "ramp" (1: a real bench)."""
        return 1.0 if self.time_scale is None else self.time_scale(kind)

    def _ramp_left(self) -> RampLeft | None:
        """The unfinished ramp's schedule: where it starts before it has, where it is while
        the table tours (the bench seconds in its stage from the probe's clock)."""
        if self._ramp_left_at is None or self.ramp is None:
            return None
        unvisited = len(self._ramp_entries - self._ramp_visited)
        if self._visit_intervals:
            visit = sum(self._visit_intervals) / len(self._visit_intervals)
        else:  # settled and acquired on the bench's clock, which may run faster
            ramp_acq = Acquisition(self.acquisition.rate_hz, self.ramp.readings, None)
            visit = (per_attitude_s(self.settle_rule, ramp_acq) + MOVE_GUESS_S
                     ) / self._scale("ramp")
        sched = self._sched
        if sched is None:
            return RampLeft(self.ramp, self._ramp_left_at, 0.0, unvisited, visit)
        rec = self._recorder
        bench = 0.0
        if rec is not None and rec.last_t_ms is not None and self._ramp_t0_ms is not None:
            bench = (rec.last_t_ms - self._ramp_t0_ms) / 1000.0
        since = 0.0 if sched.stage_from_s is None else max(0.0, bench - sched.stage_from_s)
        return RampLeft(self.ramp, sched.stage, since, unvisited, visit)

    def _timed(self) -> None:
        """Time the attitude just recorded from the one before it (not a ramp's visit: the
        schedule is the ramp's time)."""
        now = time.time()
        if self._sched is not None:
            if self._last_visit is not None:
                self._visit_intervals.append(now - self._last_visit)
            self._last_done, self._last_visit = None, now
            return
        if self._last_done is not None:
            self._intervals.append(now - self._last_done)
        self._last_done = now

    def _progress(self) -> None:
        """Tell the listeners the attitudes done and the ETA."""
        self._publish(Progress(done=self._n_done, total=self._total, eta_s=self._eta()))

    # -- the run ---------------------------------------------------------------------
    def run(self) -> RunOutcome:
        """Run the remaining plan in the calling thread."""
        plan = self.store.plan(self.session_id)
        plateaus = {q.idx: q for q in self.store.plateaus(self.session_id)}
        done = self.store.done(self.session_id)
        ramp_q = next((q for q in plateaus.values() if q.key == RAMP_KEY), None
                      ) if self.ramp is not None else None
        ramp_at = None if ramp_q is None else self._ramp_record(ramp_q.idx)
        tour: RampTour | None = None
        if ramp_q is not None and ramp_at != "done":
            self._ramp_entries = {e.idx for e in plan if e.plateau == ramp_q.idx}
            self._ramp_visited = self._ramp_entries & set(done)
            assert self.ramp is not None
            tour = RampTour(ramp_q.idx, Acquisition(self.acquisition.rate_hz,
                                                    self.ramp.readings, None),
                            soak=ramp_at is None, over=self._ramp_over)
            # the ETA's: the stage it starts in (a hold starts again from going up), and
            # no soak first when it resumes mid-way
            self._ramp_plateau = ramp_q.idx
            self._ramp_left_at = "up" if ramp_at in (None, "hold") else ramp_at
            if ramp_at is not None:
                self._soaked_here.add(ramp_q.idx)
        # a ramp still to run tours all its entries, visited before or not
        todo = [e for e in plan if e.idx not in done or e.idx in self._ramp_entries]
        counted = self._counted = set(done)
        self._todo, self._plateau_rows = todo, plateaus
        total = self._total = len(plan)
        self._n_done = len(counted)
        resumed = bool(self.store.attempts(self.session_id))
        self._record(RunStarted(resumed=resumed, done=self._n_done, total=total,
                                next=todo[0].idx if todo else None))
        status, error = "completed", None
        here = None
        try:
            here = _angles(self.turntable.attitude())
        except Exception as exc:  # position unknown: ETA only, not fatal here
            log.debug("no start attitude: %s", exc)
        self._progress()
        try:
            if todo and plateaus and self.chamber is None:
                raise RunFailed(f"session {self.session_id} has {len(plateaus)} temperature "
                                "plateaus but no chamber is connected")
            if todo:
                self._recorder = _Recorder(self.store, self.probe, self._publish)
                started = False
                chosen = todo if self.adaptive is None else self.adaptive.plan(todo, self._record)
                for step in steps(chosen, self.settle_rule, self.acquisition, plateaus, tour):
                    if isinstance(step, Checkpoint):
                        self._checkpoint(step.entry)
                    elif isinstance(step, RampStart):
                        if not started:
                            self._start_streams()
                            started = True
                        self._ramp_start(step.plateau, ramp_at)
                    elif isinstance(step, RampEnd):
                        self._ramp_end(step.plateau)
                    elif isinstance(step, Soak):
                        self._open(step.entry, "soak")
                        if not started:
                            self._start_streams()
                            started = True
                        self._soak_data = self._soak(step.plateau)
                        self._soaked_here.add(step.plateau.idx)
                        self._last_done = None  # the soak is not an attitude's time
                        self._progress()
                    elif isinstance(step, Move):
                        self._open(step.entry, "move")
                        assert self._attempt is not None
                        if not started:
                            self._start_streams()
                            started = True
                        target = (step.entry.alpha_deg, step.entry.theta_deg, step.entry.phi_deg)
                        self._publish(AttitudeStarted(
                            idx=step.entry.idx, key=step.entry.key, role=step.entry.role,
                            commanded=list(target), attempt=self._attempt,
                            estimated_move_s=None if here is None else
                            move_time(here, target, self.kinematics)))
                        try:
                            actual = _angles(self.turntable.move_to(
                                *target, timeout=self.move_timeout_s))
                        except Exception:
                            if self._abort.is_set():  # the abort cut the move short
                                raise Aborted("aborted by the operator") from None
                            raise
                        here = actual
                        self._publish(Moved(idx=step.entry.idx, actual=list(actual)))
                    elif isinstance(step, Settle):
                        settle_data = self._settle(step.rule)
                    elif isinstance(step, Acquire):
                        first, last, n = self._acquire(step.acquisition)
                    elif isinstance(step, Record):
                        assert self._attempt is not None
                        actual = _angles(self.turntable.attitude())
                        soak = {} if self._soak_data is None else {"soak": self._soak_data}
                        ramp = self._visit_record(step.entry)
                        self.store.finish_attempt(self._attempt, actual,
                                                  {**settle_data, **self._acq_quality,
                                                   **soak, **ramp}, first, last)
                        self._recorder.phase(self._attempt, "idle")
                        self._open_entry, self._soak_data = None, None
                        if step.entry.idx not in counted:
                            counted.add(step.entry.idx)
                            self._n_done += 1
                        self._timed()
                        self._publish(Recorded(
                            idx=step.entry.idx, key=step.entry.key, readings=n,
                            actual=list(actual), settle=settle_data))
                        self._progress()
                        if self.adaptive is not None:
                            self.adaptive.recorded(step.entry, self._attempt, first, last)
            self._safe_chamber(None)  # the run is over: the heater need not stay on
        except Aborted:
            status = "aborted"
            self._safe_stop_table()
            self._safe_chamber(None)
            self._limit_back()
            self._record(RunAborted(done=self._n_done))
        except Exception as exc:  # a hardware fault or a store fault
            status, error = "failed", f"{type(exc).__name__}: {exc}"
            self._safe_stop_table()
            self._safe_chamber(exc)
            self._limit_back(exc)
            fault = Fault(error=str(exc), type=type(exc).__name__)
            with contextlib.suppress(Exception):  # the store may be what failed
                self.store.add_event(self.session_id, fault.kind, fault.to_dict(),
                                     self._attempt)
            self._publish(fault)  # once, whether or not the store took it
        finally:
            with contextlib.suppress(Exception):
                self.probe.stop()
            if self._recorder is not None and self._recorder.is_alive():
                self._recorder.close()
            self._stop_reference()
            if self.adaptive is not None:
                self.adaptive.close()
        self._attempt = None
        with contextlib.suppress(Exception):
            self._record(RunStopped(status=status, done=self._n_done, total=total,
                                    error=error or None))
        self.outcome = RunOutcome(status, self.session_id, self._n_done, total, error)
        return self.outcome

    def _start_streams(self) -> None:
        """Start recording: the probe's recorder and stream, then the reference's."""
        assert self._recorder is not None
        self._recorder.start()
        self.probe.start()
        if self.reference is None or self.reference_setup is None:
            return
        rec = ReferenceRecorder(self.store, self.session_id, self.reference,
                                self.reference_setup, self._publish, self._record,
                                self.field_total_nt)
        self._ref_recorder = rec
        rec.start()
        try:
            self.reference.start()
        except Exception as exc:
            self._reference_failed(exc)

    def _check_reference(self) -> None:
        """Raise the reference's fault, or, for an optional reference, record it lost."""
        if self._ref_recorder is None:
            return
        try:
            self._ref_recorder.check()
        except Exception as exc:
            self._reference_failed(exc)

    def _reference_failed(self, exc: Exception) -> None:
        """A fault like the probe's, unless the bench says the reference is optional:
        then its frames so far are kept, a `ReferenceLost` is recorded and the run goes
        on without it."""
        assert self.reference_setup is not None
        if not self.reference_setup.optional:
            raise exc
        self._stop_reference()
        self.reference = None
        self._record(ReferenceLost(error=str(exc)))

    def _stop_reference(self) -> None:
        """Stop the reference's stream and store every frame it sent."""
        rec, self._ref_recorder = self._ref_recorder, None
        if rec is None:
            return
        with contextlib.suppress(Exception):  # a silent reference cannot acknowledge
            rec.reference.stop()
        rec.close()

    def _open(self, entry: PlanEntry, phase: str) -> None:
        """Open the attempt at `entry` (unless its soak opened it) in `phase`."""
        assert self._recorder is not None
        if self._open_entry != entry.idx or self._attempt is None:
            self._attempt = self.store.start_attempt(self.session_id, entry.idx)
            self._open_entry = entry.idx
            self._soak_data = None
        self._recorder.phase(self._attempt, phase)

    def _safe_chamber(self, exc: BaseException | None) -> None:
        """The heater to its safe state (mode off), as drivers.guard.safe_on_fault does: a
        controller that went silent gets the command without a wait for its reply."""
        if self.chamber is None or not self._chamber_used:
            return
        from drivers.errors import ChamberNoResponse

        try:
            self.chamber.safe(wait=not isinstance(exc, ChamberNoResponse))
        except Exception as err:
            log.warning("could not put the chamber's heater safe: %s", err)

    def _soak(self, q: PlateauRow) -> dict[str, Any]:
        """Set the chamber to the plateau and wait for the probe's temperature to meet the
        soak rule on the probe's clock (t_ms); the outcome, recorded either way."""
        assert self._recorder is not None and self._attempt is not None
        assert self.chamber is not None
        rule = q.soak
        band, slope_max = float(rule["band_c"]), float(rule["max_slope_c_per_min"])
        window_s, timeout_s = float(rule["window_s"]), float(rule["timeout_s"])
        self._record(SoakStarted(plateau=q.idx, key=q.key, setpoint_c=q.setpoint_c,
                                 attempt=self._attempt, band_c=band,
                                 max_slope_c_per_min=slope_max, window_s=window_s,
                                 timeout_s=timeout_s))
        self._chamber_used = True
        self._set_rate(SOAK_RATE_HZ)
        self.chamber.set_setpoint(q.setpoint_c)
        self.chamber.set_mode("auto")
        t_check = time.time()  # readings from before the setpoint was sent do not count
        window: deque[tuple[float, float]] = deque()
        t0: float | None = None
        n, soaked, slope, reported = 0, False, None, 0.0
        while True:
            got = self._next_stored(self._attempt, ("soak",), time.time() + 60.0, "soaking")
            if got is None:
                continue
            _, row = got
            if row.host_time < t_check:
                continue
            t = row.t_ms / 1000.0
            t0 = t if t0 is None else t0
            n += 1
            window.append((t, float(row.temp_c)))
            while window[0][0] < t - window_s:
                window.popleft()
            full = t - t0 >= window_s
            now = time.time()
            if full or now - reported >= SOAK_REPORT_S:
                slope = _slope_per_min(window)
            if full and slope is not None:
                temps = [c for _, c in window]
                soaked = (max(abs(c - q.setpoint_c) for c in temps) <= band
                          and abs(slope) <= slope_max)
            if now - reported >= SOAK_REPORT_S:
                reported = now
                self._publish(Soaking(plateau=q.idx, probe_c=float(row.temp_c),
                                      slope_c_per_min=slope, elapsed_s=t - t0))
            if soaked or t - t0 >= timeout_s:
                break
        self._set_rate(int(round(self.acquisition.rate_hz)))
        temps = [c for _, c in window]
        cls = Soaked if soaked else SoakTimeout
        outcome = cls(plateau=q.idx, key=q.key, setpoint_c=q.setpoint_c, soaked=soaked,
                      soak_s=0.0 if t0 is None else t - t0, readings=n,
                      slope_c_per_min=slope, first_c=temps[0], last_c=temps[-1],
                      min_c=min(temps), max_c=max(temps),
                      mean_c=float(np.mean(temps)))
        self._record(outcome)
        return outcome.to_dict()

    # -- ramps ---------------------------------------------------------------------------
    def _ramp_record(self, plateau: int) -> str | None:
        """Where the session's record leaves the ramp of `plateau`: None (not started:
        soak first), "done", or the stage a stopped run was in ("up", "hold", "down")."""
        return derived.ramp_state(self.store, self.session_id).get(plateau)

    def _ramp_start(self, q: PlateauRow, resumed_at: str | None) -> None:
        """Write the ramp limit, the setpoint of the schedule's stage and mode auto; a ramp
        resumed in its hold goes back to to_c first and holds in full."""
        assert self.ramp is not None and self.chamber is not None
        spec = self.ramp
        stage = "up" if resumed_at in (None, "hold") else resumed_at
        self._sched, self._ramp_plateau = RampSchedule(spec, stage), q.idx
        self._ramp_t0_ms, self._ramp_visits, self._ramp_temps = None, 0, []
        self._last_visit = None
        self._chamber_used = True
        self._set_rate(int(round(self.acquisition.rate_hz)))
        before = self._limit_before(q, resumed_at)
        self.chamber.set_ramp(spec.rate_c_per_min)
        self._ramp_limit_back = before
        self.chamber.set_setpoint(self._sched.target_c)
        self.chamber.set_mode("auto")
        self._record(RampStarted(plateau=q.idx, key=q.key, from_c=spec.from_c, to_c=spec.to_c,
                                 rate_c_per_min=spec.rate_c_per_min, hold_min=spec.hold_min,
                                 down_to_c=spec.down_to_c, readings=spec.readings,
                                 rate_hz=self.acquisition.rate_hz, stage=stage,
                                 resumed=resumed_at is not None,
                                 limit_before_c_per_min=before))

    def _limit_before(self, q: PlateauRow, resumed_at: str | None) -> float | None:
        """The lab's ramp limit, which the ramp's own replaces until it is over: read from
        the controller on a first start, from the first start's record on a resume."""
        assert self.chamber is not None
        if resumed_at is not None:
            return derived.ramp_limit_before(self.store, self.session_id, q.idx)
        try:
            return float(self.chamber.settings().ramp_c_min)
        except Exception as exc:  # the ramp still runs; the limit is then left as it is
            log.warning("could not read the chamber's ramp limit: %s", exc)
            return None

    def _limit_back(self, exc: BaseException | None = None) -> None:
        """Write the lab's ramp limit back after a ramp (not to a controller gone silent),
        so later soaks, and the next session's, ramp as the bench file's estimate says."""
        from drivers.errors import ChamberHeartbeatFrozen, ChamberNoResponse

        v, self._ramp_limit_back = self._ramp_limit_back, None
        if v is None or self.chamber is None:
            return
        if isinstance(exc, ChamberNoResponse | ChamberHeartbeatFrozen):
            log.warning("the chamber's ramp limit is left at the ramp's; it was %g deg C/min",
                        v)
            return
        try:
            self.chamber.set_ramp(v)
        except Exception as err:
            log.warning("could not write the chamber's ramp limit back to %g deg C/min: %s",
                        v, err)

    def _ramp_bench_s(self) -> float:
        """Bench seconds (the probe's clock) since this segment's ramp started."""
        assert self._recorder is not None
        now = self._recorder.last_t_ms
        if now is None:
            return 0.0
        if self._ramp_t0_ms is None:
            self._ramp_t0_ms = now
        return (now - self._ramp_t0_ms) / 1000.0

    def _ramp_over(self) -> bool:
        """Before each visit: poll the chamber, move the schedule on (a new setpoint going
        down), and say whether the ramp is over (and every ramp entry visited)."""
        assert self._sched is not None and self.chamber is not None
        assert self._recorder is not None and self.ramp is not None
        # the poll every CHAMBER_POLL_S (a fault raises: the table stops, the heater is made
        # safe); the schedule reads its working setpoint, no extra request per visit
        self._check_recorder()
        st = self._chamber_status
        if st is None:
            st = self._chamber_status = self.chamber.check()
        bench = self._ramp_bench_s()
        if self._recorder.last_temp_c is not None:
            self._ramp_temps.append(float(self._recorder.last_temp_c))
        entered = self._sched.advance(st.working_setpoint_c, bench)
        for stage in entered:
            if stage == "down":
                assert self.ramp.down_to_c is not None
                self.chamber.set_setpoint(self.ramp.down_to_c)
            if stage != "done":
                self._record(RampStage(plateau=self._ramp_plateau, stage=stage,
                                       working_setpoint_c=st.working_setpoint_c,
                                       bench_s=bench, visits=self._ramp_visits))
        if entered:
            self._progress()
        if self._sched.overdue(bench):
            raise RunFailed(
                f"the chamber's working setpoint is at {st.working_setpoint_c:g} deg C "
                f"after {bench / 60:.1f} min of the ramp's stage {self._sched.stage!r} "
                f"(planned {self._sched.planned_s() / 60:.1f} min to "
                f"{self._sched.target_c:g} deg C): the chamber does not follow its ramp")
        return self._sched.done and self._ramp_visited >= self._ramp_entries

    def _visit_record(self, entry: PlanEntry) -> dict[str, Any]:
        """What a ramp visit adds to its attempt's settle data: the schedule's stage and the
        visit's number in this run segment (nothing for any other entry)."""
        if self._sched is None or entry.idx not in self._ramp_entries:
            return {}
        self._ramp_visits += 1
        self._ramp_visited.add(entry.idx)
        return {"ramp": {"stage": self._sched.stage, "visit": self._ramp_visits}}

    def _ramp_end(self, q: PlateauRow) -> None:
        """The schedule is over: record it done (a resumed run will not tour again)."""
        temps = self._ramp_temps
        self._record(RampDone(plateau=q.idx, key=q.key, visits=self._ramp_visits,
                              bench_s=self._ramp_bench_s(),
                              min_c=min(temps) if temps else None,
                              max_c=max(temps) if temps else None))
        self._sched, self._ramp_left_at = None, None
        self._limit_back()
        self._progress()

    def _set_rate(self, hz: int) -> None:
        """Set the probe's stream rate (a probe that cannot keeps its rate)."""
        set_rate = getattr(self.probe, "set_rate", None)
        if set_rate is not None:
            set_rate(hz)

    def _safe_stop_table(self) -> None:
        try:
            self.turntable.stop()
        except Exception as exc:
            log.warning("could not stop the turntable: %s", exc)

    def _checkpoint(self, entry: PlanEntry) -> None:
        if self._abort.is_set():
            raise Aborted("aborted by the operator")
        if self._pause.is_set():
            self._record(Paused(before=entry.idx))
            while not self._resume.wait(0.05):
                self._check_recorder()
            if self._abort.is_set():
                raise Aborted("aborted by the operator")
            self._record(Resumed(before=entry.idx))
            self._last_done = None  # the pause is not an attitude's time

    def _settle(self, rule: SettleRule) -> dict[str, Any]:
        assert self._recorder is not None and self._attempt is not None
        t_in = self._recorder.phase(self._attempt, "settle")
        self._publish(SettleDwell(dwell_s=rule.dwell_s))
        self._interruptible_sleep(rule.dwell_s)
        t_check = time.time()
        deadline = t_check + rule.timeout_s
        window: deque[ReadingRow] = deque(maxlen=rule.window)
        mag_spread = acc_spread = float("inf")
        stable = False
        while True:
            got = self._next_stored(self._attempt, ("settle",), deadline, "settling")
            if got is None:
                break
            _, row = got
            if row.host_time < t_check:
                continue  # still in the dwell
            window.append(row)
            if len(window) == rule.window:
                mag = np.array([r.mag for r in window])
                acc = np.array([r.acc for r in window])
                mag_spread = float(np.ptp(mag, axis=0).max())
                acc_spread = float(np.ptp(acc, axis=0).max())
                stable = mag_spread <= rule.mag_spread_nt and acc_spread <= rule.acc_spread_ms2
                self._publish(Settled(stable=stable, mag_spread_nt=mag_spread,
                                      acc_spread_ms2=acc_spread))
                if stable:
                    break
        outcome = SettleTimeout(dwell_s=rule.dwell_s, stable=stable,
                                settle_s=time.time() - t_in, window=rule.window,
                                mag_spread_nt=_finite(mag_spread),
                                acc_spread_ms2=_finite(acc_spread))
        if not stable:
            self._record(outcome)
        return outcome.to_dict()  # stored with the attempt, stable or not

    def _acquire(self, acq: Acquisition) -> tuple[int, int, int]:
        assert self._recorder is not None and self._attempt is not None
        stats = getattr(self.probe, "stats", None)
        lost0 = getattr(stats, "lost_frames", 0)
        bad0 = getattr(stats, "checksum_errors", 0)
        t0 = self._recorder.phase(self._attempt, "acquire")
        self._publish(Acquiring(readings=acq.readings, seconds=acq.seconds))
        expected = acq.duration_s()
        deadline = t0 + 2.0 * expected + self.silence_s + 1.0
        ids: list[int] = []
        while True:
            if acq.seconds is not None and time.time() >= t0 + acq.seconds:
                break
            got = self._next_stored(self._attempt, ("acquire",), deadline, "acquiring")
            if got is None:
                raise RunFailed(f"acquisition took longer than {deadline - t0:.1f} s "
                                f"({len(ids)} readings)")
            rid, row = got
            if acq.seconds is not None and row.host_time >= t0 + acq.seconds:
                break
            ids.append(rid)
            if acq.readings is not None and len(ids) >= acq.readings:
                break
        if not ids:
            raise RunFailed("no readings acquired")
        # frames the probe's counter says were lost or corrupted while acquiring
        self._acq_quality = {"lost_frames": getattr(stats, "lost_frames", 0) - lost0,
                             "checksum_errors": getattr(stats, "checksum_errors", 0) - bad0}
        return ids[0], ids[-1], len(ids)


def _finite(x: float) -> float | None:
    return x if np.isfinite(x) else None


def _slope_per_min(window: Sequence[tuple[float, float]]) -> float | None:
    """The least-squares slope of (seconds, deg C) pairs in deg C per minute (None: too
    few points or no time span)."""
    if len(window) < 3:
        return None
    t = np.array([w[0] for w in window])
    c = np.array([w[1] for w in window])
    dt = t - t.mean()
    denom = float(dt @ dt)
    if denom <= 0:
        return None
    return float(dt @ (c - c.mean()) / denom * 60.0)
