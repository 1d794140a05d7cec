"""What the live plot keeps of the reference magnetometer: its field variation and the
spells when the field was disturbed.

Pure numpy, no Qt, so tests check it on its own. The variation arrives a few times a second
(`procedures.events.ReferenceReading`, NED nT since the segment's first frame); the ring
keeps it with its magnitude |Δ| (how far the field has moved, in any direction). The
disturbed spells come two ways: live, from each reading's `disturbed` flag, and as the
engine reports them (`FieldDisturbed`, start and end host times). The engine's word is
the record; the live flag only fills in a spell the engine has not reported yet.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.gui.ring_buffer import SlidingRing

#: rows of the variation ring: the NED components and the magnitude of the variation
VARIATION_CHANNELS: tuple[str, ...] = ("north", "east", "down", "|Δ|")
#: the most disturbed spells kept (a storm can make many short ones); the oldest go first
MAX_SPANS = 2000


class VariationRing(SlidingRing):
    """The last `capacity` reference readings: host time (s) and N, E, D, |Δ| (nT)."""

    _v: NDArray[np.float64]

    def __init__(self, capacity: int) -> None:
        super().__init__(capacity, len(VARIATION_CHANNELS), np.float64)

    def extend(self, t: ArrayLike, ned: ArrayLike) -> None:
        """Append n readings in time order: times (n,) s, variation (n, 3) NED nT."""
        t_arr = np.asarray(t, dtype=np.float64).reshape(-1)
        v_arr = np.asarray(ned, dtype=np.float64).reshape(-1, 3)
        n = t_arr.shape[0]
        if v_arr.shape[0] != n:
            raise ValueError("t and ned must have the same number of rows")
        if n == 0:
            return
        if n > self.capacity:
            t_arr, v_arr = t_arr[-self.capacity :], v_arr[-self.capacity :]
        s = self._claim(t_arr)
        self._v[0:3, s] = v_arr.T
        self._v[3, s] = np.sqrt(np.einsum("ij,ij->i", v_arr, v_arr))

    def window(self, t_from: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Readings at or after host time `t_from`: (t (n,), values (4, n)), views."""
        t = self._t[self._start : self._end]
        i = int(np.searchsorted(t, t_from, side="left"))
        return t[i:], self._v[:, self._start + i : self._end]


class DisturbedSpans:
    """Spells of disturbed field in host time, reported and live, merged for drawing."""

    def __init__(self) -> None:
        self._reported: list[tuple[float, float | None]] = []
        self._live_start: float | None = None  # a live spell still open
        self._live: list[tuple[float, float]] = []  # live spells closed, not yet reported
        self.latest = -math.inf  # host time of the newest reading heard
        self.version = 0  # changes whenever the spans drawn would change

    def clear(self) -> None:
        """Forget every spell (a new run)."""
        self._reported.clear()
        self._live.clear()
        self._live_start = None
        self.latest = -math.inf
        self.version += 1

    def live(self, host_time: float, disturbed: bool) -> None:
        """A reference reading: its time and whether the field was disturbed then."""
        self.latest = max(self.latest, host_time)
        if disturbed:
            if self._live_start is None:
                self._live_start = host_time
            self.version += 1  # an open spell grows with each reading
        elif self._live_start is not None:
            self._live.append((self._live_start, host_time))
            self._live_start = None
            self.version += 1
        del self._live[:-MAX_SPANS]

    def report(self, start: float, end: float | None) -> None:
        """A spell the engine reported (`FieldDisturbed`); end None: still disturbed."""
        self._reported.append((start, end))
        del self._reported[:-MAX_SPANS]
        # the record replaces the live spells it covers
        stop = math.inf if end is None else end
        self._live = [(a, b) for a, b in self._live if not (start <= a and b <= stop)]
        self.version += 1

    def spans(self) -> list[tuple[float, float]]:
        """Every spell as (start, end) host times, sorted, overlapping ones merged; a spell
        still open ends at the newest reading."""
        latest = self.latest
        raw = [(a, latest if b is None else b) for a, b in self._reported] + self._live
        if self._live_start is not None:
            raw.append((self._live_start, latest))
        raw = [(a, max(a, b)) for a, b in raw]
        raw.sort()
        merged: list[tuple[float, float]] = []
        for a, b in raw:
            if merged and a <= merged[-1][1]:
                merged[-1] = (merged[-1][0], max(merged[-1][1], b))
            else:
                merged.append((a, b))
        return merged
