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

Temperature: each reading is corrected at its own temperature through the result's
temperature model (a room-temperature result applies its M and o to every reading), and
an attitude visited at several temperature plateaus is one verified attitude per plateau
(readings of one attitude at 25 and at 150 deg C are never averaged together). Plateau
membership is given per reading (`plateau=`, e.g. the procedure's plateau of each
reading) or found from the readings' temperatures (`thermal.find_plateaus`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.azimuth import azimuth, dip_angle, wrap_pi, zenith_toolface
from calibration.kinematics import dcm, field_vector
from calibration.readings import Readings
from calibration.reference import FieldReference
from calibration.result import CalibrationResult
from calibration.thermal import find_plateaus, temperatures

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
    #: per verified attitude (row): its temperature plateau label and the mean probe
    #: temperature of its readings (None without temperatures)
    plateau: NDArray[np.int64] | None = None
    temp_c: FloatArray | None = None
    #: per reading: the row it belongs to (the grouping every per-row statistic uses)
    group: NDArray[np.int64] | None = None

    def rows_of(self, readings: Readings) -> NDArray[np.int64]:
        """The row of each reading of `readings` (the readings this was computed from)."""
        if self.group is not None:
            return self.group
        return readings.attitudes()[2]

    def select(self, rows: ArrayLike) -> Verification:
        """The verification of some rows only (a boolean mask or indices over rows); per-
        reading arrays keep the readings of those rows, in order (see `reading_mask`)."""
        keep = np.zeros(self.attitude_id.size, dtype=bool)
        keep[np.asarray(rows)] = True
        idx = np.flatnonzero(keep)
        assert self.group is not None, "select needs the per-reading grouping"
        rmask = keep[self.group]
        renumber = np.full(keep.size, -1, dtype=np.int64)
        renumber[idx] = np.arange(idx.size)

        def sub(e: AngleErrors, sel: NDArray[np.int64] | NDArray[np.bool_]) -> AngleErrors:
            return AngleErrors(*(np.asarray(e.get(q))[sel] for q in QUANTITIES))

        return Verification(
            attitude_id=self.attitude_id[idx], alpha_deg=self.alpha_deg[idx],
            theta_deg=self.theta_deg[idx], phi_deg=self.phi_deg[idx],
            n_readings=self.n_readings[idx], before=sub(self.before, idx),
            after=sub(self.after, idx), after_readings=sub(self.after_readings, rmask),
            mag_residual=self.mag_residual[idx],
            acc_residual=None if self.acc_residual is None else self.acc_residual[idx],
            plateau=None if self.plateau is None else self.plateau[idx],
            temp_c=None if self.temp_c is None else self.temp_c[idx],
            group=renumber[self.group[rmask]],
        )

    def reading_mask(self, rows: ArrayLike) -> NDArray[np.bool_]:
        """Which readings belong to some rows (for `Readings.subset` beside `select`)."""
        keep = np.zeros(self.attitude_id.size, dtype=bool)
        keep[np.asarray(rows)] = True
        assert self.group is not None
        return np.asarray(keep[self.group])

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
            if self.plateau is not None:
                row["plateau"] = int(self.plateau[k])
            if self.temp_c is not None:
                row["temp_c"] = clean(self.temp_c[k : k + 1])[0]
            for label, errs in (("before", self.before), ("after", self.after)):
                row[label] = {q: clean(errs.get(q)[k : k + 1])[0] for q in QUANTITIES}
            attitudes.append(row)
        return {"units": UNITS, "summary": self.summary(), "attitudes": attitudes}


def _corrector(
    result: CalibrationResult, name: str, temp: FloatArray | None, n: int
) -> tuple[Any, FloatArray, FloatArray]:
    """(raw (n, 3) -> corrected (n, 3), model K (n, 3, 3), o (n, 3)) of one triad at each
    reading's temperature: the temperature model when it varies, else the stored M, o."""
    tm = result.temperature
    if tm is not None and name in tm.triads and not tm.triads[name].degrees.constant:
        assert temp is not None
        K, o = tm.triads[name].at(temp)

        def fix(raw: FloatArray) -> FloatArray:
            return np.asarray(np.linalg.solve(K, (raw - o)[:, :, None])[:, :, 0])

        return fix, K, o
    t = result.triads()[name]

    def fix_const(raw: FloatArray) -> FloatArray:
        return np.asarray((raw - t.offset) @ t.matrix.T)

    return fix_const, np.broadcast_to(t.params.K, (n, 3, 3)), np.broadcast_to(t.offset, (n, 3))


def _plateau_labels(readings: Readings, plateau: ArrayLike | None) -> NDArray[np.int64]:
    """Per reading: its plateau label (given as integers, e.g. the procedure's plateau
    index; else found from the temperatures, 0.. in rising temperature; else 0)."""
    n = len(readings)
    if plateau is not None:
        lab = np.asarray(plateau).reshape(-1)
        if lab.size != n:
            from calibration.errors import CalibrationInputError

            raise CalibrationInputError(f"verify: plateau has {lab.size} labels, expected {n}")
        return np.asarray(lab, dtype=np.int64)
    t = readings.temp_c
    if t is None or n == 0 or not np.all(np.isfinite(t)):
        return np.zeros(n, dtype=np.int64)
    return find_plateaus(t).label


def verify(
    readings: Readings,
    result: CalibrationResult,
    reference: FieldReference | None = None,
    plateau: ArrayLike | None = None,
) -> Verification:
    """Errors of azimuth, zenith angle, toolface, |T| and dip at the readings' attitudes,
    one row per (attitude, temperature plateau); `plateau`: each reading's plateau (any
    labels; default found from the temperatures)."""
    ref = reference if reference is not None else result.reference
    assert readings.attitude_id is not None
    lab = _plateau_labels(readings, plateau)
    keys = np.stack([readings.attitude_id, lab], axis=1)
    _, first, idx = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    idx = idx.reshape(-1)
    m = first.size
    counts = np.bincount(idx, minlength=m)

    def mean(x: FloatArray) -> FloatArray:
        out = np.zeros((m, x.shape[1]) if x.ndim == 2 else (m,))
        np.add.at(out, idx, x)
        return out / (counts[:, None] if x.ndim == 2 else counts)

    tm = result.temperature
    temp = readings.temp_c
    if tm is not None and not tm.constant:
        temp = temperatures(temp, readings.row, "verify")
    acc_t = result.accelerometer
    n = len(readings)
    fix_mag, K_m, o_m = _corrector(result, "magnetometer", temp, n)
    b3 = fix_mag(readings.mag)
    a3: FloatArray | None = None
    if readings.acc is not None:
        a3 = readings.acc
        if acc_t is not None:
            fix_acc, K_a, o_a = _corrector(result, "accelerometer", temp, n)
            a3 = fix_acc(readings.acc)

    a, t, p = readings.alpha[first], readings.theta[first], readings.phi[first]
    alpha0 = result.alpha0
    dip_ref = result.dip  # the bench's own dip: estimated when free, else the given one
    acc_mean = None if readings.acc is None else mean(readings.acc)
    before = angle_errors(a, t, p, mean(readings.mag), acc_mean, alpha0, ref.total_nt, dip_ref)
    after = angle_errors(
        a, t, p, mean(b3), None if a3 is None else mean(a3), alpha0, ref.total_nt, dip_ref
    )
    after_r = angle_errors(
        readings.alpha, readings.theta, readings.phi, b3, a3, alpha0, ref.total_nt, dip_ref
    )
    # model residual per row: the mean of raw - (K(T) v3 + o(T)) over its readings
    C = dcm(readings.alpha + alpha0, readings.theta, readings.phi)
    v3 = C @ field_vector(ref.total_nt, result.dip)
    mag_res = mean(readings.mag - np.einsum("nij,nj->ni", K_m, v3) - o_m)
    acc_res = None
    if readings.acc is not None and acc_t is not None:
        g3 = dcm(readings.alpha, readings.theta, readings.phi) @ ref.gravity_vector()
        acc_res = mean(readings.acc - np.einsum("nij,nj->ni", K_a, g3) - o_a)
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
        plateau=lab[first],
        temp_c=None if temp is None else mean(np.asarray(temp, dtype=float)),
        group=idx.astype(np.int64),
    )
