"""The reference magnetometer's record put beside the probe's readings (issue 12).

From a session's stored reference frames (`ReferenceRow`, the reference's own axes and
clock), the line's status rows (the clock offset the recorder found) and the bench's
`ReferenceSetup`:

- each frame is put on the host clock with the clock offset (`ClockOffset.to_host`): the
  last status row's offset (the one over the most frames), else one estimated here from
  the frames' own arrival times (`drivers.clock_offset`);
- its field is rotated to north-east-down (`ReferenceSetup.to_ned`);
- the *variation* is that field minus its ORIGIN, its value at the first covered reading
  from a straight line through the frames of the first `ORIGIN_WINDOW_S` seconds (from
  the frame before that reading): the bench file's site field is taken to hold at the
  start of the run.
  The origin is not a free convention: a constant left in the variation is a change of
  the expected field the fit cannot absorb (an east part turns the field's declination and
  so every azimuth; a median over the whole run put 0.28 deg of azimuth bias into a
  200 nT storm run where the start gave 0.005 deg). A line over a few seconds keeps one
  noisy frame out of it, and a ramp does not shift it (the live plot's variation, since
  the segment's first frame, is the same convention);
- at each probe reading's host time the variation is LINEARLY INTERPOLATED between the two
  frames around it. A reading between two frames further apart than `GAP_PERIODS` frame
  periods (a lost line, a reconnect), or outside the frames' span, is not covered: NaN,
  and the analysis floats the field for it;
- the run's field conditions: the range (max - min) of each NED component and of the
  reference's total field over the frames the readings span, the largest rate of change,
  and the readings taken while the field changed faster than the bench's limit, grouped
  into spans. The rate is the recorder's live estimator, the least-squares slope over a
  second of frames (at least three), centred on the reading instead of ending there
  (`calibration.disturbance.windowed_rates`).

Pure numpy over typed rows: no store, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.clock_offset import ClockOffset, estimate_clock_offset
from procedures.errors import ProceduresInputError
from procedures.reference_setup import ReferenceSetup
from procedures.store.rows import ReferenceRow, ReferenceStatusRow

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: a reading between frames further apart than this many frame periods is not covered
GAP_PERIODS = 5.0
#: where the clock offset came from
CLOCK_FROM_STATUS = "status"
CLOCK_FROM_FRAMES = "frames"
#: the variation's origin: a line through the frames of this many seconds from the start
ORIGIN_WINDOW_S = 5.0
#: what the variation is measured from (stated on the certificate)
ORIGIN_TEXT = (f"field at the first reading (a line through the reference frames of the "
               f"first {ORIGIN_WINDOW_S:g} s; the bench's stated field is taken to hold at "
               "the run's start)")


@dataclass(frozen=True)
class DisturbedSpan:
    """Consecutive readings (in time order) taken while the field changed faster than the
    limit: host times (s) of the first and last, how many, the largest rate (nT/s)."""

    start_host_time: float
    end_host_time: float
    n_readings: int
    max_rate_nt_per_s: float


@dataclass(frozen=True)
class FieldConditions:
    """The field during the run as the reference saw it (nT, nT/s, host times s)."""

    n_frames: int
    start_host_time: float
    end_host_time: float
    range_ned_nt: tuple[float, float, float]  # max - min of north, east, down
    total_range_nt: float  # max - min of the reference's total field
    max_rate_nt_per_s: float  # largest |d field/dt| between consecutive frames
    rate_limit_nt_per_s: float
    frame_period_s: float  # median spacing of the frames
    n_uncovered: int  # readings without a variation (gap or outside the record)
    disturbed: tuple[DisturbedSpan, ...]

    @property
    def n_disturbed(self) -> int:
        return sum(s.n_readings for s in self.disturbed)


@dataclass(frozen=True)
class ReferenceAlignment:
    """Per probe reading (in the order given): the NED variation (nT, NaN where not
    covered), whether covered, the field's rate there (nT/s, NaN where not covered) and
    whether disturbed; with the clock offset used and the run's field conditions."""

    variation_nt: FloatArray  # (n, 3)
    covered: BoolArray  # (n,)
    rate_nt_per_s: FloatArray  # (n,)
    disturbed: BoolArray  # (n,)
    clock: ClockOffset
    clock_source: str  # CLOCK_FROM_STATUS or CLOCK_FROM_FRAMES
    origin_ned_nt: tuple[float, float, float]
    conditions: FieldConditions

    @property
    def told_variation_nt(self) -> FloatArray:
        """The variation a fit is told (n, 3): zero where not covered."""
        return np.where(self.covered[:, None], self.variation_nt, 0.0)


def clock_of(frames: Sequence[ReferenceRow], status: Sequence[ReferenceStatusRow]
             ) -> tuple[ClockOffset, str]:
    """The clock offset to put frames on the host clock: the last status row that has one,
    else the lower envelope of the frames' arrival minus stamp."""
    for s in reversed(status):
        if s.offset_s is not None and math.isfinite(s.offset_s):
            lat = s.median_latency_s if s.median_latency_s is not None else math.nan
            return ClockOffset(float(s.offset_s), float(lat), int(s.frames)), CLOCK_FROM_STATUS
    if not frames:
        raise ProceduresInputError("reference: no frames to estimate the clock offset from")
    try:
        c = estimate_clock_offset(np.fromiter((f.utc_ms for f in frames), np.float64,
                                              len(frames)) / 1000.0,
                                  np.fromiter((f.host_time for f in frames), np.float64,
                                              len(frames)))
    except ValueError as exc:
        raise ProceduresInputError(f"reference: {exc}") from None
    return c, CLOCK_FROM_FRAMES


def frames_on_host(frames: Sequence[ReferenceRow], clock: ClockOffset, setup: ReferenceSetup
                   ) -> tuple[FloatArray, FloatArray]:
    """(host times (k,), NED field (k, 3) nT) of the frames in time order; a frame whose
    stamp repeats an earlier one (a resent frame) is dropped, non-finite ones too."""
    t = np.array([clock.to_host(f.utc_ms / 1000.0) for f in frames], dtype=float)
    f = np.array([f.field_nt for f in frames], dtype=float).reshape(-1, 3)
    ok = np.isfinite(t) & np.all(np.isfinite(f), axis=1)
    t, f = t[ok], f[ok]
    order = np.argsort(t, kind="stable")
    t, f = t[order], f[order]
    keep = np.ones(t.size, dtype=bool)
    keep[1:] = np.diff(t) > 0
    ned = f[keep] @ setup.to_ned().T
    return t[keep], np.asarray(ned, dtype=np.float64)


def covered_mask(t_ref: FloatArray, t: FloatArray, max_gap_s: float) -> BoolArray:
    """Whether each time lies within the frames' span, between frames at most `max_gap_s`
    apart (a time exactly on a frame is covered)."""
    if t_ref.size == 0:
        return np.zeros(t.size, dtype=bool)
    inside = (t >= t_ref[0]) & (t <= t_ref[-1])
    j = np.clip(np.searchsorted(t_ref, t, side="right") - 1, 0, max(t_ref.size - 2, 0))
    if t_ref.size == 1:
        return np.asarray(inside & (t == t_ref[0]))
    gap = t_ref[j + 1] - t_ref[j]
    on_frame = (t == t_ref[j]) | (t == t_ref[j + 1])
    return np.asarray(inside & ((gap <= max_gap_s) | on_frame))


def disturbed_spans(t: FloatArray, disturbed: BoolArray, rate: FloatArray
                    ) -> tuple[DisturbedSpan, ...]:
    """Runs of disturbed readings in time order (an undisturbed reading ends a run)."""
    order = np.argsort(t, kind="stable")
    spans: list[DisturbedSpan] = []
    run: list[int] = []
    for k in [*order.tolist(), -1]:
        if k >= 0 and disturbed[k]:
            run.append(k)
            continue
        if run:
            spans.append(DisturbedSpan(float(t[run[0]]), float(t[run[-1]]), len(run),
                                       float(np.max(rate[run]))))
            run = []
    return tuple(spans)


def origin_at(t_ref: FloatArray, ned: FloatArray, t0: float) -> FloatArray:
    """The field at `t0` (s) from the least-squares line through the frames of the first
    `ORIGIN_WINDOW_S` seconds from the first frame: a slope (a storm's ramp) does not move
    it the way a window's mean would, and the frames' noise averages out."""
    sel = t_ref <= t_ref[0] + ORIGIN_WINDOW_S
    if np.count_nonzero(sel) < 3:
        return np.asarray(ned[0], dtype=np.float64)
    dt = t_ref[sel] - t0
    A = np.stack([np.ones(dt.size), dt], axis=1)
    coef, *_ = np.linalg.lstsq(A, ned[sel], rcond=None)
    return np.asarray(coef[0], dtype=np.float64)


def align(
    reading_host_time: ArrayLike,
    frames: Sequence[ReferenceRow],
    status: Sequence[ReferenceStatusRow],
    setup: ReferenceSetup,
    gap_periods: float = GAP_PERIODS,
) -> ReferenceAlignment:
    """The reference's variation at each reading's host time and the run's field
    conditions (module doc)."""
    from calibration.disturbance import RATE_WINDOW_S, windowed_rates

    tr = np.asarray(reading_host_time, dtype=float).reshape(-1)
    if not np.all(np.isfinite(tr)):
        raise ProceduresInputError("reference: a reading's host time is not finite")
    if not (math.isfinite(gap_periods) and gap_periods >= 1.0):
        raise ProceduresInputError(
            f"reference: gap_periods {gap_periods}: expected a number of frame periods >= 1")
    clock, source = clock_of(frames, status)
    t_ref, ned = frames_on_host(frames, clock, setup)
    if t_ref.size < 2:
        raise ProceduresInputError(
            f"reference: {t_ref.size} usable frame(s); the variation needs two or more")
    period = float(np.median(np.diff(t_ref)))
    covered = covered_mask(t_ref, tr, gap_periods * period)
    # The frames the readings span (all of them when no reading is covered).
    if np.any(covered):
        lo, hi = float(tr[covered].min()), float(tr[covered].max())
        a = max(int(np.searchsorted(t_ref, lo, side="right")) - 1, 0)
        b = min(int(np.searchsorted(t_ref, hi, side="left")), t_ref.size - 1)
        span = slice(a, b + 1)
    else:
        span = slice(0, t_ref.size)
    origin = origin_at(t_ref[span], ned[span],
                       float(tr[covered].min()) if np.any(covered) else float(t_ref[0]))
    variation = np.full((tr.size, 3), np.nan)
    for c in range(3):
        variation[covered, c] = np.interp(tr[covered], t_ref, ned[:, c] - origin[c])
    limit = setup.rate_limit_nt_per_s
    rate = np.full(tr.size, np.nan)
    disturbed = np.zeros(tr.size, dtype=bool)
    # the recorder's live estimator (calibration.disturbance.windowed_rates: a
    # least-squares slope over a second of frames, between consecutive frames the sensor's
    # noise alone would pass the limit), centred on the reading: the record looks ahead
    if np.any(covered):
        rate[covered] = windowed_rates(tr[covered], t_ref, ned, centred=True)
        disturbed[covered] = rate[covered] > limit
    ts, fs = t_ref[span], ned[span]
    # the run's largest rate, at most four windows a second (a 10 h record at 50 Hz
    # is 1.8 million frames)
    _, first = np.unique(np.floor((ts - ts[0]) / (RATE_WINDOW_S / 4)), return_index=True)
    rates = windowed_rates(ts[first], t_ref, ned, centred=True)
    rates = np.zeros(1) if np.all(np.isnan(rates)) else rates[~np.isnan(rates)]
    total = np.linalg.norm(fs, axis=1)
    rng = np.ptp(fs, axis=0)
    conditions = FieldConditions(
        n_frames=int(ts.size),
        start_host_time=float(ts[0]),
        end_host_time=float(ts[-1]),
        range_ned_nt=(float(rng[0]), float(rng[1]), float(rng[2])),
        total_range_nt=float(np.ptp(total)),
        max_rate_nt_per_s=float(np.max(rates)),
        rate_limit_nt_per_s=float(limit),
        frame_period_s=period,
        n_uncovered=int(np.count_nonzero(~covered)),
        disturbed=disturbed_spans(tr, disturbed, rate),
    )
    return ReferenceAlignment(
        variation_nt=variation, covered=covered, rate_nt_per_s=rate, disturbed=disturbed,
        clock=clock, clock_source=source,
        origin_ned_nt=(float(origin[0]), float(origin[1]), float(origin[2])),
        conditions=conditions)
