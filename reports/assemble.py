"""From the calibration package's types (CalibrationResult, Readings) to certificate inputs."""

from __future__ import annotations

import math

import numpy as np

from calibration import acceptance
from calibration.error_model import AXES, MISALIGNMENT_NAMES
from calibration.kinematics import dcm
from calibration.readings import Readings
from calibration.result import CalibrationResult, TriadResult
from calibration.verify import Verification
from reports.content import AttitudeCheck, AttitudeResidual, FitInput, TriadInput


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


def attitude_residuals(readings: Readings, result: CalibrationResult) -> list[AttitudeResidual]:
    """|M (mean raw - o) - reference in R3| at each attitude of `readings` (physical units).

    The reference uses the fit's own bench quantities (dip, azimuth zero alpha0), so this
    is what the fit left unexplained, attitude by attitude.
    """
    first, angles, inverse = readings.attitudes()
    assert readings.attitude_id is not None
    ids = readings.attitude_id[first]
    C = dcm(angles[:, 0] + result.alpha0, angles[:, 1], angles[:, 2])
    b_ref = C @ result.reference.field_vector(result.dip)
    g_ref = C @ result.reference.gravity_vector()
    out: list[AttitudeResidual] = []
    for k in range(len(first)):
        sel = inverse == k
        mag = result.magnetometer
        r_mag = mag.matrix @ (readings.mag[sel].mean(axis=0) - mag.offset) - b_ref[k]
        r_acc: float | None = None
        if result.accelerometer is not None and readings.acc is not None:
            acc = result.accelerometer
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


def fit_input(result: CalibrationResult, readings: Readings) -> FitInput:
    """The fit's settings, bench quantities and per-attitude residuals."""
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
        residuals=attitude_residuals(readings, result),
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
