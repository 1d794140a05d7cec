"""The lag of a probe's temperature channel, and the fit that estimates it.

A probe reports the temperature of a sensor (its channel) that follows the temperature
its magnetometer and accelerometer are at with a first-order lag ``tau``:
``dT_ch/dt = (T_s - T_ch) / tau``. On a soaked plateau the two agree; while the chamber
ramps the channel trails by ``tau * ramp``: 2.5 deg C at 1.5 deg C/min and 100 s, more than
the temperature model can ignore. The first-order inverse recovers the sensors'
temperature, ``T_s = T_ch + tau * dT_ch/dt``, with ``dT_ch/dt`` the slope of a local
straight line through the probe's own readings (``smooth_s`` wide: the channel's noise
would otherwise be multiplied by ``tau``). ``tau`` is found by a 1-D search minimising the
fit's residuals (the profile likelihood of every triad's residuals); its 1-sigma from that
likelihood's curvature, or larger where the readings' scores are correlated in time (a
sandwich with a Bartlett window, `score_variance`). Pure numpy/scipy, times in s,
temperatures in deg C.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from calibration.errors import CalibrationInputError
from calibration.readings import Readings
from calibration.thermal import AUTO_MAX_DEGREE, Degrees

FloatArray = NDArray[np.float64]

MAX_LAG_S = 1800.0  # the longest channel lag searched (a probe's whole core lag)
SMOOTH_S = 60.0  # width of the local line giving dT_ch/dt (s)
HAC_S = 600.0  # readings this close in time share their slope estimate's error (see below)
HAC_BINS = 64  # time bins per HAC_S that the uncertainty's correlation is summed over
BIN_C = 25.0  # a ramp is cut into temperature groups this wide for the fit's degree checks


@dataclass(frozen=True)
class ChannelLag:
    """The channel lag a fit used: ``tau_s`` (s), its 1-sigma ``u1_s`` (0: given, not
    estimated) and the width ``smooth_s`` of the slope estimate."""

    tau_s: float
    u1_s: float = 0.0
    smooth_s: float = SMOOTH_S

    def __post_init__(self) -> None:
        for name in ("tau_s", "u1_s", "smooth_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0.0 or (
                name != "u1_s" and not math.isfinite(v)
            ):
                raise CalibrationInputError(
                    f"channel_lag.{name}: expected a non-negative number of seconds, got {v!r}"
                )

    def to_dict(self) -> dict[str, float | None]:
        """JSON form (`u1_s` null: unbounded, a lag the data could not tell)."""
        return {"tau_s": self.tau_s, "u1_s": self.u1_s if math.isfinite(self.u1_s) else None,
                "smooth_s": self.smooth_s}

    @classmethod
    def from_dict(cls, d: Any, where: str) -> ChannelLag:
        """Inverse of `to_dict`."""
        try:
            u1 = d.get("u1_s", 0.0)
            return cls(float(d["tau_s"]), math.inf if u1 is None else float(u1),
                       float(d.get("smooth_s", SMOOTH_S)))
        except CalibrationInputError as exc:
            raise CalibrationInputError(f"{where}: {exc}") from None
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise CalibrationInputError(
                f"{where}: channel_lag: missing or bad field {exc}"
            ) from None


def _seconds(name: str, value: Any, positive: bool, unit: str = "s") -> float:
    """A parameter of `fit_with_lag`: a finite number, > 0 (`positive`) or >= 0, else one
    CalibrationInputError line naming it."""
    ok = (not isinstance(value, bool) and isinstance(value, int | float)
          and math.isfinite(value) and (value > 0 if positive else value >= 0))
    if not ok:
        want = "a finite number > 0" if positive else "a finite number >= 0"
        raise CalibrationInputError(f"channel lag: {name}: expected {want} ({unit}), "
                                    f"got {value!r}")
    return float(value)


def _times(t_s: ArrayLike, n: int) -> FloatArray:
    t = np.asarray(t_s, dtype=float).reshape(-1)
    if t.size != n or not np.all(np.isfinite(t)):
        raise CalibrationInputError(f"times: expected {n} finite times (s), got {t.size}")
    if np.any(np.diff(t) < 0):
        raise CalibrationInputError("times: expected readings in time order")
    return t


def lag_step(h_s: float, u0: float, y0: float, u1: float, tau_s: float) -> float:
    """The channel ``h_s`` after it read ``y0`` with the true temperature going from ``u0``
    to ``u1`` in a straight line (first-order hold, exact)."""
    if h_s <= 0:
        return y0
    a = math.exp(-h_s / tau_s)
    return a * y0 + (1.0 - a) * u0 + (1.0 - tau_s / h_s * (1.0 - a)) * (u1 - u0)


def lagged(t_s: ArrayLike, temp_c: ArrayLike, tau_s: float) -> FloatArray:
    """What a channel with lag ``tau_s`` reports of ``temp_c`` sampled at times ``t_s``
    (in order): exact for a temperature linear between samples, starting soaked."""
    u = np.asarray(temp_c, dtype=float).reshape(-1)
    t = _times(t_s, u.size)
    if tau_s <= 0 or u.size == 0:
        return u.copy()
    h = np.diff(t)
    a = np.exp(-h / tau_s)
    # First-order hold: the input's straight line between samples, integrated exactly.
    with np.errstate(divide="ignore", invalid="ignore"):
        b = np.where(h > 0, 1.0 - tau_s / h * (1.0 - a), 0.0)
    y = np.empty_like(u)
    y[0] = u[0]
    for k in range(u.size - 1):  # a recursion; 1e5 steps take ~50 ms
        y[k + 1] = a[k] * y[k] + (1.0 - a[k]) * u[k] + b[k] * (u[k + 1] - u[k])
    return y


def channel_slope(t_s: ArrayLike, temp_c: ArrayLike, smooth_s: float = SMOOTH_S) -> FloatArray:
    """dT/dt (deg C/s) at each reading: the slope of a least-squares line through the
    readings within ``smooth_s / 2`` of it (0 where fewer than two distinct times)."""
    u = np.asarray(temp_c, dtype=float).reshape(-1)
    t = _times(t_s, u.size)
    if u.size < 2:
        return np.zeros(u.size)
    tc = t - t.mean()
    uc = u - u.mean()
    lo = np.searchsorted(tc, tc - smooth_s / 2, side="left")
    hi = np.searchsorted(tc, tc + smooth_s / 2, side="right")

    def window(x: FloatArray) -> FloatArray:
        c = np.concatenate([[0.0], np.cumsum(x)])
        return np.asarray(c[hi] - c[lo], dtype=float)

    n = (hi - lo).astype(float)
    st, su = window(tc), window(uc)
    stt = window(tc * tc) - st * st / n
    stu = window(tc * uc) - st * su / n
    ok = stt > 1e-9 * np.maximum(1.0, smooth_s) ** 2
    return np.where(ok, stu / np.where(ok, stt, 1.0), 0.0)


def sensor_temperature(
    t_s: ArrayLike, temp_c: ArrayLike, tau_s: float, smooth_s: float = SMOOTH_S
) -> FloatArray:
    """The temperature the sensors are at: ``T_ch + tau * dT_ch/dt`` (first-order inverse)."""
    u = np.asarray(temp_c, dtype=float).reshape(-1)
    if tau_s == 0:
        return u.copy()
    return np.asarray(u + tau_s * channel_slope(t_s, u, smooth_s), dtype=float)


def temperature_groups(temp_c: ArrayLike, bin_c: float = BIN_C) -> Any:
    """Readings of a continuous ramp grouped into ``bin_c``-wide temperature bins (the
    `calibration.thermal.Plateaus` the fit's degree checks count)."""
    from calibration.thermal import Plateaus

    t = np.asarray(temp_c, dtype=float).reshape(-1)
    raw = np.floor((t - t.min()) / bin_c).astype(np.int64)
    _, label = np.unique(raw, return_inverse=True)
    label = label.astype(np.int64).reshape(-1)
    k = int(label.max()) + 1
    return Plateaus(
        label,
        np.array([t[label == i].mean() for i in range(k)]),
        np.array([t[label == i].min() for i in range(k)]),
        np.array([t[label == i].max() for i in range(k)]),
    )


@dataclass(frozen=True)
class LagSearch:
    """The search's trace: each tau tried (s) and its deviance (sum over triads of
    ``n log SS``); ``curvature_u1_s`` the 1 sigma the deviance's curvature alone states
    (every reading independent; `ChannelLag.u1_s` is the larger of it and the one
    that holds with correlated residuals; 0: tau given, inf: not told)."""

    tau_s: tuple[float, ...]
    deviance: tuple[float, ...]
    curvature_u1_s: float = 0.0


def _deviance(result: Any) -> float:
    """-2 log profile likelihood of a fit, up to a constant: each triad's residual SS
    with its own unknown noise."""
    total = 0.0
    for tri in result.triads().values():
        r = tri.residuals
        n = 3 * r.n_readings
        ss = r.sigma**2 * r.dof
        total += n * math.log(max(ss, 1e-300))
    return total


def fit_with_lag(
    readings: Readings,
    t_s: ArrayLike,
    fitter: Callable[..., Any],
    *args: Any,
    tau_s: float | None = None,
    max_lag_s: float = MAX_LAG_S,
    smooth_s: float = SMOOTH_S,
    bin_c: float = BIN_C,
    **kwargs: Any,
) -> tuple[Any, LagSearch]:
    """Fit ``readings`` (taken at times ``t_s``, in order) with each reading's
    temperature replaced by the sensors' (`sensor_temperature`); ``tau_s`` given, or found
    in ``[0, max_lag_s]``. ``fitter`` is `calibration.fit.fit` (passed in: this module sits
    below it), called as ``fitter(readings, *args, plateaus=..., **kwargs)``; the result's
    temperature model records the `ChannelLag`."""
    max_lag_s = _seconds("max_lag_s", max_lag_s, positive=True)
    smooth_s = _seconds("smooth_s", smooth_s, positive=True)
    bin_c = _seconds("bin_c", bin_c, positive=True, unit="deg C")
    if tau_s is not None:
        tau_s = _seconds("tau_s", tau_s, positive=False)
    if readings.temp_c is None:
        raise CalibrationInputError("channel lag: the readings have no temperature")
    t = _times(t_s, len(readings))
    ch = np.asarray(readings.temp_c, dtype=float)
    slope = channel_slope(t, ch, smooth_s)
    tried: list[tuple[float, float]] = []

    # The search fits at the highest automatic degrees (a model that holds the truth
    # whatever the lag) without the per-plateau diagnostics; the final fit as asked.
    # Capped at what the ramp's span supports (degree d needs d + 1 temperature groups): a
    # 24-40 deg C ramp is one group, and a degree-2 search refused it.
    search = dict(kwargs, diagnose=False)
    top = min(AUTO_MAX_DEGREE, len(temperature_groups(ch, bin_c)) - 1)
    if not isinstance(kwargs.get("degrees"), Degrees):
        search["degrees"] = Degrees(top, top, top)

    def run(tau: float, options: dict[str, Any]) -> Any:
        temp = ch + tau * slope
        r = replace(readings, temp_c=temp)
        return fitter(r, *args, plateaus=temperature_groups(temp, bin_c), **options)

    # Each reading's squared residual per triad at every tau tried: the per-reading
    # scores that the uncertainty's correlated part is estimated from.
    squares: dict[float, list[FloatArray]] = {}

    def cost(tau: float) -> float:
        fitted = run(tau, search)
        d = _deviance(fitted)
        tried.append((tau, d))
        squares[tau] = reading_squares(fitted, replace(readings, temp_c=ch + tau * slope))
        return d

    sigma = independent = 0.0
    if tau_s is None and top == 0:
        # Constant parameters do not see the temperature, so no lag can be told: none used,
        # and its uncertainty unbounded (the result says so, rather than a made-up tau).
        tau, sigma = 0.0, math.inf
        independent = sigma
    elif tau_s is None:
        # A coarse scan first: the deviance need not be unimodal over the whole range.
        grid = np.linspace(0.0, max_lag_s, 5)
        devs = [cost(float(x)) for x in grid]
        k = int(np.argmin(devs))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        opt = minimize_scalar(cost, bounds=(lo, hi), method="bounded",
                              options={"xatol": 2.0})
        tau = float(opt.x)
        if tau not in squares:  # the search's best point is one it fitted; be sure
            cost(tau)
        curve = _curvature(cost, tau, float(opt.fun), max_lag_s)
        sigma = math.inf if curve is None else _sandwich_sigma(
            t, squares[tau], squares[curve.lo], squares[curve.hi], curve, smooth_s)
        independent = math.inf if curve is None else curve.sigma
    else:
        tau = float(tau_s)
    result = run(tau, kwargs)
    lag = ChannelLag(tau, sigma, smooth_s)
    if result.temperature is not None:
        result = replace(result, temperature=replace(result.temperature, channel_lag=lag))
    tried.sort()
    return result, LagSearch(tuple(a for a, _ in tried), tuple(b for _, b in tried),
                             independent)


@dataclass(frozen=True)
class _Curve:
    """The deviance's parabola about the best tau: through ``lo`` and ``hi`` (s), its
    second derivative ``d2`` (per s^2)."""

    lo: float
    hi: float
    d2: float

    @property
    def sigma(self) -> float:
        """1 sigma from the curvature alone (deviance + 1 at one sigma): what holds when
        every reading's residual is independent of the others."""
        return math.sqrt(2.0 / self.d2)


def _curvature(cost: Callable[[float], float], tau: float, d0: float,
               max_lag_s: float) -> _Curve | None:
    """The deviance's curvature at ``tau`` (``d0`` its deviance, which the search has
    already fitted) from a symmetric step widened until the deviance rises by a
    measurable amount; None when it never does (a lag the data cannot tell)."""
    h = max(2.0, 0.05 * tau)
    for _ in range(12):
        lo, hi = max(tau - h, 0.0), min(tau + h, max_lag_s)
        dl, dh = cost(lo), cost(hi)
        # Parabola through three points (lo, tau, hi), spacing possibly unequal.
        a1, a2 = tau - lo, hi - tau
        if a1 > 0 and a2 > 0:
            curv = 2.0 * ((dh - d0) / a2 + (dl - d0) / a1) / (a1 + a2)
            if curv > 0 and (dh - d0) + (dl - d0) > 0.5:
                return _Curve(lo, hi, float(curv))
        h *= 2.0
    return None


def reading_squares(result: Any, readings: Readings) -> list[FloatArray]:
    """Each reading's squared residual ``|raw - (K(T) v3 + o(T))|^2`` per fitted triad
    (magnetometer, then accelerometer), at the readings' temperatures."""
    from calibration.kinematics import dcm, field_vector

    out: list[FloatArray] = []
    tri = result.triads()
    tm = result.temperature
    ref = result.reference
    n = len(readings)
    for name in ("magnetometer", "accelerometer"):
        raw = readings.mag if name == "magnetometer" else readings.acc
        if name not in tri or raw is None:
            continue
        if name == "magnetometer":
            C = dcm(readings.alpha + result.alpha0, readings.theta, readings.phi)
            v3 = C @ field_vector(ref.total_nt, result.dip)
        else:
            v3 = dcm(readings.alpha, readings.theta, readings.phi) @ ref.gravity_vector()
        if tm is not None and name in tm.triads and not tm.triads[name].degrees.constant:
            K, o = tm.triads[name].at(np.asarray(readings.temp_c, dtype=float))
        else:
            K = np.broadcast_to(tri[name].params.K, (n, 3, 3))
            o = np.broadcast_to(tri[name].offset, (n, 3))
        r = raw - np.einsum("nij,nj->ni", K, v3) - o
        out.append(np.asarray(np.sum(r * r, axis=1), dtype=float))
    return out


def score_variance(t_s: ArrayLike, score: ArrayLike, width_s: float = HAC_S) -> float:
    """The variance of ``sum(score)`` when each reading's score (taken at times ``t_s``, in
    order) may be correlated with those less than ``width_s`` from it: a Bartlett window
    (Newey-West) over time bins ``width_s / HAC_BINS`` wide, so the cost is that of the
    bins however densely the readings were taken. Independent scores give ``sum(g^2)``."""
    g = np.asarray(score, dtype=float).reshape(-1)
    t = _times(t_s, g.size)
    if g.size == 0:
        return 0.0
    g = g - g.mean()
    b = np.floor((t - t[0]) / (width_s / HAC_BINS)).astype(np.int64)
    G = np.bincount(b, weights=g)
    v = float(np.dot(G, G))
    for k in range(1, min(HAC_BINS, G.size)):
        v += 2.0 * (1.0 - k / HAC_BINS) * float(np.dot(G[k:], G[:-k]))
    return max(v, 0.0)


def _sandwich_sigma(t: FloatArray, at: list[FloatArray], lo: list[FloatArray],
                    hi: list[FloatArray], curve: _Curve, smooth_s: float) -> float:
    """1 sigma of tau that holds when the readings' residuals are correlated in time.

    The deviance's slope is a sum over readings, ``D' = sum_i g_i`` with ``g_i = sum over
    triads of n/SS * d(r_i^2)/d tau`` (the fits at ``lo`` and ``hi`` refit every other
    parameter, so ``g_i`` is the reading's share of the profile's score). Independent
    readings make ``var(D') = 2 D''`` and the curvature's sigma; here ``var(D')`` is
    `score_variance` of the ``g_i`` over ``HAC_S`` (at least twice ``smooth_s``: the slope
    estimate shares readings that far apart, and where the ramp bends its error is common
    to minutes of readings), and ``var(tau) = var(D') / D''^2`` (the sandwich). The larger
    of this and the curvature's: a window's estimate is itself noisy."""
    g = np.zeros(t.size)
    for ss_at, q_lo, q_hi in zip(at, lo, hi, strict=True):
        g += 3.0 * ss_at.size / max(float(np.sum(ss_at)), 1e-300) * (q_hi - q_lo) / (
            curve.hi - curve.lo)
    robust = math.sqrt(score_variance(t, g, max(HAC_S, 2.0 * smooth_s))) / curve.d2
    return float(max(curve.sigma, robust))
