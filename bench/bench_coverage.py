"""Honest uncertainty: how often each true parameter lies inside its stated k=2 interval.

Monte Carlo over random probes (issue 2's spreads), dip and alpha0 free, the 36-attitude
design, 20 readings per attitude, 20 nT and 0.002 m/s^2 noise. Counts every physical
parameter of both triads (3 sensitivities, 6 misalignments, 3 offsets each) and the two
bench quantities. Expected for a Gaussian k=2 interval: 95.4 %; target 93 to 97 %.

Usage: python bench/bench_coverage.py [probes, default 300]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calibration.designs import standard_36  # noqa: E402
from calibration.error_model import PARAM_NAMES  # noqa: E402
from calibration.fit import fit  # noqa: E402
from calibration.reference import FieldReference  # noqa: E402
from calibration.synthetic import Noise, SyntheticProbe, random_truth  # noqa: E402

TRUE_FIELD = FieldReference(50_000.0, 65.0)


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 300
    rng = np.random.default_rng(7)
    names = [f"mag {p}" for p in PARAM_NAMES] + [f"acc {p}" for p in PARAM_NAMES]
    names += ["dip", "alpha0"]
    inside = np.zeros((n, len(names)), dtype=bool)
    z = np.zeros((n, len(names)))
    for k in range(n):
        truth = random_truth(rng)
        alpha0_deg = float(rng.uniform(-20, 20))
        probe = SyntheticProbe(
            truth, Noise(20.0, 0.002), rng=rng, reference=TRUE_FIELD, alpha0_deg=alpha0_deg
        )
        ref = FieldReference(TRUE_FIELD.total_nt, TRUE_FIELD.dip_deg + float(rng.normal(0, 0.3)))
        res = fit(probe.readings(standard_36(), 20), ref, free=("dip", "alpha0"))
        assert res.accelerometer is not None
        true = np.concatenate(
            [
                truth.mag.params.vector(),
                truth.acc.params.vector(),
                [TRUE_FIELD.dip, np.radians(alpha0_deg)],
            ]
        )
        est = np.concatenate(
            [
                res.magnetometer.params.vector(),
                res.accelerometer.params.vector(),
                [res.bench["dip"].value, res.bench["alpha0"].value],
            ]
        )
        sig = np.concatenate(
            [
                res.magnetometer.sigma,
                res.accelerometer.sigma,
                [res.bench["dip"].sigma, res.bench["alpha0"].sigma],
            ]
        )
        z[k] = (est - true) / sig
        inside[k] = np.abs(z[k]) <= 2.0
    cov = inside.mean()
    print(
        f"k=2 coverage over {n} probes x {len(names)} parameters: {100 * cov:.2f} % "
        f"(target 93 to 97 %; Gaussian 95.45 %)"
    )
    print(f"std of normalised errors (1 if sigma is right): {z.std():.3f}")
    print(
        f"per parameter: min {100 * inside.mean(axis=0).min():.1f} %, "
        f"max {100 * inside.mean(axis=0).max():.1f} %"
    )
    for name, c, s in zip(names, inside.mean(axis=0), z.std(axis=0), strict=True):
        print(f"  {name:28s} {100 * c:6.1f} %   z std {s:.3f}")
    print(f"target: {'met' if 0.93 <= cov <= 0.97 else 'MISSED'}")
    robust_coverage(max(n // 3, 50), rng)
    return 0


def robust_coverage(n: int, rng: np.random.Generator) -> None:
    """The same with 10 gross outliers (2000 nT) per probe and the robust fits."""
    for loss in ("soft_l1", "huber"):
        inside = []
        for _ in range(n):
            truth = random_truth(rng)
            alpha0_deg = float(rng.uniform(-20, 20))
            probe = SyntheticProbe(
                truth, Noise(20.0, 0.002), rng=rng, reference=TRUE_FIELD, alpha0_deg=alpha0_deg
            )
            r = probe.readings(standard_36(), 20)
            mag = r.mag.copy()
            mag[rng.choice(len(r), 10, replace=False)] += rng.normal(0.0, 2000.0, (10, 3))
            r = type(r)(r.alpha, r.theta, r.phi, mag, r.acc, r.temp_c, r.attitude_id)
            res = fit(r, TRUE_FIELD, free=("dip", "alpha0"), robust=loss)
            t = res.magnetometer
            est = np.append(t.params.vector(), res.bench["alpha0"].value)
            true = np.append(truth.mag.params.vector(), np.radians(alpha0_deg))
            sig = np.append(t.sigma, res.bench["alpha0"].sigma)
            inside.append(np.abs(est - true) <= 2 * sig)
        print(
            f"robust {loss}, 10 outliers per probe, {n} probes x 13 magnetometer parameters: "
            f"k=2 coverage {100 * np.mean(inside):.2f} %"
        )


if __name__ == "__main__":
    sys.exit(main())
