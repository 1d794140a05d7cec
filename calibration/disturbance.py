"""Disturbed readings: those taken while the reference field changed faster than a limit.

The rate is the magnitude of the field's vector rate of change (nT/s) between consecutive
reference samples; a reading's rate is the largest over the reference intervals within
``window_s / 2`` of its time (at least the interval it falls in), so a step between two
reference samples flags the readings beside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.errors import CalibrationInputError
from calibration.readings import Readings
from calibration.reference import FieldReference
from calibration.result import CalibrationResult
from calibration.verify import Verification, verify

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class Disturbance:
    """Per reading: ``rate_nt_s`` (nT/s) and ``flagged`` (rate above ``limit_nt_s``)."""

    rate_nt_s: FloatArray
    flagged: BoolArray
    limit_nt_s: float

    @property
    def n_flagged(self) -> int:
        return int(np.count_nonzero(self.flagged))


def _times(t: ArrayLike, name: str) -> FloatArray:
    a = np.asarray(t, dtype=float).reshape(-1)
    if not np.all(np.isfinite(a)):
        raise CalibrationInputError(f"disturbance: {name} has non-finite values")
    return a


def field_rates(ref_time_s: ArrayLike, ref_field_nt: ArrayLike) -> FloatArray:
    """|d field / dt| (nT/s) over each interval between consecutive reference samples."""
    t = _times(ref_time_s, "reference times")
    f = np.asarray(ref_field_nt, dtype=float)
    if f.shape != (t.size, 3):
        raise CalibrationInputError(
            f"disturbance: reference field has shape {f.shape}, expected {(t.size, 3)}"
        )
    if not np.all(np.isfinite(f)):
        raise CalibrationInputError("disturbance: reference field has non-finite values")
    if t.size < 2:
        raise CalibrationInputError("disturbance: the reference needs two or more samples")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise CalibrationInputError(
            f"disturbance: reference sample {k}: time {t[k]} s does not follow {t[k - 1]} s "
            "(expected strictly increasing times)"
        )
    return np.asarray(np.linalg.norm(np.diff(f, axis=0), axis=1) / dt, dtype=np.float64)


def flag_disturbed(
    reading_time_s: ArrayLike,
    ref_time_s: ArrayLike,
    ref_field_nt: ArrayLike,
    limit_nt_s: float,
    window_s: float = 0.0,
) -> Disturbance:
    """Flag readings (at ``reading_time_s``, the reference's clock) taken while the
    reference field (times (k,), field (k, 3) nT) changed faster than ``limit_nt_s``."""
    if not (math.isfinite(limit_nt_s) and limit_nt_s > 0):
        raise CalibrationInputError(
            f"disturbance: limit_nt_s: expected a positive rate in nT/s, got {limit_nt_s}"
        )
    if not (math.isfinite(window_s) and window_s >= 0):
        raise CalibrationInputError(
            f"disturbance: window_s: expected a duration >= 0 s, got {window_s}"
        )
    rates = field_rates(ref_time_s, ref_field_nt)
    t = _times(ref_time_s, "reference times")
    tr = _times(reading_time_s, "reading times")
    outside = np.flatnonzero((tr < t[0]) | (tr > t[-1]))
    if outside.size:
        k = int(outside[0])
        raise CalibrationInputError(
            f"disturbance: reading {k} at {tr[k]} s lies outside the reference's "
            f"{t[0]} to {t[-1]} s"
        )
    half = window_s / 2.0
    # Intervals [t_j, t_j+1] that overlap [tr - half, tr + half].
    lo = np.clip(np.searchsorted(t, tr - half, side="right") - 1, 0, rates.size - 1)
    hi = np.clip(np.searchsorted(t, tr + half, side="left") - 1, 0, rates.size - 1)
    hi = np.maximum(hi, lo)
    # Running maximum over each [lo, hi] by a sparse table (log2 levels).
    table = [rates]
    while (1 << len(table)) <= rates.size:
        prev, step = table[-1], 1 << (len(table) - 1)
        table.append(np.maximum(prev[:-step], prev[step:]))
    span = hi - lo + 1
    level = np.floor(np.log2(span)).astype(np.int64)
    rate = np.empty(tr.size)
    for k in np.unique(level):
        sel = level == k
        a = table[k]
        rate[sel] = np.maximum(a[lo[sel]], a[hi[sel] - (1 << k) + 1])
    return Disturbance(rate, rate > limit_nt_s, float(limit_nt_s))


def verify_undisturbed(
    readings: Readings,
    result: CalibrationResult,
    disturbance: Disturbance,
    reference: FieldReference | None = None,
    plateau: ArrayLike | None = None,
) -> Verification:
    """`calibration.verify.verify` over the readings not flagged; refuses when none are left."""
    if disturbance.flagged.shape != (len(readings),):
        raise CalibrationInputError(
            f"disturbance: {disturbance.flagged.size} flags for {len(readings)} readings"
        )
    keep = ~disturbance.flagged
    if not np.any(keep):
        raise CalibrationInputError(
            f"disturbance: every reading changed faster than {disturbance.limit_nt_s:g} nT/s; "
            "nothing left to verify"
        )
    lab = None if plateau is None else np.asarray(plateau).reshape(-1)[keep]
    return verify(readings.subset(keep), result, reference, lab)


#: The span (s) the live field rate is fitted over (`window_rate`): between consecutive
#: frames at 10-50 Hz the sensor's 0.05 nT of noise alone reaches 2-15 nT/s, a
#: least-squares slope over one second of frames stays below 0.3 nT/s.
RATE_WINDOW_S = 1.0
#: ... and over at least this many frames, so a reference slower than 3 Hz has a rate too
MIN_RATE_FRAMES = 3


def window_rate(t_s: FloatArray, field_nt: FloatArray) -> float | None:
    """|least-squares slope| (nT/s) of a field (k, 3) over the times (k,); None: too few."""
    if t_s.size < 3:
        return None
    dt = t_s - t_s.mean()
    denom = float(dt @ dt)
    if denom <= 0:
        return None
    slope = dt @ (field_nt - field_nt.mean(axis=0)) / denom
    return float(np.linalg.norm(slope))


def windowed_rates(
    at_s: ArrayLike, ref_time_s: ArrayLike, ref_field_nt: ArrayLike,
    window_s: float = RATE_WINDOW_S, centred: bool = False,
) -> FloatArray:
    """`window_rate` at each time of ``at_s`` over the reference samples of a window of
    ``window_s``: the one ending there (``centred`` False: what the live display could
    know then) or the one centred there (an analysis after the run may look ahead, so a
    reading between two frames around a step is disturbed), and at least MIN_RATE_FRAMES
    frames (centred: two on each side); NaN where there are fewer."""
    t = _times(ref_time_s, "reference times")
    f = np.asarray(ref_field_nt, dtype=float).reshape(t.size, 3)
    at = _times(at_s, "times")
    ahead = window_s / 2 if centred else 0.0
    lo = np.searchsorted(t, at - (window_s - ahead), side="left")
    hi = np.searchsorted(t, at + ahead, side="right")
    if centred:  # at least the two frames on each side
        i = np.searchsorted(t, at, side="right")
        lo = np.minimum(lo, np.maximum(i - 2, 0))
        hi = np.maximum(hi, np.minimum(i + 2, t.size))
    else:
        lo = np.minimum(lo, np.maximum(hi - MIN_RATE_FRAMES, 0))
    out = np.full(at.size, np.nan)
    for k in range(at.size):
        r = window_rate(t[lo[k]:hi[k]], f[lo[k]:hi[k]])
        if r is not None:
            out[k] = r
    return out


def trailing_rates(
    at_s: ArrayLike, ref_time_s: ArrayLike, ref_field_nt: ArrayLike,
    window_s: float = RATE_WINDOW_S,
) -> FloatArray:
    """The live rate at each time of ``at_s``: `windowed_rates` over the window ending
    there."""
    return windowed_rates(at_s, ref_time_s, ref_field_nt, window_s, centred=False)
