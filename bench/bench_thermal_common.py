"""Shared set-up of the thermal benchmarks (not a benchmark itself): a simulated
four-plateau run of a probe with a random temperature-dependent truth, and two held-out
plateaus.

Fitted plateaus 25, 60, 110, 150 deg C with the 36-attitude design, held out 85 and 130 deg C
with the 36 held-out attitudes. At each plateau the probe's true temperature sits within
0.3 deg C (1 sigma) of the setpoint and creeps by up to +-0.2 deg C across the plateau; it
reports that temperature with 0.05 deg C noise. Noise as in issue 2 (bench/bench_accuracy.py):
magnetometer 10 nT, accelerometer 0.002 m/s^2; base truth `random_truth` (0.5 deg
misalignments, 2 % sensitivities, 300 nT offsets) plus `random_thermal_truth` drift.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.designs import heldout_36, standard_36
from calibration.readings import Readings, concatenate
from calibration.reference import FieldReference
from calibration.synthetic import Noise, ProbeTruth, SyntheticProbe, random_thermal_truth

FITTED_C = (25.0, 60.0, 110.0, 150.0)
HELD_C = (85.0, 130.0)
MAG_NOISE_NT = 10.0
ACC_NOISE = 0.002
TEMP_NOISE_C = 0.05
TRUE_FIELD = FieldReference(50_000.0, 65.0)


@dataclass
class Run:
    truth: ProbeTruth
    alpha0_deg: float
    given: FieldReference  # what the fit is told (dip 0.3 deg off, 1 sigma)
    fitted: Readings
    held: dict[float, Readings]


def plateau(probe: SyntheticProbe, rng: np.random.Generator, design, per: int, setpoint: float):
    n = design.shape[0] * per
    true_c = setpoint + rng.normal(0.0, 0.3) + rng.uniform(-0.2, 0.2) * np.linspace(-1, 1, n)
    return probe.readings(design, per, temp_c=true_c)


def simulate(rng: np.random.Generator, per: int) -> Run:
    truth = random_thermal_truth(rng)
    alpha0 = float(rng.uniform(-20.0, 20.0))
    given = FieldReference(TRUE_FIELD.total_nt, TRUE_FIELD.dip_deg + float(rng.normal(0, 0.3)))
    probe = SyntheticProbe(
        truth, Noise(MAG_NOISE_NT, ACC_NOISE, TEMP_NOISE_C), rng=rng, reference=TRUE_FIELD,
        alpha0_deg=alpha0,
    )
    fitted = concatenate([plateau(probe, rng, standard_36(), per, t) for t in FITTED_C])
    held = {t: plateau(probe, rng, heldout_36(), per, t) for t in HELD_C}
    return Run(truth, alpha0, given, fitted, held)
