"""Accuracy: held-out azimuth RMS after calibration divided by the noise floor.

Issue 2's case: dip and alpha0 free, the 36-attitude design with reversal pairs,
20 readings per attitude, probes with 0.5 deg (1 sigma) misalignments, 2 % sensitivity
spread, 300 nT offsets, magnetometer noise 5 to 100 nT. Held out: `heldout_36`, 20 readings
each. The noise floor is the azimuth RMS of the same held-out readings corrected with the
TRUE K and o of both triads and referenced to the TRUE alpha0; the calibrated figure uses
the fitted K, o and the fitted alpha0 (each correction with its own bench zero). The same
ratio is printed for an ellipsoid fit (symmetric matrix + offset, both triads, alpha0 from
the circular mean of its azimuth errors on the calibration readings).

Usage: python bench/bench_accuracy.py [probes per noise level, default 40]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calibration.azimuth import azimuth, wrap_pi, zenith_toolface  # noqa: E402
from calibration.baseline import ellipsoid_fit  # noqa: E402
from calibration.designs import heldout_36, standard_36  # noqa: E402
from calibration.fit import fit  # noqa: E402
from calibration.readings import Readings  # noqa: E402
from calibration.reference import FieldReference  # noqa: E402
from calibration.synthetic import Noise, SyntheticProbe, random_truth  # noqa: E402

NOISE_NT = (5.0, 10.0, 20.0, 50.0, 100.0)
ACC_NOISE = 0.002  # m/s^2, 1 sigma
PER_ATTITUDE = 20
TRUE_FIELD = FieldReference(50_000.0, 65.0)


def az_errors(r: Readings, Mm, om, Ma, oa, alpha0: float) -> np.ndarray:
    """Azimuth error (rad) per reading from the probe's own corrected readings."""
    assert r.acc is not None
    b = (r.mag - om) @ Mm.T
    a = (r.acc - oa) @ Ma.T
    th, ph = zenith_toolface(a)
    return wrap_pi(azimuth(b, th, ph) - (r.alpha + alpha0))


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def one_probe(rng: np.random.Generator, noise_nt: float) -> tuple[float, float, float]:
    truth = random_truth(rng)
    alpha0_deg = float(rng.uniform(-20.0, 20.0))
    # The bench's dip is known only roughly: the reference given to the fit is 0.3 deg off.
    ref = FieldReference(TRUE_FIELD.total_nt, TRUE_FIELD.dip_deg + float(rng.normal(0, 0.3)))
    probe = SyntheticProbe(
        truth, Noise(noise_nt, ACC_NOISE), rng=rng, reference=TRUE_FIELD, alpha0_deg=alpha0_deg
    )
    cal = probe.readings(standard_36(), PER_ATTITUDE)
    held = probe.readings(heldout_36(), PER_ATTITUDE)
    res = fit(cal, ref, free=("dip", "alpha0"))
    assert res.accelerometer is not None
    floor = rms(
        az_errors(
            held,
            np.linalg.inv(truth.mag.matrix),
            truth.mag.offset,
            np.linalg.inv(truth.acc.matrix),
            truth.acc.offset,
            np.radians(alpha0_deg),
        )
    )
    ours = rms(
        az_errors(
            held,
            res.magnetometer.matrix,
            res.magnetometer.offset,
            res.accelerometer.matrix,
            res.accelerometer.offset,
            res.alpha0,
        )
    )
    # For comparison only: the fitted K, o referenced to the TRUE alpha0 instead.
    ours_true0 = rms(
        az_errors(
            held,
            res.magnetometer.matrix,
            res.magnetometer.offset,
            res.accelerometer.matrix,
            res.accelerometer.offset,
            np.radians(alpha0_deg),
        )
    )
    assert cal.acc is not None
    Me, oe = ellipsoid_fit(cal.mag, ref.total_nt)
    Mae, oae = ellipsoid_fit(cal.acc, ref.gravity)
    e_cal = az_errors(cal, Me, oe, Mae, oae, 0.0)
    a0e = float(np.angle(np.mean(np.exp(1j * e_cal))))
    ell = rms(az_errors(held, Me, oe, Mae, oae, a0e))
    return ours / floor, ell / floor, ours_true0 / floor


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 40
    rng = np.random.default_rng(20261213)
    print(
        f"held-out azimuth RMS / noise floor, {n} probes per noise level, "
        f"acc noise {ACC_NOISE} m/s^2, {PER_ATTITUDE} readings per attitude"
    )
    print(
        f"{'noise nT':>9} {'fit median':>11} {'fit worst':>10} {'ellipsoid median':>17} "
        f"{'ellipsoid worst':>16} {'fit@true-alpha0 med/worst':>26}"
    )
    ok = True
    for noise in NOISE_NT:
        ratios = np.array([one_probe(rng, noise) for _ in range(n)])
        med, worst = np.median(ratios[:, 0]), ratios[:, 0].max()
        ok &= bool(med <= 1.02 and worst <= 1.05)
        print(
            f"{noise:9.0f} {med:11.4f} {worst:10.4f} {np.median(ratios[:, 1]):17.3f} "
            f"{ratios[:, 1].max():16.3f} "
            f"{np.median(ratios[:, 2]):>15.4f} / {ratios[:, 2].max():.4f}"
        )
    print(f"target (median <= 1.02, worst <= 1.05): {'met' if ok else 'MISSED'}")
    print(
        "last column: the fitted K, o against the TRUE alpha0 (not what a bench can do; "
        "shows what the alpha0 estimate adds)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
