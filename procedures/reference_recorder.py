"""The reference magnetometer in a run: a thread that stores its frames as they come and
watches the field they show (issue 12).

The recorder drains the reference driver's `samples` queue every BATCH_S and commits the
frames to the store in one transaction (`add_reference_samples`): the reference runs at
10-50 Hz, so a kill loses at most a batch. Every STATUS_EVERY_S, and when it closes, it
stores the line's health and clock (`ReferenceStatusRow`: the clock offset over this
segment's frames, drivers.clock_offset, and the driver's counters).

While recording it tells listeners what the field does, at most READING_HZ times a
second (`ReferenceReading`: the variation in NED since the segment's first frame, its
rate), and records a `FieldDisturbed` event for each spell when the rate exceeds the
bench's limit. The rate is `calibration.disturbance.window_rate`, the least-squares slope
of the NED field over the last RATE_WINDOW_S of frames on the reference's own clock
(`trailing_rates` gives it at any time from the stored frames): consecutive frames at
50 Hz with 0.05 nT of sensor noise already differ by more than 2 nT/s, a slope over one
second does not.

A reference whose total field disagrees with the bench's stated total by more than the
bench's `field_limit_nt` is a fault (`ReferenceFieldError`), raised, like the driver's own
faults, in the engine's thread by `check()`.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from calibration.disturbance import MIN_RATE_FRAMES, RATE_WINDOW_S, window_rate
from drivers.clock_offset import ClockOffsetTracker
from procedures.errors import RunFailed
from procedures.events import Event, FieldDisturbed, ReferenceReading
from procedures.reference_setup import ReferenceSetup
from procedures.store import Store
from procedures.store.rows import ReferenceRow, ReferenceStatusRow

#: How often the frames received are committed, wall seconds.
BATCH_S = 0.2
#: How often the line's status (clock offset, counters) is stored, wall seconds.
STATUS_EVERY_S = 5.0
#: The most ReferenceReading events a second (the live plot needs no more).
READING_HZ = 5.0


class RefmagLike(Protocol):
    """The reference calls the engine makes (drivers.refmag.Refmag); frames arrive on
    `samples`, faults the reader noticed are raised by `check()`."""

    samples: queue.Queue[Any]

    def start(self) -> Any: ...

    def stop(self) -> Any: ...

    def check(self) -> Any: ...


class ReferenceFieldError(RunFailed):
    """The reference's total field disagrees with the bench's stated total field."""


def field_disagreement(total_nt: float, bench_total_nt: float, limit_nt: float,
                       frames: int, where: str) -> str | None:
    """None if the reference's total field (median of `frames`) is within `limit_nt` of the
    bench's stated total, else one line naming both values, the limit and what to check."""
    diff = total_nt - bench_total_nt
    if abs(diff) <= limit_nt:
        return None
    return (f"the reference magnetometer measures a total field of {total_nt:.0f} nT "
            f"(median of {frames} frames), the bench states {bench_total_nt:.0f} nT ({where}): "
            f"{abs(diff):.0f} nT apart, beyond the limit of {limit_nt:g} nT ([reference] "
            f"field_limit_nt); check the bench file's [field], and that nothing magnetic "
            f"has been put near the reference")


def total_field_nt(rows: Sequence[Any]) -> float:
    """The median total field (nT) of frames (anything with `field_nt`)."""
    return float(np.median(np.linalg.norm(np.array([r.field_nt for r in rows]), axis=1)))


class ReferenceRecorder(threading.Thread):
    """Drains a reference's frames into the store for one run segment of a session."""

    def __init__(self, store: Store, session_id: int, reference: RefmagLike,
                 setup: ReferenceSetup, publish: Callable[[Event], None],
                 record: Callable[[Event], None], bench_total_nt: float | None = None,
                 bench_field_source: str = "[field] of the bench file") -> None:
        super().__init__(name="magbench-reference", daemon=True)
        self.store = store
        self.session_id = session_id
        self.reference = reference
        self.setup = setup
        self.publish = publish
        self.record = record
        self.bench_total_nt = bench_total_nt
        self.bench_field_source = bench_field_source
        self.rot = setup.to_ned()
        self.error: BaseException | None = None   # the store failed: a dead recorder
        self.fault: ReferenceFieldError | None = None
        self.frames = 0                           # stored in this segment
        self._halt = threading.Event()
        # the clock offset over this segment's frames, kept running (not re-estimated
        # over every frame at each status)
        self._clock = ClockOffsetTracker()
        self._origin: NDArray[np.float64] | None = None
        self._window: deque[tuple[float, NDArray[np.float64]]] = deque()
        self._published = 0.0
        self._status_at = time.monotonic()
        # the spell in progress: (start host time, largest rate)
        self._spell: tuple[float, float] | None = None

    # -- the engine's side --------------------------------------------------------------
    def check(self) -> None:
        """Raise what went wrong: the store failed, the field disagrees with the bench's,
        or the driver's own fault (silence, garbage, a lost line)."""
        if self.error is not None:
            raise self.error
        if self.fault is not None:
            raise self.fault
        self.reference.check()

    def close(self) -> None:
        """Store the frames still queued, the last status and an unfinished spell."""
        self._halt.set()
        if self.is_alive():
            self.join(timeout=10)
        else:  # never started (or died): what is queued is still kept
            with contextlib.suppress(Exception):
                self._drain()
        with contextlib.suppress(Exception):
            self._store_status()
        if self._spell is not None:
            start, peak = self._spell
            self._spell = None
            with contextlib.suppress(Exception):
                self.record(FieldDisturbed(start_host_time=start, end_host_time=None,
                                           max_rate_nt_per_s=peak,
                                           limit_nt_per_s=self.setup.rate_limit_nt_per_s))

    # -- the thread ---------------------------------------------------------------------
    def run(self) -> None:
        try:
            while not self._halt.wait(BATCH_S):
                self._drain()
                if time.monotonic() - self._status_at >= STATUS_EVERY_S:
                    self._store_status()
            self._drain()
        except BaseException as exc:  # surfaced by the engine as a fault
            self.error = exc

    def _drain(self) -> None:
        batch: list[Any] = []
        with contextlib.suppress(queue.Empty):
            while True:
                batch.append(self.reference.samples.get_nowait())
        if not batch:
            return
        rows = [ReferenceRow(float(s.host_time), int(s.seq), int(s.utc_ms),
                             tuple(float(x) for x in s.field_nt),  # type: ignore[arg-type]
                             float(s.temp_c)) for s in batch]
        self.store.add_reference_samples(self.session_id, rows)
        self.frames += len(rows)
        self._clock.add([r.utc_ms / 1000.0 for r in rows], [r.host_time for r in rows])
        self._watch(rows)

    def _watch(self, rows: Sequence[ReferenceRow]) -> None:
        """The field check, the rate, the disturbed spells and the decimated readings."""
        if self.bench_total_nt is not None and self.fault is None:
            msg = field_disagreement(total_field_nt(rows), self.bench_total_nt,
                                     self.setup.field_limit_nt, len(rows),
                                     self.bench_field_source)
            if msg is not None:
                self.fault = ReferenceFieldError(msg)
        ned = np.array([r.field_nt for r in rows]) @ self.rot.T
        if self._origin is None:
            self._origin = ned[0].copy()
        for r, v in zip(rows, ned, strict=True):
            self._window.append((r.utc_ms / 1000.0, v))
        t_last = self._window[-1][0]
        while (len(self._window) > MIN_RATE_FRAMES
               and self._window[0][0] < t_last - RATE_WINDOW_S):
            self._window.popleft()
        rate = window_rate(np.array([t for t, _ in self._window]),
                           np.array([v for _, v in self._window]))
        # the last frame's arrival: on the host's clock within a frame's latency (~1 ms),
        # also when a simulated world runs the reference's clock faster than the host's
        host_t = rows[-1].host_time
        limit = self.setup.rate_limit_nt_per_s
        disturbed = rate is not None and rate > limit
        if disturbed:
            assert rate is not None
            start, peak = self._spell or (host_t, 0.0)
            self._spell = (start, max(peak, rate))
        elif self._spell is not None:
            start, peak = self._spell
            self._spell = None
            self.record(FieldDisturbed(start_host_time=start, end_host_time=host_t,
                                       max_rate_nt_per_s=peak, limit_nt_per_s=limit))
        now = time.monotonic()
        if now - self._published >= 1.0 / READING_HZ:
            self._published = now
            self.publish(ReferenceReading(
                host_time=host_t, variation_nt=[float(x) for x in ned[-1] - self._origin],
                rate_nt_per_s=0.0 if rate is None else rate, disturbed=disturbed))

    def _store_status(self) -> None:
        self._status_at = time.monotonic()
        offset = median = None
        est = self._clock.estimate()
        if est is not None:
            offset, median = est.offset_s, est.median_latency_s
        st = getattr(self.reference, "stats", None)
        self.store.add_reference_status(self.session_id, ReferenceStatusRow(
            at=time.time(), offset_s=offset, median_latency_s=median,
            frames=int(getattr(st, "frames", self.frames)),
            checksum_errors=int(getattr(st, "checksum_errors", 0)),
            garbage_bytes=int(getattr(st, "garbage_bytes", 0)),
            malformed=int(getattr(st, "malformed", 0)),
            out_of_range=int(getattr(st, "out_of_range", 0)),
            lost_frames=int(getattr(st, "lost_frames", 0)),
            reconnects=int(getattr(st, "reconnects", 0))))
