"""`make demo`: the calibration core end to end on a simulated probe.

A random probe (0.5 deg misalignments, 2 % sensitivity spread, 300 nT offsets) is read at
the standard 36-attitude design, fitted with dip and alpha0 free, and checked at 36
held-out attitudes. Later issues grow this into a full bench run.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from app.commands.fit import summary
from calibration.designs import heldout_36, standard_36
from calibration.fit import fit
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_truth
from calibration.verify import verify


def main(seed: int = 2026) -> int:
    """Simulate, fit, verify, print."""
    rng = np.random.default_rng(seed)
    truth = random_truth(rng)
    bench_field = FieldReference(50_000.0, 65.3)  # what the bench really has
    given = FieldReference(50_000.0, 65.0)  # what the operator types in
    probe = SyntheticProbe(
        truth, Noise(10.0, 0.002), rng=rng, reference=bench_field, alpha0_deg=4.0
    )
    readings = probe.readings(standard_36(), per_attitude=20)
    result = fit(readings, given, free=("dip", "alpha0"))
    print("magbench demo: simulated probe, 36 attitudes x 20 readings, 10 nT noise")
    print(summary(result, "simulated readings", verify(readings, result).summary()))
    true_mis = np.degrees(truth.mag.params.misalignment)
    fit_mis = np.degrees(result.magnetometer.params.misalignment)
    print(
        "true vs fitted magnetometer misalignment (deg): "
        + ", ".join(f"{t:.3f}/{f:.3f}" for t, f in zip(true_mis, fit_mis, strict=True))
    )
    print(
        f"true dip {bench_field.dip_deg:.3f} deg, alpha0 4.000 deg; fitted "
        f"{math.degrees(result.dip):.3f}, {math.degrees(result.alpha0):.3f}"
    )
    held = verify(probe.readings(heldout_36(), per_attitude=20), result).summary()
    b, a = held["before"]["azimuth"], held["after_readings"]["azimuth"]
    print(
        f"held-out (36 other attitudes): azimuth RMS {b['rms']:.3f} deg raw -> "
        f"{a['rms']:.4f} deg calibrated (per reading), max {a['max_abs']:.4f} deg"
    )
    # --- final step (issue 5): a bench session on the simulators, and its certificate ---
    from app.demo_certificate import main as certificate_demo

    return certificate_demo()


if __name__ == "__main__":
    sys.exit(main())
