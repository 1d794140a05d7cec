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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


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


def estimate_clock_offset(stamps_s: Sequence[float], arrivals_s: Sequence[float]
                          ) -> ClockOffset:
    """Offset of the host's clock from the reference's: min(arrival - stamp).

    `stamps_s`: the reference's timestamps (s, its clock; e.g. utc_ms / 1000);
    `arrivals_s`: host arrival times (s, time.time()) of the same frames, in order."""
    if len(stamps_s) != len(arrivals_s):
        raise ValueError(f"estimate_clock_offset: {len(stamps_s)} stamps but "
                         f"{len(arrivals_s)} arrival times")
    if not stamps_s:
        raise ValueError("estimate_clock_offset: no frames")
    d = sorted(a - s for s, a in zip(stamps_s, arrivals_s, strict=True))
    if not all(math.isfinite(x) for x in d):
        raise ValueError("estimate_clock_offset: a stamp or arrival time is not finite")
    offset = d[0]
    mid = len(d) // 2
    median = d[mid] if len(d) % 2 else 0.5 * (d[mid - 1] + d[mid])
    return ClockOffset(offset_s=offset, median_latency_s=median - offset, n=len(d))
