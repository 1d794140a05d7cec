"""A rolling buffer of probe readings and min/max (peak-preserving) decimation.

Pure numpy, no Qt: the live plot draws from it, and tests check it on its own.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Rows of the value array: mx my mz |T| ax ay az |g|
CHANNELS: tuple[str, ...] = ("mx", "my", "mz", "|T|", "ax", "ay", "az", "|g|")


class SlidingRing:
    """The last `capacity` rows of host time (s) and `channels` values, for a ring that
    fills its value rows itself (`_claim`).

    Stored channel-major in a buffer twice the capacity that slides back once it fills
    (one copy per `capacity` readings), so any window is a contiguous view: no copy
    per frame, and per-channel reductions run on contiguous memory.
    """

    def __init__(self, capacity: int, channels: int, dtype: type[np.floating]) -> None:
        if capacity < 2:
            raise ValueError("capacity must be at least 2")
        self.capacity = int(capacity)
        self._t = np.zeros(2 * self.capacity, dtype=np.float64)
        self._v = np.zeros((channels, 2 * self.capacity), dtype=dtype)
        self._start = 0
        self._end = 0

    def __len__(self) -> int:
        return self._end - self._start

    def clear(self) -> None:
        """Forget every reading."""
        self._start = self._end = 0

    def _claim(self, t: NDArray[np.float64]) -> slice:
        """Append the times `t` (at most `capacity`, in time order) and return the columns
        of the value rows the caller fills for them."""
        n = t.shape[0]
        if self._end + n > self._t.shape[0]:
            keep = min(len(self), self.capacity - n)
            src = slice(self._end - keep, self._end)
            self._t[:keep] = self._t[src]
            self._v[:, :keep] = self._v[:, src]
            self._start, self._end = 0, keep
        s = slice(self._end, self._end + n)
        self._t[s] = t
        self._end += n
        self._start = max(self._start, self._end - self.capacity)
        return s

    def latest_time(self) -> float | None:
        """Host time of the newest reading, None when empty."""
        return float(self._t[self._end - 1]) if self._end > self._start else None


class ReadingRing(SlidingRing):
    """The last `capacity` readings: host time (s) and 8 channels (mag, |T|, acc, |g|)."""

    _v: NDArray[np.float32]

    def __init__(self, capacity: int) -> None:
        # float32 keeps 7 significant digits, more than a screen shows, at half the memory
        super().__init__(capacity, len(CHANNELS), np.float32)
        self.total = 0  # readings ever appended

    def clear(self) -> None:
        """Forget every reading."""
        super().clear()
        self.total = 0

    def extend(self, t: ArrayLike, mag: ArrayLike, acc: ArrayLike) -> None:
        """Append n readings in time order: times (n,) s, mag (n,3) nT, acc (n,3) m/s^2."""
        t_arr = np.asarray(t, dtype=np.float64).reshape(-1)
        mag_arr = np.asarray(mag, dtype=np.float64).reshape(-1, 3)
        acc_arr = np.asarray(acc, dtype=np.float64).reshape(-1, 3)
        n = t_arr.shape[0]
        if mag_arr.shape[0] != n or acc_arr.shape[0] != n:
            raise ValueError("t, mag and acc must have the same number of rows")
        if n == 0:
            return
        self.total += n
        if n > self.capacity:  # only the newest `capacity` can survive
            t_arr, mag_arr, acc_arr = (a[-self.capacity :] for a in (t_arr, mag_arr, acc_arr))
        s = self._claim(t_arr)
        self._v[0:3, s] = mag_arr.T
        self._v[3, s] = np.sqrt(np.einsum("ij,ij->i", mag_arr, mag_arr))
        self._v[4:7, s] = acc_arr.T
        self._v[7, s] = np.sqrt(np.einsum("ij,ij->i", acc_arr, acc_arr))

    def all(self) -> tuple[NDArray[np.float64], NDArray[np.float32]]:
        """Every kept reading: (t (n,), values (8, n)), views into the buffer."""
        return self._t[self._start : self._end], self._v[:, self._start : self._end]

    def window(self, seconds: float) -> tuple[NDArray[np.float64], NDArray[np.float32]]:
        """Readings of the last `seconds` up to the newest one: (t (n,), values (8, n))."""
        t, v = self.all()
        if t.shape[0] == 0:
            return t, v
        i = int(np.searchsorted(t, t[-1] - seconds, side="left"))
        return t[i:], v[:, i:]


def peak_decimate(
    t: NDArray[np.floating], v: NDArray[np.floating], bins: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Min and max of each of about `bins` equal runs of readings, 2 points per run.

    v is (k, n): k channels over the n times of t. Every extreme of every run survives,
    so a one-reading spike stays on screen however long the window. Inputs of at most
    2*bins readings come back unchanged (as float64).
    """
    v2 = np.atleast_2d(v)
    n = t.shape[0]
    if bins < 1 or n <= 2 * bins:
        return np.asarray(t, dtype=np.float64), v2.astype(np.float64)
    per = -(-n // bins)  # ceil: full runs of `per` readings and one shorter last run
    full = n // per
    k = v2.shape[0]
    body = v2[:, : full * per].reshape(k, full, per)
    lo, hi = body.min(axis=2), body.max(axis=2)
    first = np.arange(full) * per
    last = first + per - 1
    if full * per < n:
        tail = v2[:, full * per :]
        lo = np.hstack((lo, tail.min(axis=1, keepdims=True)))
        hi = np.hstack((hi, tail.max(axis=1, keepdims=True)))
        first = np.append(first, full * per)
        last = np.append(last, n - 1)
    m = lo.shape[1]
    v_out = np.empty((k, 2 * m), dtype=np.float64)
    v_out[:, 0::2], v_out[:, 1::2] = lo, hi
    t64 = np.asarray(t, dtype=np.float64)
    t_out = np.empty(2 * m, dtype=np.float64)
    t_out[0::2], t_out[1::2] = t64[first], t64[last]
    return t_out, v_out
