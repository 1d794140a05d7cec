"""The reference magnetometer's clock against the host's: a pure function, usable by
procedures/ to put reference samples on the host's time line.

A frame stamped `stamp` (reference clock, s) arrives at host time
`arrival = stamp + offset + latency`, with latency >= 0 (serial line, OS, reader thread)
and varying from frame to frame. The latency's lower bound is nearly constant (the line
time of one frame plus the least scheduling delay), so the lower envelope of
`arrival - stamp`, its minimum, estimates the offset to within that bound: a few ms on a
pty or a USB adapter at 115200 baud. The median tells how late frames usually are.

offset = host clock - reference clock: a reference stamp t_ref is host time
t_ref + offset_s.

In numpy: a run's recorder estimates it every few seconds over all its frames so far
(1.8 M in a long run). `ClockOffsetTracker` keeps the minimum running, over each new
batch only; the median has no such running form, so it keeps `arrival - stamp` in one
float64 buffer (8 bytes a frame) and takes it by a partition (O(n), no sort).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class ClockOffset:
    """Host minus reference clock (s, lower envelope), the median excess latency above it
    (s), and how many frames it rests on."""

    offset_s: float
    median_latency_s: float
    n: int

    def to_host(self, stamp_s: float) -> float:
        """A reference timestamp (s) on the host's clock."""
        return stamp_s + self.offset_s


def _excess(stamps_s: ArrayLike, arrivals_s: ArrayLike) -> NDArray[np.float64]:
    """arrival - stamp (s) of each frame, refused if the lengths differ or one is not
    finite."""
    s = np.asarray(stamps_s, dtype=np.float64).reshape(-1)
    a = np.asarray(arrivals_s, dtype=np.float64).reshape(-1)
    if s.size != a.size:
        raise ValueError(f"estimate_clock_offset: {s.size} stamps but "
                         f"{a.size} arrival times")
    d = a - s
    if not np.isfinite(d).all():
        raise ValueError("estimate_clock_offset: a stamp or arrival time is not finite")
    return d


def _of(d: NDArray[np.float64], offset: float) -> ClockOffset:
    return ClockOffset(offset_s=offset, median_latency_s=float(np.median(d)) - offset,
                       n=int(d.size))


def estimate_clock_offset(stamps_s: ArrayLike, arrivals_s: ArrayLike) -> ClockOffset:
    """Offset of the host's clock from the reference's: min(arrival - stamp).

    `stamps_s`: the reference's timestamps (s, its clock; e.g. utc_ms / 1000);
    `arrivals_s`: host arrival times (s, time.time()) of the same frames, in order
    (sequences or arrays)."""
    d = _excess(stamps_s, arrivals_s)
    if d.size == 0:
        raise ValueError("estimate_clock_offset: no frames")
    return _of(d, float(d.min()))


class ClockOffsetTracker:
    """`estimate_clock_offset` over all frames added so far, fed batch by batch: the
    minimum is kept running; the differences are kept for the median."""

    def __init__(self) -> None:
        self._d = np.empty(1024, dtype=np.float64)
        self._n = 0
        self._min = np.inf

    def add(self, stamps_s: ArrayLike, arrivals_s: ArrayLike) -> None:
        """Add a batch of frames (the estimator's arguments); a refused batch adds none."""
        d = _excess(stamps_s, arrivals_s)
        if d.size == 0:
            return
        need = self._n + d.size
        if need > self._d.size:  # doubling: amortised O(1) a frame
            grown = np.empty(max(need, 2 * self._d.size), dtype=np.float64)
            grown[:self._n] = self._d[:self._n]
            self._d = grown
        self._d[self._n:need] = d
        self._n = need
        self._min = min(self._min, float(d.min()))

    def estimate(self) -> ClockOffset | None:
        """The estimate over every frame added, None before the first."""
        if self._n == 0:
            return None
        return _of(self._d[:self._n], self._min)
