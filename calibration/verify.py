"""Verification: attitude errors computed from the probe's own readings, before and after
correction, at any attitude set (held-out ones included), and field consistency.

The probe's attitude comes from its readings only: zenith angle and toolface from the
accelerometer, then azimuth by seed eq. 5 from the magnetometer. Errors are against the
commanded attitude; the azimuth reference is ``commanded alpha + alpha0`` with the
result's alpha0 (the bench's azimuth zero belongs to the bench, not the probe, so the same
reference serves before and after correction). Likewise the dip error is against the
result's dip (estimated when free, else the given one) and the |T| error against the
reference's total field. "Before" uses the raw readings as they
are (they are nominally in nT and m/s^2). Azimuth and toolface are undefined with the
tool axis vertical: attitudes with a commanded zenith angle within ``VERTICAL_DEG`` of 0
or 180 deg get NaN for both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calibration.azimuth import azimuth, dip_angle, wrap_pi, zenith_toolface
from calibration.kinematics import dcm, field_vector
from calibration.readings import Readings
from calibration.reference import FieldReference
from calibration.result import CalibrationResult

FloatArray = NDArray[np.float64]
VERTICAL_DEG = 5.0
QUANTITIES = ("azimuth", "zenith", "toolface", "total_field", "dip")
UNITS = {"azimuth": "deg", "zenith": "deg", "toolface": "deg", "total_field": "nT", "dip": "deg"}


@dataclass(frozen=True)
class AngleErrors:
    """Errors (computed - reference) in degrees, and |T| (nT) and dip (deg) errors."""

    azimuth: FloatArray
    zenith: FloatArray
    toolface: FloatArray
    total_field: FloatArray
    dip: FloatArray

    def get(self, name: str) -> FloatArray:
        """One quantity by name."""
        return np.asarray(getattr(self, name))


def angle_errors(
    alpha: FloatArray,
    theta: FloatArray,
    phi: FloatArray,
    b3: FloatArray,
    a3: FloatArray | None,
    alpha0: float,
    total_nt: float,
    dip: float,
) -> AngleErrors:
    """Errors of the attitude computed from field ``b3`` and gravity ``a3`` (n, 3).

    Without ``a3`` the commanded zenith angle and toolface are used for the azimuth and
    their own errors are NaN.
    """
    if a3 is not None:
        th, ph = zenith_toolface(a3)
        dz = np.degrees(th - theta)
        dt = np.degrees(wrap_pi(ph - phi))
        ddip = np.degrees(dip_angle(b3, a3) - dip)
    else:
        th, ph = theta, phi
        dz = dt = ddip = np.full(alpha.shape, np.nan)
    az = azimuth(b3, th, ph)
    da = np.degrees(wrap_pi(az - (alpha + alpha0)))
    vertical = (theta < math.radians(VERTICAL_DEG)) | (theta > math.radians(180 - VERTICAL_DEG))
    da = np.where(vertical, np.nan, da)
    dt = np.where(vertical, np.nan, dt)
    dT = np.linalg.norm(b3, axis=-1) - total_nt
    return AngleErrors(da, dz, dt, dT, ddip)


def _stats(x: FloatArray) -> dict[str, float]:
    ok = x[np.isfinite(x)]
    if ok.size == 0:
        return {"rms": math.nan, "max_abs": math.nan, "mean": math.nan}
    return {
        "rms": float(np.sqrt(np.mean(ok**2))),
        "max_abs": float(np.abs(ok).max()),
        "mean": float(ok.mean()),
    }


@dataclass(frozen=True)
class Verification:
    """Per-attitude errors before/after correction, per-reading errors, and their statistics.

    Per-attitude errors are computed from the mean of the readings at each attitude (the
    bench's practice); per-reading errors from every reading.
    """

    attitude_id: NDArray[np.int64]
    alpha_deg: FloatArray
    theta_deg: FloatArray
    phi_deg: FloatArray
    n_readings: NDArray[np.int64]
    before: AngleErrors
    after: AngleErrors
    after_readings: AngleErrors
    mag_residual: FloatArray  # (m, 3) mean raw - (K v3 + o) per attitude, nT
    acc_residual: FloatArray | None  # (m, 3) m/s^2

    def summary(self) -> dict[str, dict[str, dict[str, float]]]:
        """RMS, max |.|, mean of each quantity: ``{"before"|"after"|"after_readings": ...}``."""
        return {
            label: {q: _stats(errs.get(q)) for q in QUANTITIES}
            for label, errs in (
                ("before", self.before),
                ("after", self.after),
                ("after_readings", self.after_readings),
            )
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (degrees, nT)."""

        def clean(a: FloatArray) -> list[Any]:
            return [None if not np.isfinite(v) else float(v) for v in np.asarray(a).ravel()]

        attitudes = []
        for k in range(self.attitude_id.size):
            row: dict[str, Any] = {
                "attitude_id": int(self.attitude_id[k]),
                "alpha_deg": float(self.alpha_deg[k]),
                "theta_deg": float(self.theta_deg[k]),
                "phi_deg": float(self.phi_deg[k]),
                "n_readings": int(self.n_readings[k]),
                "mag_residual_nt": clean(self.mag_residual[k]),
            }
            for label, errs in (("before", self.before), ("after", self.after)):
                row[label] = {q: clean(errs.get(q)[k : k + 1])[0] for q in QUANTITIES}
            attitudes.append(row)
        return {"units": UNITS, "summary": self.summary(), "attitudes": attitudes}


def _model_residual(
    triad_K: FloatArray, triad_o: FloatArray, means: FloatArray, v3: FloatArray
) -> FloatArray:
    return np.asarray(means - v3 @ triad_K.T - triad_o)


def verify(
    readings: Readings, result: CalibrationResult, reference: FieldReference | None = None
) -> Verification:
    """Errors of azimuth, zenith angle, toolface, |T| and dip at the readings' attitudes."""
    ref = reference if reference is not None else result.reference
    first, angles, idx = readings.attitudes()
    m = angles.shape[0]
    counts = np.bincount(idx, minlength=m)

    def mean(x: FloatArray) -> FloatArray:
        out = np.zeros((m, 3))
        np.add.at(out, idx, x)
        return out / counts[:, None]

    mag_mean = mean(readings.mag)
    acc_mean = None if readings.acc is None else mean(readings.acc)
    a, t, p = angles.T
    alpha0 = result.alpha0
    dip_ref = result.dip  # the bench's own dip: estimated when free, else the given one
    mt = result.magnetometer
    acc_t = result.accelerometer

    def correct_mag(raw: FloatArray) -> FloatArray:
        return np.asarray((raw - mt.offset) @ mt.matrix.T)

    def correct_acc(raw: FloatArray | None) -> FloatArray | None:
        if raw is None:
            return None
        if acc_t is None:
            return raw
        return np.asarray((raw - acc_t.offset) @ acc_t.matrix.T)

    before = angle_errors(a, t, p, mag_mean, acc_mean, alpha0, ref.total_nt, dip_ref)
    after = angle_errors(
        a, t, p, correct_mag(mag_mean), correct_acc(acc_mean), alpha0, ref.total_nt, dip_ref
    )
    after_r = angle_errors(
        readings.alpha,
        readings.theta,
        readings.phi,
        correct_mag(readings.mag),
        correct_acc(readings.acc),
        alpha0,
        ref.total_nt,
        dip_ref,
    )
    C = dcm(a + alpha0, t, p)
    mag_res = _model_residual(
        mt.params.K, mt.offset, mag_mean, C @ field_vector(ref.total_nt, result.dip)
    )
    acc_res = None
    if acc_mean is not None and acc_t is not None:
        acc_res = _model_residual(
            acc_t.params.K, acc_t.offset, acc_mean, dcm(a, t, p) @ ref.gravity_vector()
        )
    assert readings.attitude_id is not None
    return Verification(
        attitude_id=readings.attitude_id[first],
        alpha_deg=np.degrees(a),
        theta_deg=np.degrees(t),
        phi_deg=np.degrees(p),
        n_readings=counts.astype(np.int64),
        before=before,
        after=after,
        after_readings=after_r,
        mag_residual=mag_res,
        acc_residual=acc_res,
    )
