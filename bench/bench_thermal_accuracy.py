"""Accuracy over temperature: held-out azimuth RMS at temperatures not used in the fit,
divided by the noise floor; beside it the same ratio for a room-temperature calibration.

Set-up in bench/bench_thermal_common.py (fitted 25/60/110/150 deg C, held out 85 and 130 deg C,
36 attitudes x 50 readings per plateau). The noise floor is the azimuth RMS of the same
held-out readings corrected with the TRUE temperature-dependent parameters (evaluated at
each reading's reported temperature) and referenced to the TRUE alpha0. The thermal
calibration is `fit` with its default automatic degrees (BIC); the room-temperature one is
`fit` of the 25 deg C plateau alone. Target: median <= 1.02, worst <= 1.05.

Usage: python bench/bench_thermal_accuracy.py [probes, default 30] [readings per attitude, 50]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_thermal_common import FITTED_C, HELD_C, simulate  # noqa: E402

from calibration.azimuth import azimuth, wrap_pi, zenith_toolface  # noqa: E402
from calibration.correct import correct  # noqa: E402
from calibration.fit import fit  # noqa: E402
from calibration.readings import Readings  # noqa: E402
from calibration.synthetic import ProbeTruth  # noqa: E402


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def floor_errors(r: Readings, truth: ProbeTruth, alpha0_deg: float) -> np.ndarray:
    assert r.acc is not None and r.temp_c is not None
    Km, om = truth.mag.at(r.temp_c)
    Ka, oa = truth.acc.at(r.temp_c)
    b = np.linalg.solve(Km, (r.mag - om)[:, :, None])[:, :, 0]
    a = np.linalg.solve(Ka, (r.acc - oa)[:, :, None])[:, :, 0]
    th, ph = zenith_toolface(a)
    return wrap_pi(azimuth(b, th, ph) - (r.alpha + np.radians(alpha0_deg)))


def errors(result, r: Readings) -> np.ndarray:
    out = correct(result, r)
    return wrap_pi(out.azimuth - (r.alpha + result.alpha0))


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    per = int(sys.argv[2]) if len(sys.argv) > 2 else 50
    rng = np.random.default_rng(20261216)
    ratios = {t: [] for t in HELD_C}
    room = {t: [] for t in HELD_C}
    degrees: dict[str, int] = {}
    t0 = time.perf_counter()
    for _ in range(n):
        run = simulate(rng, per)
        res = fit(run.fitted, run.given)
        assert res.temperature is not None
        key = str(res.temperature.triads["magnetometer"].degrees)
        degrees[key] = degrees.get(key, 0) + 1
        cold = fit(run.fitted.subset(run.fitted.temp_c < FITTED_C[0] + 5.0), run.given)
        for t, held in run.held.items():
            floor = rms(floor_errors(held, run.truth, run.alpha0_deg))
            ratios[t].append(rms(errors(res, held)) / floor)
            room[t].append(rms(errors(cold, held)) / floor)
    elapsed = time.perf_counter() - t0
    print(
        f"held-out azimuth RMS / noise floor, {n} probes, fitted {FITTED_C} deg C, "
        f"{per} readings x 36 attitudes per plateau ({elapsed:.0f} s)"
    )
    print(f"{'held-out T':>11} {'thermal median':>15} {'thermal worst':>14} "
          f"{'room-T median':>14} {'room-T worst':>13}")
    ok = True
    for t in HELD_C:
        a, b = np.array(ratios[t]), np.array(room[t])
        ok &= bool(np.median(a) <= 1.02 and a.max() <= 1.05)
        print(f"{t:9.0f} C {np.median(a):15.4f} {a.max():14.4f} {np.median(b):14.2f} "
              f"{b.max():13.2f}")
    allr = np.concatenate([ratios[t] for t in HELD_C])
    print(f"{'both':>11} {np.median(allr):15.4f} {allr.max():14.4f}")
    print(f"target (median <= 1.02, worst <= 1.05): {'met' if ok else 'MISSED'}")
    print("magnetometer degrees chosen (BIC): "
          + "; ".join(f"{k}: {v}" for k, v in sorted(degrees.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
