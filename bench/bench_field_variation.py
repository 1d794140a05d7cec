"""Calibrating in a varying field: the systematic azimuth error a calibration leaves when
the geomagnetic field moves during the run, for four fitters.

Thermal set-up as bench/bench_thermal_common.py (fitted 25/60/110/150 deg C, 36 attitudes x
``per`` readings each, a plateau every 2 h, so the run spans about 6 h), in a field that
moves by a 40 nT quiet-day (Sq) variation over the run (a smooth half-cosine in a random,
mostly horizontal direction) plus two 30 nT steps (random directions) at random times
within the second and third plateaus. The fitters:
  told:      the true variation of every reading (`Readings.field_variation_nt`);
  reference: a reference magnetometer's record, the truth plus 2 nT white noise;
  blind:     the constant site field;
  float:     total field and dip floated per plateau (`field_blocks`; the dip alone when
             the total field cannot be identified).
The systematic error: each calibration's corrections applied to NOISE-FREE held-out readings
(85 and 130 deg C, 36 held-out attitudes, in the constant site field), azimuth against the
commanded one plus the fitted alpha0; RMS and max over all probes. Target: reference RMS
within 1.2x of told. Then the k=2 coverage of the 48 parameters (both triads at 85 and
130 deg C) with the reference (target 93-97 %). The same at room temperature (one 25 deg C
plateau, a 200 nT storm ramp over the 6-minute run; float = four blocks of 9 attitudes).

Usage: python bench/bench_field_variation.py [probes 30] [readings per attitude 50]
       [coverage probes thermal 200] [coverage probes room 400] [parts room,thermal]
       (0 probes skips a part)
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_thermal_common import (  # noqa: E402
    ACC_NOISE,
    FITTED_C,
    HELD_C,
    MAG_NOISE_NT,
    TEMP_NOISE_C,
    TRUE_FIELD,
)

from calibration.azimuth import wrap_pi  # noqa: E402
from calibration.correct import correct  # noqa: E402
from calibration.designs import heldout_36, standard_36  # noqa: E402
from calibration.errors import NotIdentifiableError  # noqa: E402
from calibration.fit import fit  # noqa: E402
from calibration.readings import Readings, concatenate  # noqa: E402
from calibration.reference import FieldReference  # noqa: E402
from calibration.result import CalibrationResult  # noqa: E402
from calibration.synthetic import (  # noqa: E402
    Noise,
    ProbeTruth,
    SyntheticProbe,
    random_thermal_truth,
    random_truth,
)

PLATEAU_EVERY_S = 7200.0
SQ_NT = 40.0
STEP_NT = 30.0
STORM_NT = 200.0
REF_NOISE_NT = 2.0
FITTERS = ("told", "reference", "blind", "float")


def direction(rng: np.random.Generator, horizontal: bool) -> np.ndarray:
    v = rng.standard_normal(3)
    if horizontal:
        v[2] *= 0.3  # Sq and storms move mostly the horizontal field
    return np.asarray(v / np.linalg.norm(v))


def thermal_variation(rng: np.random.Generator, span_s: float, plateau_s: float):
    sq = SQ_NT * direction(rng, True)
    steps = [
        (k * PLATEAU_EVERY_S + rng.uniform(0.1, 0.9) * plateau_s, STEP_NT * direction(rng, False))
        for k in (1, 2)
    ]

    def var(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        out = (0.5 - 0.5 * np.cos(np.pi * t / span_s))[:, None] * sq
        for at, s in steps:
            out = out + (t > at)[:, None] * s
        return np.asarray(out)

    return var


def storm_variation(rng: np.random.Generator, span_s: float):
    d = STORM_NT * direction(rng, True)
    return lambda t: np.asarray(np.asarray(t, float)[:, None] / span_s * d)


def with_reference(r: Readings, rng: np.random.Generator) -> Readings:
    assert r.field_variation_nt is not None
    noisy = r.field_variation_nt + REF_NOISE_NT * rng.standard_normal(r.field_variation_nt.shape)
    return replace(r, field_variation_nt=noisy)


def azimuth_errors(res: CalibrationResult, r: Readings) -> np.ndarray:
    out = correct(res, r)
    return np.asarray(wrap_pi(out.azimuth - (r.alpha + res.alpha0)))


def fits(r: Readings, given: FieldReference, blocks: np.ndarray, rng: np.random.Generator):
    blind = replace(r, field_variation_nt=None)
    out = {"told": fit(r, given), "reference": fit(with_reference(r, rng), given),
           "blind": fit(blind, given)}
    try:
        out["float"] = fit(blind, given, field_blocks=blocks)
        floated = "total_field,dip"
    except NotIdentifiableError:
        out["float"] = fit(blind, given, field_blocks=blocks, block_quantities="dip")
        floated = "dip"
    return out, floated


def thermal_probe(rng: np.random.Generator, per: int):
    truth = random_thermal_truth(rng)
    alpha0 = float(rng.uniform(-20.0, 20.0))
    given = FieldReference(TRUE_FIELD.total_nt, TRUE_FIELD.dip_deg + float(rng.normal(0, 0.3)))
    plateau_s = 36 * (per / 10.0 + 5.0)
    var = thermal_variation(rng, (len(FITTED_C) - 1) * PLATEAU_EVERY_S + plateau_s, plateau_s)
    noise = Noise(MAG_NOISE_NT, ACC_NOISE, TEMP_NOISE_C)
    probe = SyntheticProbe(truth, noise, rng=rng, reference=TRUE_FIELD, alpha0_deg=alpha0,
                           variation=var)
    parts = []
    for k, sp in enumerate(FITTED_C):
        n = 36 * per
        true_c = sp + rng.normal(0.0, 0.3) + rng.uniform(-0.2, 0.2) * np.linspace(-1, 1, n)
        parts.append(probe.readings(standard_36(), per, temp_c=true_c,
                                    t0_s=k * PLATEAU_EVERY_S, tell_variation=True))
    fitted = concatenate(parts)
    blocks = np.repeat(np.arange(len(FITTED_C)), 36 * per)
    clean = SyntheticProbe(truth, Noise(0.0, 0.0, 0.0), rng=rng, reference=TRUE_FIELD,
                           alpha0_deg=alpha0)
    held = concatenate([clean.readings(heldout_36(), 1, temp_c=t) for t in HELD_C])
    return truth, fitted, given, blocks, held


def room_probe(rng: np.random.Generator, per: int):
    truth = random_truth(rng)
    alpha0 = float(rng.uniform(-20.0, 20.0))
    given = FieldReference(TRUE_FIELD.total_nt, TRUE_FIELD.dip_deg + float(rng.normal(0, 0.3)))
    span = 36 * (per / 10.0 + 5.0)
    probe = SyntheticProbe(truth, Noise(MAG_NOISE_NT, ACC_NOISE), rng=rng, reference=TRUE_FIELD,
                           alpha0_deg=alpha0, variation=storm_variation(rng, span))
    fitted = probe.readings(standard_36(), per, tell_variation=True)
    blocks = np.repeat(np.arange(4), 9 * per)
    clean = SyntheticProbe(truth, Noise(0.0, 0.0), rng=rng, reference=TRUE_FIELD,
                           alpha0_deg=alpha0)
    return truth, fitted, given, blocks, clean.readings(heldout_36(), 1)


def coverage(res: CalibrationResult, truth: ProbeTruth, temps) -> np.ndarray:
    row = []
    for name, t_truth in (("magnetometer", truth.mag), ("accelerometer", truth.acc)):
        for t in temps:
            est = res.triad_at(name, t)
            err = est.params.vector() - t_truth.params_at([t])[0]
            row.append(np.abs(err) <= 2.0 * est.sigma)
    return np.concatenate(row)


def accuracy(label: str, make, n: int, per: int, rng: np.random.Generator) -> None:
    errs: dict[str, list[np.ndarray]] = {f: [] for f in FITTERS}
    floated: dict[str, int] = {}
    t0 = time.perf_counter()
    for _ in range(n):
        _, fitted, given, blocks, held = make(rng, per)
        res, how = fits(fitted, given, blocks, rng)
        floated[how] = floated.get(how, 0) + 1
        for f in FITTERS:
            errs[f].append(azimuth_errors(res[f], held))
    el = time.perf_counter() - t0
    print(f"{label}: systematic azimuth error on noise-free held-out readings, {n} probes, "
          f"{per} readings x 36 attitudes per plateau ({el:.0f} s)")
    rms = {}
    for f in FITTERS:
        e = np.degrees(np.concatenate(errs[f]))
        rms[f] = float(np.sqrt(np.mean(e**2)))
        per_probe = [float(np.degrees(np.sqrt(np.mean(x**2)))) for x in errs[f]]
        print(f"  {f:>9}: RMS {rms[f]:.5f} deg, max {np.abs(e).max():.5f} deg, "
              f"worst probe RMS {max(per_probe):.5f} deg")
    ratio = rms["reference"] / rms["told"]
    blind = rms["blind"] / rms["told"]
    print(f"  reference / told RMS = {ratio:.3f} (target <= 1.2: "
          f"{'met' if ratio <= 1.2 else 'MISSED'}); blind / told = {blind:.2f}")
    print("  float per block: " + "; ".join(f"{k}: {v} probes" for k, v in floated.items()))


def coverage_run(label: str, make, n: int, per: int, temps, rng: np.random.Generator) -> None:
    hits = []
    t0 = time.perf_counter()
    for _ in range(n):
        truth, fitted, given, _, _ = make(rng, per)
        hits.append(coverage(fit(with_reference(fitted, rng), given), truth, temps))
    h = np.array(hits)
    rate = 100.0 * h.mean()
    mag = 100.0 * h[:, : h.shape[1] // 2].mean()
    print(f"{label}: k=2 coverage with the reference, {n} probes x {h.shape[1]} parameters "
          f"({time.perf_counter() - t0:.0f} s): {rate:.2f} % (magnetometer {mag:.2f} %) "
          f"(target 93-97 %: {'met' if 93.0 <= rate <= 97.0 else 'MISSED'})")


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    per = int(sys.argv[2]) if len(sys.argv) > 2 else 50
    n_cov = int(sys.argv[3]) if len(sys.argv) > 3 else 200
    n_room = int(sys.argv[4]) if len(sys.argv) > 4 else 400
    parts = sys.argv[5] if len(sys.argv) > 5 else "room,thermal"
    rng = np.random.default_rng(20261218)
    if n and "room" in parts:
        accuracy("room temperature, 200 nT storm ramp", room_probe, n, per, rng)
    if n_room and "room" in parts:
        coverage_run("room temperature", room_probe, n_room, per, (25.0,), rng)
    if n and "thermal" in parts:
        accuracy("thermal, 40 nT Sq + two 30 nT steps", thermal_probe, n, per, rng)
    if n_cov and "thermal" in parts:
        coverage_run("thermal", thermal_probe, n_cov, per, HELD_C, rng)
    return 0


if __name__ == "__main__":
    sys.exit(main())
