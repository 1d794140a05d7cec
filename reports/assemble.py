"""From the calibration package's types (CalibrationResult, Readings) to certificate inputs."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from calibration import acceptance
from calibration.correct import correct
from calibration.error_model import AXES, MISALIGNMENT_NAMES, PARAM_NAMES, TriadParams
from calibration.kinematics import dcm
from calibration.readings import Readings
from calibration.result import COVERAGE_K, RAW_UNITS, CalibrationResult, TriadResult
from calibration.thermal import PLATEAU_GAP_C
from calibration.verify import Verification
from reports.content import (
    AttitudeCheck,
    AttitudeResidual,
    ChannelLagInput,
    Coefficient,
    FitInput,
    ParametersAt,
    ParameterValue,
    PlateauDecision,
    PlateauDiagnostic,
    ThermalInput,
    ThermalTriadInput,
    TriadInput,
)

#: points at which each parameter is stated along the validity range (the PDF plots them)
CURVE_POINTS = 13


def triad_input(t: TriadResult) -> TriadInput:
    """One fitted triad as certificate input (angles in degrees, U with k=2)."""
    p = t.parameters()
    mis = [p[f"misalignment_{n}"] for n in MISALIGNMENT_NAMES]
    sens = [p[f"sensitivity_{a}"] for a in AXES]
    off = [p[f"offset_{a}"] for a in AXES]
    rms = t.residuals.rms
    return TriadInput(
        matrix=np.asarray(t.matrix, dtype=float).tolist(),
        offset=np.asarray(t.offset, dtype=float).tolist(),
        misalignment_deg=[math.degrees(e.value) for e in mis],
        misalignment_u_k2_deg=[math.degrees(e.expanded) for e in mis],
        sensitivity=[e.value for e in sens],
        sensitivity_u_k2=[e.expanded for e in sens],
        offset_u_k2=[e.expanded for e in off],
        unit=t.unit,  # calibration.result.RAW_UNITS
        raw_unit=t.unit,
        residual_rms=math.sqrt(sum(float(r) ** 2 for r in rms) / len(rms)),
    )


def attitude_residuals(readings: Readings, result: CalibrationResult,
                       at_temperature: bool = True) -> list[AttitudeResidual]:
    """|M (mean raw - o) - reference in R3| at each attitude of `readings` (physical units).

    The reference uses the fit's own bench quantities (dip, azimuth zero alpha0), so this
    is what the fit left unexplained, attitude by attitude. A model over temperature is
    evaluated at each reading's temperature (the mean of the corrected readings); with
    ``at_temperature`` False the stored M and o are used, as certificate-v1 did.
    """
    first, angles, inverse = readings.attitudes()
    assert readings.attitude_id is not None
    ids = readings.attitude_id[first]
    C = dcm(angles[:, 0] + result.alpha0, angles[:, 1], angles[:, 2])
    b_ref = C @ result.reference.field_vector(result.dip)
    g_ref = C @ result.reference.gravity_vector()
    tm = result.temperature
    # A model over temperature is applied at each reading's own temperature, as
    # calibration.correct does (the stored M and o are the triads at T_ref only).
    thermal = (correct(result, readings)
               if at_temperature and tm is not None and not tm.constant else None)
    out: list[AttitudeResidual] = []
    for k in range(len(first)):
        sel = inverse == k
        mag = result.magnetometer
        if thermal is not None:
            r_mag = thermal.mag[sel].mean(axis=0) - b_ref[k]
        else:
            r_mag = mag.matrix @ (readings.mag[sel].mean(axis=0) - mag.offset) - b_ref[k]
        r_acc: float | None = None
        if result.accelerometer is not None and readings.acc is not None:
            acc = result.accelerometer
            if thermal is not None and thermal.acc is not None:
                r = thermal.acc[sel].mean(axis=0) - g_ref[k]
            else:
                r = acc.matrix @ (readings.acc[sel].mean(axis=0) - acc.offset) - g_ref[k]
            r_acc = float(np.linalg.norm(r))
        out.append(AttitudeResidual(
            id=int(ids[k]),
            alpha_deg=math.degrees(float(angles[k, 0])),
            theta_deg=math.degrees(float(angles[k, 1])),
            phi_deg=math.degrees(float(angles[k, 2])),
            mag=float(np.linalg.norm(r_mag)),
            acc=r_acc,
        ))
    return out


def fit_input(result: CalibrationResult, readings: Readings,
              at_temperature: bool = True) -> FitInput:
    """The fit's settings, bench quantities and per-attitude residuals (`attitude_residuals`)."""
    bench: dict[str, tuple[float, float, str, bool]] = {}
    for name, q in result.bench.items():
        d = q.to_dict()  # degrees for angles
        bench[name] = (float(d["value"]), float(d["U_k2"]), str(d["unit"]), bool(q.free))
    return FitInput(
        free=tuple(result.free),
        robust=result.robust,
        n_readings=len(readings),
        n_attitudes=readings.n_attitudes,
        bench=bench,
        residuals=attitude_residuals(readings, result, at_temperature),
    )


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def attitude_checks(v: Verification, readings: Readings) -> list[AttitudeCheck]:
    """Per-attitude checks from a calibration.verify.Verification.

    The type-A uncertainty of each after-correction error is calibration.acceptance's
    scatter: the standard deviation of the per-reading errors at that attitude over sqrt(n)
    (the error is of the mean reading), as the stored fit's decision uses.
    """
    qs = acceptance.QUANTITIES
    assert v.attitude_id is not None
    sc = acceptance.scatter(v, readings)
    return [
        AttitudeCheck(
            id=int(v.attitude_id[k]),
            alpha_deg=float(v.alpha_deg[k]),
            theta_deg=float(v.theta_deg[k]),
            phi_deg=float(v.phi_deg[k]),
            before={q: _finite(v.before.get(q)[k]) for q in qs},
            after={q: _finite(v.after.get(q)[k]) for q in qs},
            scatter=sc[k],
        )
        for k in range(v.attitude_id.size)
    ]


def parameter_values(params: TriadParams, sigma: Sequence[float] | np.ndarray, raw_unit: str,
                     k: float = COVERAGE_K) -> list[ParameterValue]:
    """The 12 physical parameters (PARAM_NAMES order) with U = k sigma; misalignments in
    degrees, sensitivities in raw units per physical unit, offsets in raw units."""
    v = params.vector()
    out = []
    for i, name in enumerate(PARAM_NAMES):
        if name.startswith("misalignment"):
            out.append(ParameterValue(name, math.degrees(v[i]), math.degrees(k * sigma[i]),
                                      "deg"))
        else:
            unit = raw_unit if name.startswith("offset") else "1"
            out.append(ParameterValue(name, float(v[i]), k * float(sigma[i]), unit))
    return out


def _at(result: CalibrationResult, temp_c: float) -> dict[str, list[ParameterValue]]:
    tm = result.temperature
    assert tm is not None
    out = {}
    for name, tri in tm.triads.items():
        params, cov = tri.params_at(temp_c)
        sigma = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        out[name] = parameter_values(params, sigma, tri.unit)
    return out


def thermal_input(result: CalibrationResult,
                  decisions: Sequence[PlateauDecision] = ()) -> ThermalInput | None:
    """The temperature model of a result as certificate input; None for a room-temperature
    result (no model, or every degree 0). ``decisions``: the stored per-plateau verdicts."""
    tm = result.temperature
    if tm is None or tm.constant:
        return None
    lo, hi = tm.valid_c
    temps = np.linspace(lo, hi, CURVE_POINTS)
    triads: dict[str, ThermalTriadInput] = {}
    for name, tri in tm.triads.items():
        d = tri.to_dict()
        curve = [_at(result, float(t))[name] for t in temps]
        triads[name] = ThermalTriadInput(
            unit=tri.unit,
            raw_unit=tri.unit,
            degrees=tri.degrees.to_dict(),
            coefficients=[Coefficient(str(c["term"]), int(c["power"]), float(c["value"]),
                                      float(c["U_k2"]), str(c["unit"]))
                          for c in d["coefficients"]],
            selection=[(deg.to_dict(), float(bic)) for deg, bic in tm.selection.get(name, ())],
            curve_temps_c=[float(t) for t in temps],
            curve=curve,
        )
    plateaus = [
        PlateauDiagnostic(
            mean_c=p.mean_c, min_c=p.min_c, max_c=p.max_c, n_readings=p.n_readings,
            n_attitudes=p.n_attitudes, residual_rms=dict(p.joint_rms),
            # the plateau-alone fit's sigma is 1-sigma: stated as U (k=2) like the rest
            alone={n: parameter_values(ps, p.sigma[n], RAW_UNITS.get(n, "raw"))
                   for n, ps in p.params.items()},
            error=p.error,
        )
        for p in tm.plateaus
    ]
    # parameters at every fitted plateau, and at every decided plateau that is not one
    points = [(p.mean_c, "fit") for p in tm.plateaus]
    for dec in decisions:
        # within the plateau gap of a fitted plateau's mean: that plateau
        if all(abs(dec.mean_temp_c - t) > PLATEAU_GAP_C for t, _ in points):
            points.append((dec.mean_temp_c, dec.role))
    points.sort()
    at = [ParametersAt(t, role, bool(tm.in_range(t)), _at(result, t)) for t, role in points]
    lag = tm.channel_lag
    return ThermalInput(t_ref_c=tm.t_ref_c, valid_c=(lo, hi), choice=tm.choice,
                        triads=triads, plateaus=plateaus, parameters_at=at,
                        decisions=list(decisions),
                        channel_lag=None if lag is None else ChannelLagInput(
                            lag.tau_s, 2.0 * lag.u1_s, lag.u1_s > 0, lag.smooth_s))
