"""Held-out errors of a simulated session against the noise floor of its known truth.

The noise floor is what the held-out readings give when corrected with the probe's TRUE
K and o (and the true bench alpha0): the error left by noise alone. The fitted
calibration is applied to the same readings, so the ratio fitted / floor shows how much
the fit itself adds. Both per reading (what a probe reports from one sample) and per
attitude (the mean of the attitude's readings, where the floor is lowest).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from procedures.analysis import readings_for
from procedures.bench import Bench
from procedures.errors import ProceduresInputError
from procedures.store import Store


def _rms(x: Any) -> float:
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a**2))) if a.size else math.nan


def heldout_vs_noise_floor(store: Store, session_id: int,
                           revision: int | None = None) -> dict[str, Any]:
    """Azimuth/zenith/toolface RMS on held-out attitudes: fitted, truth, and their ratio."""
    from calibration.result import CalibrationResult
    from calibration.synthetic import ProbeTruth
    from calibration.verify import angle_errors

    info = store.session(session_id)
    if not info.simulated or not info.sim or "truth" not in info.sim:
        raise ProceduresInputError(f"session {session_id} is not simulated: no truth to compare")
    fits = store.fits(session_id)
    if not fits:
        raise ProceduresInputError(f"session {session_id} has no fit")
    fit = fits[-1] if revision is None else next(f for f in fits if f.revision == revision)
    result = CalibrationResult.from_json(fit.result_json)
    truth = ProbeTruth.from_dict(info.sim["truth"])
    bench = Bench.from_dict(info.bench)
    r = readings_for(store, session_id, "verify")
    if r is None:
        raise ProceduresInputError(f"session {session_id} has no held-out attitudes")
    _, angles, idx = r.attitudes()
    counts = np.bincount(idx)

    def means(x: np.ndarray) -> np.ndarray:
        return np.stack([np.bincount(idx, x[:, k]) for k in range(3)], axis=1) / counts[:, None]

    total, dip = bench.field.total_nt, math.radians(bench.field.dip_deg)
    out: dict[str, Any] = {"n_attitudes": int(angles.shape[0]), "n_readings": len(r)}
    for label, mag, acc, a, t, p in (
        ("per_reading", r.mag, r.acc, r.alpha, r.theta, r.phi),
        ("per_attitude", means(r.mag), means(r.acc), *angles.T),
    ):
        fitted = angle_errors(
            a, t, p, (mag - result.magnetometer.offset) @ result.magnetometer.matrix.T,
            (acc - result.accelerometer.offset) @ result.accelerometer.matrix.T
            if result.accelerometer is not None else acc,
            result.alpha0, total, dip)
        floor = angle_errors(
            a, t, p, (mag - truth.mag.offset) @ np.linalg.inv(truth.mag.matrix).T,
            (acc - truth.acc.offset) @ np.linalg.inv(truth.acc.matrix).T,
            math.radians(float(info.sim["alpha0_deg"])), total, dip)
        out[label] = {
            q: {"fitted_rms_deg": _rms(fitted.get(q)), "floor_rms_deg": _rms(floor.get(q)),
                "ratio": _rms(fitted.get(q)) / _rms(floor.get(q))}
            for q in ("azimuth", "zenith", "toolface")
        }
    return out
