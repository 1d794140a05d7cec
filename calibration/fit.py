"""The fitter: ``raw = K v3 + o`` per triad from readings at known attitudes.

Stage 1 is closed-form linear least squares for K and o at given bench quantities (the
model is linear in K and o). Readings at one attitude share ``v3``, so the least-squares
problem over readings equals the one over per-attitude means weighted by the count; the
residual variance still comes from every reading. Stage 2, when bench quantities are free
(the dip, the bench's azimuth zero alpha0), is nonlinear least squares over K, o and those
quantities with an analytic Jacobian, started from stage 1. The total field T is never
free: a common scale of the field is absorbed by the three sensitivities.

The robust option (``"soft_l1"`` or ``"huber"``) refits on per-reading residuals with that
loss and names the readings it down-weighted.

With readings at several temperatures each of K and o is a polynomial in the probe's
temperature (`calibration.thermal`); the problem, whatever its terms, is
`calibration.triad_problem.TriadProblem`, so the room-temperature fit is its degree-0 case.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from calibration.error_model import AXES, TriadParams, physical_jacobian
from calibration.errors import CalibrationInputError, NotIdentifiableError
from calibration.limits import ALPHA0_DEG
from calibration.readings import Readings
from calibration.reference import FieldReference
from calibration.result import (
    BenchQuantity,
    CalibrationResult,
    DownWeighted,
    ResidualStats,
    TriadResult,
)
from calibration.text import fixed
from calibration.thermal import (
    AUTO_MAX_DEGREE,
    T_REF_C,
    Degrees,
    Plateaus,
    find_plateaus,
    parse_degrees,
    refuse_unsupported,
    temperatures,
    term_scales,
)
from calibration.thermal_result import PlateauFit, TemperatureModel, ThermalTriad
from calibration.triad_problem import TriadProblem as _Triad
from calibration.triad_problem import make_problem

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

FREE_CHOICES = ("dip", "alpha0")
ROBUST_CHOICES = ("soft_l1", "huber")
DOWNWEIGHT_BELOW = 0.5  # a reading is named when its robust weight falls below this
RANK_RTOL = 1e-9  # relative singular value below which a direction is not identifiable
DEAD_RTOL = 1e-9  # a column (at its own scale) this far below the largest is never seen
F_SCALE_SIGMAS = 3.0  # robust loss scale in units of the (MAD) noise estimate
def _design_hints(angles: FloatArray, names: Sequence[str]) -> list[str]:
    """Kinds of attitudes that would separate what could not be told apart."""
    deg = np.round(np.degrees(angles), 6)
    a, t, p = deg[:, 0] % 360, deg[:, 1], deg[:, 2] % 360
    keys = {(x, y, z) for x, y, z in zip(a, t, p, strict=True)}
    tilted = sorted({y for y in t if 5.0 < y < 175.0})
    theta_rev = any(
        (x, round(180.0 - y, 6), round((z + 180.0) % 360, 6)) in keys for x, y, z in keys
    )
    alpha_rev = any((round((x + 180.0) % 360, 6), y, z) in keys for x, y, z in keys)
    phis_per_theta = min(len({z for y2, z in zip(t, p, strict=True) if y2 == y}) for y in set(t))
    hints = []
    if len(tilted) < 2:
        hints.append(
            "attitudes at two or more zenith angles between 0 and 180 deg (e.g. 30, 90, 150)"
        )
    if not theta_rev:
        hints.append("reversal pairs (theta, phi) and (180-theta, phi+180)")
    if not alpha_rev and any("alpha0" in n or "dip" in n for n in names):
        hints.append("azimuth reversal pairs (alpha and alpha+180)")
    if phis_per_theta < 3:
        hints.append("three or more toolfaces (phi) at each zenith angle")
    if not hints:
        hints.append("more attitudes spread over zenith angle, toolface and azimuth")
    return hints


def _group_names(names: Sequence[str]) -> str:
    """'magnetometer (sensitivity z, offset z), dip' from full parameter names."""
    groups: dict[str, list[str]] = {}
    for n in names:
        head, _, rest = n.partition(" ")
        if rest and head in ("magnetometer", "accelerometer"):
            groups.setdefault(head, []).append(rest)
        else:
            groups.setdefault(n, [])
    return ", ".join(f"{k} ({', '.join(v)})" if v else k for k, v in groups.items())


def _check(tri: _Triad, source: str, x: FloatArray | None = None) -> float:
    """Refuse when the attitudes cannot separate the parameters asked for; else return the
    condition number of the column-scaled Jacobian.

    Before the fit (``x`` None) at a nominal triad (K = I) and the given bench quantities;
    after it at the solution, since the geometry depends on the fitted dip and alpha0 (e.g.
    a horizontal field along the turntable's tilt axis never moves out of one plane).
    """
    m = tri.n_att
    need = (12 + len(tri.bench)) // 3 + 1
    if m < need:
        what = f"{tri.name} K and o" + (f" with {', '.join(tri.bench)} free" if tri.bench else "")
        raise CalibrationInputError(
            f"{source}: too few attitudes: {m} found, at least {need} needed to fit {what}"
        )
    if x is None:
        x = tri.x_nominal()
        at = ""
    else:
        dip, a0 = tri.bench_values(x)
        at = (
            f" at the fitted dip {fixed(math.degrees(dip))} deg and alpha0 "
            f"{fixed(math.degrees(math.remainder(a0, 2 * math.pi)))} deg"
            if tri.name == "magnetometer"
            else ""
        )
    involved, condition = unidentified(tri.jac_means(x), tri.param_names(), column_scales(tri))
    if involved:
        hints = _design_hints(tri.angles, involved)
        if at:
            hints.insert(0, "attitudes at more azimuths (alpha), so the field moves in 3D")
        raise NotIdentifiableError(
            f"{source}: the {m} attitudes{at} cannot tell apart {_group_names(involved)}; "
            f"add {'; '.join(hints)}",
            tuple(involved),
        )
    return condition


def column_scales(tri: _Triad) -> FloatArray:
    """Each parameter's own scale in ``tri``'s Jacobian: ``T_scale^k`` for a ``dT^k``
    coefficient (`calibration.thermal.term_scales`), 1 for a bench quantity."""
    return np.concatenate([term_scales(tri.terms, tri.dt_read), np.ones(len(tri.bench))])


def unidentified(
    J: FloatArray, names: Sequence[str], scales: ArrayLike | None = None
) -> tuple[list[str], float]:
    """The parameters (by ``names``, one per column of ``J``) the rows cannot tell apart,
    and the condition number of the column-scaled ``J`` (its live columns).

    ``scales`` (one per column, default 1): what each column's size is only because of
    its parameter's unit (`column_scales`); the columns are judged divided by it, so the
    verdict does not depend on the units a coefficient is stored in."""
    Js = np.asarray(J, dtype=float)
    if scales is not None:
        Js = Js / np.asarray(scales, dtype=float)
    norms = np.linalg.norm(Js, axis=0)
    # A column at rounding level (e.g. a field component that is zero at every attitude)
    # is a parameter the readings never see; scaling it up would hide that. Judged at the
    # parameters' own scales: over 25-150 deg C the columns of K's dT^3 coefficients (per
    # deg C^3) are ~1e10 times an offset's, and the offsets would look unseen.
    dead_mask = norms <= DEAD_RTOL * norms.max()
    involved = [n for n, d in zip(names, dead_mask, strict=True) if d]
    live = [n for n, d in zip(names, dead_mask, strict=True) if not d]
    _, s, vt = np.linalg.svd(Js[:, ~dead_mask] / norms[~dead_mask], full_matrices=False)
    for k in np.flatnonzero(s < RANK_RTOL * s[0]):
        v = np.abs(vt[k])
        for j in np.flatnonzero(v > 0.15 * v.max()):
            if live[j] not in involved:
                involved.append(live[j])
    return involved, float(s[0] / s[-1])


def _robust_weights(r: FloatArray, f: float, loss: str) -> FloatArray:
    z = (r / f) ** 2
    if loss == "soft_l1":
        return np.asarray(1.0 / np.sqrt(1.0 + z))
    return np.asarray(np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z, 1.0))))


def _psi_slope(r: FloatArray, f: float, loss: str) -> FloatArray:
    """d(w r)/dr of the robust loss."""
    z = (r / f) ** 2
    if loss == "soft_l1":
        return np.asarray((1.0 + z) ** -1.5)
    return np.asarray(np.where(z <= 1.0, 1.0, 0.0))


@dataclass
class _Solution:
    x: FloatArray
    cov: FloatArray  # of x
    resid: FloatArray  # (N, 3) per reading
    sigma: float
    dof: int
    weights: FloatArray | None  # (N, 3) robust weights
    nfev: int


def start_solution(tri: _Triad) -> tuple[FloatArray, int]:
    """The least-squares solution of the compressed problem from its closed form (over a
    scan of alpha0 when free) and the function evaluations it took."""
    # Stage 1: closed form; a coarse scan of alpha0 (when free) picks the basin.
    dip, a0 = tri.dip0, tri.alpha00
    starts = [a0]
    if "alpha0" in tri.bench:
        # (K, alpha0, dip) and (-K, alpha0 + 180, -dip) predict the same readings: keep to
        # the branch where the sensor axes point along their case axes (diagonal of K > 0).
        # Start from the two best such points of a 15 deg scan of alpha0 (near an
        # ill-posed geometry, e.g. a horizontal field, the nearest basin can be wrong).
        grid = tri.alpha00 + np.radians(np.arange(0.0, 360.0, 15.0))
        Ks, ss_grid = tri.linear_scan(dip, grid)
        upright = np.all(np.diagonal(Ks, axis1=1, axis2=2) > 0, axis=1)
        order = np.argsort(np.where(upright, ss_grid, np.inf) if upright.any() else ss_grid)
        starts = [float(grid[k]) for k in order[:2]]
    best: tuple[float, FloatArray] | None = None
    nfev = 0
    for start in starts:
        coefficients, ss = tri.linear(dip, start)
        x = tri.x_of(coefficients, dip, start)
        nfev += 1
        # Stage 2: nonlinear in the bench quantities.
        if tri.bench:
            sol = least_squares(tri.res_means, x, jac=tri.jac_means, method="lm", x_scale="jac")
            x, nfev, ss = sol.x, nfev + int(sol.nfev), 2.0 * float(sol.cost)
            if "alpha0" in tri.bench and "dip" in tri.bench and np.trace(tri.k0(x)) < 0:
                x = tri.flip(x)
        upright = bool(np.all(np.diag(tri.k0(x)) > 0))
        score = ss if upright else math.inf
        if best is None or score < best[0]:
            best = (score, x)
    assert best is not None
    return best[1], nfev


def _solve(tri: _Triad, robust: str | None, f_scale: float | None) -> _Solution:
    x, nfev = start_solution(tri)
    resid = tri.res_readings(x).reshape(-1, 3)
    weights = None
    if robust is not None:
        if f_scale is None:
            mad = float(np.median(np.abs(resid - np.median(resid, axis=0))))
            f_scale = F_SCALE_SIGMAS * 1.4826 * max(mad, 1e-12)
        sol = least_squares(
            tri.res_readings,
            x,
            jac=tri.jac_readings,
            loss=robust,
            f_scale=f_scale,
            method="trf",
            x_scale="jac",
        )
        x, nfev = sol.x, nfev + int(sol.nfev)
        resid = tri.res_readings(x).reshape(-1, 3)
        weights = _robust_weights(resid, f_scale, robust)
    n_obs = resid.size
    dof = n_obs - tri.p
    if weights is None:
        J = tri.jac_means(x)
        H = J.T @ J
        ss = float(np.sum(resid**2))
    else:
        # Huber's M-estimator covariance: sum(psi^2)/(n-p) / mean(psi')^2 * inv(J^T J),
        # psi = w r the influence of each residual, psi' its slope.
        assert robust is not None and f_scale is not None
        J = tri.jac_readings(x)
        H = J.T @ J
        r = resid.ravel()
        psi = weights.ravel() * r
        slope = _psi_slope(r, f_scale, robust)
        ss = float(np.sum(psi**2)) / float(np.mean(slope)) ** 2
    sigma2 = ss / max(dof, 1)
    # Scaled to unit diagonal first: dT^k columns make H span too many decades for pinv.
    d = 1.0 / np.sqrt(np.where(np.diag(H) > 0, np.diag(H), 1.0))
    cov = np.asarray(sigma2 * d[:, None] * np.linalg.pinv(H * np.outer(d, d)) * d, np.float64)
    return _Solution(x, cov, resid, math.sqrt(sigma2), dof, weights, nfev)


def _triad_result(tri: _Triad, sol: _Solution, condition: float, source: str) -> TriadResult:
    K, o = tri.k0(sol.x), tri.o0(sol.x)
    flipped = [AXES[i] for i in range(3) if K[i, i] <= 0]
    if flipped:
        raise CalibrationInputError(
            f"{source}: {tri.name} axis {', '.join(flipped)} reads against its case axis "
            "(sign or wiring swapped?); the model needs each sensor axis within 90 deg of it"
        )
    params = TriadParams.from_matrix(K, o)
    G = np.zeros((12, 12))
    G[:9, :9] = physical_jacobian(K)
    G[9:, 9:] = np.eye(3)
    cov = G @ sol.cov[:12, :12] @ G.T
    r = sol.resid
    stats = ResidualStats(
        n_readings=int(r.shape[0]),
        n_attitudes=int(tri.n_att),
        dof=int(sol.dof),
        sigma=float(sol.sigma),
        rms=(
            float(np.sqrt(np.mean(r[:, 0] ** 2))),
            float(np.sqrt(np.mean(r[:, 1] ** 2))),
            float(np.sqrt(np.mean(r[:, 2] ** 2))),
        ),
        max_abs=float(np.abs(r).max()),
        extra={
            "rms_norm": float(np.sqrt(np.mean(np.sum(r**2, axis=1)))),
            "nfev": sol.nfev,
            "condition": condition,
        },
    )
    return TriadResult(tri.name, params, cov, stats)


def parse_free(free: Iterable[str] | str | None) -> tuple[str, ...]:
    """Validated free bench quantities from names or a comma-separated string."""
    if free is None:
        return ()
    items = [f.strip() for f in (free.split(",") if isinstance(free, str) else free)]
    out: list[str] = []
    for f in items:
        if not f:
            continue
        if f in ("total_field", "total_nt", "T"):
            raise CalibrationInputError(
                "free: the total field cannot be left free: its scale is absorbed by the "
                "sensitivities (give it with the reference)"
            )
        if f not in FREE_CHOICES:
            raise CalibrationInputError(
                f"free: unknown bench quantity {f!r}; expected any of {', '.join(FREE_CHOICES)}"
            )
        if f not in out:
            out.append(f)
    return tuple(sorted(out, key=FREE_CHOICES.index))


def _temperature_plan(
    readings: Readings, degrees: Degrees | str | None, t_ref_c: float, source: str,
    given: Plateaus | None = None,
) -> tuple[FloatArray | None, Plateaus | None, Degrees | None]:
    """(T - T_ref per reading or None, plateaus or None, degrees asked for: None = choose).

    By default a temperature model is chosen when the readings span two or more plateaus;
    readings at one temperature (or without temperatures) give the room-temperature model.
    """
    explicit_auto = False
    if isinstance(degrees, str):
        degrees = parse_degrees(degrees)
        explicit_auto = degrees is None
    if not (math.isfinite(t_ref_c) and abs(t_ref_c) <= 1000.0):
        raise CalibrationInputError(f"t_ref_c: expected a temperature in deg C, got {t_ref_c}")
    temp = readings.temp_c
    if explicit_auto or (degrees is not None and not degrees.constant):
        temp = temperatures(temp, readings.row, source)
    elif temp is None or not np.all(np.isfinite(temp)):
        return None, None, Degrees()
    plateaus = find_plateaus(temp) if given is None else given
    if degrees is None and not explicit_auto and len(plateaus) < 2:
        degrees = Degrees()
    return np.asarray(temp, dtype=float) - t_ref_c, plateaus, degrees


def _bic(tri: _Triad, coefficients: FloatArray) -> float:
    """Bayesian information criterion of a fit over every reading's residual component."""
    n = tri.raw.size
    ss = tri.ss_total(tri.x_of(coefficients, tri.dip0, tri.alpha00))
    return float(n * math.log(max(ss, 1e-300) / n) + tri.n_terms * math.log(n))


def _choose_degrees(
    raws: dict[str, FloatArray],
    readings: Readings,
    reference: FieldReference,
    bench: tuple[str, ...],
    a0: float,
    dt: FloatArray,
    plateaus: Plateaus,
    source: str,
    robust: str | None,
    f_scale: float | None,
) -> tuple[dict[str, Degrees], dict[str, tuple[tuple[Degrees, float], ...]]]:
    """Degrees per triad by the BIC over every combination up to AUTO_MAX_DEGREE (and one
    below the number of plateaus), at the bench quantities of the highest-degree fit.

    With a robust loss the highest-degree fit is robust and the BIC is computed on the
    readings it keeps (weight >= DOWNWEIGHT_BELOW): outliers would otherwise buy degrees."""
    top = min(AUTO_MAX_DEGREE, len(plateaus) - 1)
    if top <= 0:
        return {name: Degrees() for name in raws}, {}
    full = Degrees(top, top, top)
    mag = make_problem(
        "magnetometer", raws["magnetometer"], readings, reference, bench, a0, full.terms(), dt
    )
    _check(mag, source)
    sol = _solve(mag, robust, f_scale)
    dip, alpha0 = mag.bench_values(sol.x)
    chosen: dict[str, Degrees] = {}
    table: dict[str, tuple[tuple[Degrees, float], ...]] = {}
    for name, raw in raws.items():
        base = mag if name == "magnetometer" else make_problem(
            name, raw, readings, reference, (), alpha0, full.terms(), dt
        )
        if robust is not None:
            w = sol.weights if name == "magnetometer" else _solve(base, robust, f_scale).weights
            assert w is not None
            keep = w.min(axis=1) >= DOWNWEIGHT_BELOW
            base = make_problem(
                name, raw[keep], readings.subset(keep), reference, (), alpha0, full.terms(),
                dt[keep],
            )
        rows = []
        for o, s_, m in itertools.product(range(top + 1), repeat=3):
            d = Degrees(o, s_, m)
            tri = base.with_terms(d.terms(), (), dip, alpha0)
            coefficients, _ = tri.linear(dip, alpha0)
            rows.append((d, _bic(tri, coefficients)))
        table[name] = tuple(rows)
        chosen[name] = min(rows, key=lambda row: row[1])[0]
    return chosen, table


def _plateau_fits(
    readings: Readings,
    plateaus: Plateaus,
    residuals: dict[str, FloatArray],
    reference: FieldReference,
    bench: tuple[str, ...],
    robust: str | None,
    alpha0_deg: float,
    do_acc: bool,
    f_scale: float | None,
    source: str,
) -> tuple[PlateauFit, ...]:
    """Diagnostic: each plateau fitted alone at room-temperature degrees, beside the
    joint model's residual RMS on its readings."""
    out = []
    for k in range(len(plateaus)):
        mask = plateaus.label == k
        sub = readings.subset(mask)
        joint = {n: float(np.sqrt(np.mean(r[mask] ** 2))) for n, r in residuals.items()}
        params: dict[str, TriadParams] = {}
        sigma: dict[str, FloatArray] = {}
        error = None
        try:
            alone = fit(
                sub,
                reference,
                bench,
                robust,
                alpha0_deg=alpha0_deg,
                fit_accelerometer=do_acc,
                f_scale=f_scale,
                source=f"{source}: plateau {plateaus.mean_c[k]:.1f} deg C",
                degrees=Degrees(),
            )
            for name, t in alone.triads().items():
                params[name], sigma[name] = t.params, t.sigma
        except CalibrationInputError as exc:
            error = str(exc)
        out.append(
            PlateauFit(
                float(plateaus.mean_c[k]),
                float(plateaus.min_c[k]),
                float(plateaus.max_c[k]),
                int(mask.sum()),
                sub.n_attitudes,
                joint,
                params,
                sigma,
                error,
            )
        )
    return tuple(out)


def fit(
    readings: Readings,
    reference: FieldReference,
    free: Iterable[str] | str | None = ("dip", "alpha0"),
    robust: str | None = None,
    *,
    alpha0_deg: float = 0.0,
    fit_accelerometer: bool | None = None,
    f_scale: float | None = None,
    source: str = "readings",
    degrees: Degrees | str | None = None,
    t_ref_c: float = T_REF_C,
    field_blocks: ArrayLike | None = None,
    block_quantities: Iterable[str] | str = ("total_field", "dip"),
    plateaus: Plateaus | None = None,
    diagnose: bool = True,
) -> CalibrationResult:
    """Fit K, o of the magnetometer (and accelerometer when present) and the free bench
    quantities; refuses attitude sets that cannot separate them.

    ``alpha0_deg`` is the bench's azimuth zero (magnetic azimuth of commanded alpha 0):
    the starting value when free, the value used when not. ``f_scale`` is the robust
    loss scale in raw units (default: 3 noise sigmas from the median absolute deviation).

    ``degrees`` (`Degrees`, ``"auto"`` or a string for `parse_degrees`) sets the
    temperature model: each of K and o a polynomial in ``T - t_ref_c`` fitted jointly over
    every reading. Default: chosen by the BIC when the readings span two or more
    temperature plateaus, else the room-temperature model (degree 0).

    With ``readings.field_variation_nt`` each reading expects the site field plus its
    variation; ``field_blocks`` (a label per reading) floats ``block_quantities`` (total
    field, dip) per block (`calibration.field_variation`; the result's ``field_model``).

    ``plateaus``: the temperature groups the degree checks count (default: found from the
    gaps between the readings' temperatures; a continuous ramp gives bins,
    `calibration.thermal_lag.temperature_groups`). ``diagnose=False`` skips the
    per-plateau diagnostic fits (a search that fits many times keeps only the last's).
    """
    if readings.field_variation_nt is not None or field_blocks is not None:
        from calibration.field_variation import fit_in_varying_field

        return fit_in_varying_field(
            readings, reference, field_blocks, block_quantities, source,
            free=free, robust=robust, alpha0_deg=alpha0_deg,
            fit_accelerometer=fit_accelerometer, f_scale=f_scale, degrees=degrees,
            t_ref_c=t_ref_c,
        )
    bench = parse_free(free)
    if robust is not None and robust not in ROBUST_CHOICES:
        raise CalibrationInputError(
            f"robust: unknown loss {robust!r}; expected one of {', '.join(ROBUST_CHOICES)}"
        )
    if len(readings) == 0:
        raise CalibrationInputError(f"{source}: no readings")
    a0 = math.radians(ALPHA0_DEG.check(alpha0_deg, "alpha0_deg"))
    if f_scale is not None and not (math.isfinite(f_scale) and f_scale > 0):
        raise CalibrationInputError(f"f_scale: expected a positive number, got {f_scale}")
    do_acc = readings.acc is not None if fit_accelerometer is None else fit_accelerometer
    if do_acc and readings.acc is None:
        raise CalibrationInputError(f"{source}: no accelerometer readings (ax, ay, az)")
    dt, plateaus, asked = _temperature_plan(readings, degrees, t_ref_c, source, plateaus)
    raws = {"magnetometer": readings.mag}
    if do_acc:
        assert readings.acc is not None
        raws["accelerometer"] = readings.acc
    selection: dict[str, tuple[tuple[Degrees, float], ...]] = {}
    if asked is None:
        assert dt is not None and plateaus is not None
        per_triad, selection = _choose_degrees(
            raws, readings, reference, bench, a0, dt, plateaus, source, robust, f_scale
        )
    else:
        if plateaus is not None:
            refuse_unsupported(asked, plateaus, tuple(raws), source)
        per_triad = {name: asked for name in raws}
    mag = make_problem(
        "magnetometer", readings.mag, readings, reference, bench, a0,
        per_triad["magnetometer"].terms(), dt,
    )
    tris = [mag]
    if do_acc:
        tris.append(
            make_problem(
                "accelerometer", raws["accelerometer"], readings, reference, (), 0.0,
                per_triad["accelerometer"].terms(), dt,
            )
        )
    conditions = [_check(tri, source) for tri in tris]
    results: dict[str, TriadResult] = {}
    sols: dict[str, _Solution] = {}
    down: list[DownWeighted] = []
    mag_sol: _Solution | None = None
    for tri, condition in zip(tris, conditions, strict=True):
        sol = _solve(tri, robust, f_scale)
        if tri.bench:
            condition = _check(tri, source, sol.x)
        if tri is mag:
            mag_sol = sol
        sols[tri.name] = sol
        results[tri.name] = _triad_result(tri, sol, condition, source)
        if sol.weights is not None:
            wmin = sol.weights.min(axis=1)
            assert readings.attitude_id is not None and readings.row is not None
            for k in np.flatnonzero(wmin < DOWNWEIGHT_BELOW):
                down.append(
                    DownWeighted(
                        tri.name, int(readings.attitude_id[k]), int(readings.row[k]), float(wmin[k])
                    )
                )
    assert mag_sol is not None
    quantities: dict[str, BenchQuantity] = {}
    dip, alpha0 = mag.bench_values(mag_sol.x)
    sig = np.sqrt(np.clip(np.diag(mag_sol.cov), 0.0, None))
    for name, value in (("dip", dip), ("alpha0", alpha0)):
        is_free = name in bench
        s = float(sig[mag.n_terms + bench.index(name)]) if is_free else 0.0
        if name == "alpha0":
            value = math.remainder(value, 2 * math.pi)
        quantities[name] = BenchQuantity(value, s, "rad", is_free)
    quantities["total_field"] = BenchQuantity(reference.total_nt, 0.0, "nT", False)
    temperature = None
    if dt is not None and plateaus is not None:
        temp = dt + t_ref_c
        diagnostics: tuple[PlateauFit, ...] = ()
        if len(plateaus) >= 2 and diagnose:
            diagnostics = _plateau_fits(
                readings, plateaus, {n: s_.resid for n, s_ in sols.items()}, reference,
                bench, robust, alpha0_deg, do_acc, f_scale, source,
            )
        temperature = TemperatureModel(
            t_ref_c=float(t_ref_c),
            valid_c=(float(temp.min()), float(temp.max())),
            choice="bic" if asked is None else "given",
            triads={
                tri.name: ThermalTriad(
                    tri.name,
                    per_triad[tri.name],
                    sols[tri.name].x[: tri.n_terms],
                    sols[tri.name].cov[: tri.n_terms, : tri.n_terms],
                    float(t_ref_c),
                )
                for tri in tris
            },
            plateaus=diagnostics,
            selection=selection,
        )
    return CalibrationResult(
        magnetometer=results["magnetometer"],
        accelerometer=results.get("accelerometer"),
        bench=quantities,
        reference=reference,
        free=bench,
        robust=robust,
        downweighted=tuple(down),
        created_utc=datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        temperature=temperature,
    )
