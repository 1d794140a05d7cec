"""Designed attitude sets vs standard-36: bench time to U(azimuth, k=2) <= target, and the
held-out azimuth / noise floor of both on the hidden-style probes of issue 2.

For each magnetometer noise level: standard-36 gets the fewest readings per attitude whose
predicted U(azimuth) (max over `heldout_36`) meets the target; the designed set is
`procedures.design.design_procedure` (the default candidates and readings options, 20 to
200). Both durations are `procedures.estimate.estimate_s` of the procedure file on a
20 deg/s, 40 deg/s^2 turntable with standard-36's settle rule, rate and 8 held-out
attitudes. Then, per probe (random_truth: 0.5 deg misalignments, 2 % sensitivities, 300 nT
offsets; alpha0 uniform +-20 deg; the reference dip 0.3 deg off, dip and alpha0 free),
both sets are simulated and fitted, and the held-out azimuth RMS (heldout_36 x 20 readings)
is divided by the noise floor (the same readings corrected with the true K, o, alpha0),
as bench_accuracy.py does. Also printed: the cost of one incremental update (add one
attitude's information, predict U) at 72 attitudes x 50 readings.

Usage: python bench/bench_design.py [probes per noise level, default 20] [target deg, 0.05]
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.bench_accuracy import ACC_NOISE, TRUE_FIELD, az_errors, rms  # noqa: E402
from calibration.design import DesignModel, Predictor, evaluate  # noqa: E402
from calibration.designs import heldout_36, standard_36, standard_72  # noqa: E402
from calibration.fit import fit  # noqa: E402
from calibration.reference import FieldReference  # noqa: E402
from calibration.synthetic import Noise, SyntheticProbe, random_truth  # noqa: E402
from procedures.bench import Kinematics, sim_bench  # noqa: E402
from procedures.design import DEFAULT_READINGS, design_procedure, mmss  # noqa: E402
from procedures.estimate import estimate_s  # noqa: E402
from procedures.procedure import Acquisition, load_procedure  # noqa: E402

NOISE_NT = (10.0, 20.0, 50.0, 100.0)
HELD_READINGS = 20


def accuracy(rng: np.random.Generator, noise: float, design: np.ndarray, n: int) -> float:
    """Held-out azimuth RMS / noise floor of one probe calibrated on `design` x `n`."""
    truth = random_truth(rng)
    alpha0_deg = float(rng.uniform(-20.0, 20.0))
    ref = FieldReference(TRUE_FIELD.total_nt, TRUE_FIELD.dip_deg + float(rng.normal(0, 0.3)))
    probe = SyntheticProbe(truth, Noise(noise, ACC_NOISE), rng=rng, reference=TRUE_FIELD,
                           alpha0_deg=alpha0_deg)
    res = fit(probe.readings(design, n), ref, free=("dip", "alpha0"))
    held = probe.readings(heldout_36(), HELD_READINGS)
    assert res.accelerometer is not None
    floor = rms(az_errors(held, np.linalg.inv(truth.mag.matrix), truth.mag.offset,
                          np.linalg.inv(truth.acc.matrix), truth.acc.offset,
                          np.radians(alpha0_deg)))
    ours = rms(az_errors(held, res.magnetometer.matrix, res.magnetometer.offset,
                         res.accelerometer.matrix, res.accelerometer.offset, res.alpha0))
    return ours / floor


def incremental_ms() -> float:
    """Median ms to add one attitude's information and predict U, at 72 x 50."""
    pred = Predictor(DesignModel(TRUE_FIELD, 10.0, ACC_NOISE), heldout_36())
    atts = standard_72()
    info = pred.information(atts[:71], 50)
    times = []
    for _ in range(50):
        t0 = time.perf_counter()
        u = pred.u(info + pred.information(atts[71:], 50))
        times.append(time.perf_counter() - t0)
    assert math.isfinite(u.of("azimuth"))
    return 1e3 * statistics.median(times)


def main(probes: int = 20, target: float = 0.05) -> None:
    bench = dataclasses.replace(sim_bench(), kinematics=Kinematics())
    kin = bench.kinematics
    s36 = load_procedure("standard-36")
    rng = np.random.default_rng(2026)
    print(f"target U(azimuth, k=2) <= {target:g} deg (max over heldout_36); turntable "
          f"{kin.speed_deg_s:g} deg/s, {kin.accel_deg_s2:g} deg/s^2; {probes} probes per noise")
    print(f"{'noise':>6} | {'std-36 N':>8}{'U':>8}{'time':>7} | {'designed':>9}{'N':>5}{'U':>8}"
          f"{'time':>7} | {'time ratio':>10} | held-out az / floor median (worst): "
          "std-36, designed")
    ratios = []
    for noise in NOISE_NT:
        pred = Predictor(DesignModel(TRUE_FIELD, noise, ACC_NOISE), heldout_36())
        u1 = evaluate(pred, standard_36(), 1).u.of("azimuth")
        n36 = max(1, math.ceil((u1 / target) ** 2 - 1e-9))
        u36 = evaluate(pred, standard_36(), n36).u.of("azimuth")
        p36 = dataclasses.replace(s36, acquisition=Acquisition(s36.acquisition.rate_hz, n36,
                                                               None))
        t36, _ = estimate_s(p36, kin)
        d = design_procedure("room", {"azimuth": target}, bench, mag_noise_nt=noise,
                             acc_noise_ms2=ACC_NOISE, readings_options=DEFAULT_READINGS)
        des = d.design
        a36 = [accuracy(rng, noise, standard_36(), n36) for _ in range(probes)]
        ades = [accuracy(rng, noise, des.attitudes_deg, des.readings) for _ in range(probes)]
        ratio = d.duration_s / t36
        ratios.append(ratio)
        print(f"{noise:>5g}  | {n36:>8d}{u36:>8.4f}{mmss(t36):>7} | "
              f"{len(des.attitudes_deg):>9d}{des.readings:>5d}{des.u.of('azimuth'):>8.4f}"
              f"{mmss(d.duration_s):>7} | {ratio:>10.3f} | "
              f"{statistics.median(a36):.4f} ({max(a36):.4f}), "
              f"{statistics.median(ades):.4f} ({max(ades):.4f})", flush=True)
    print(f"time ratio designed / standard-36: median {statistics.median(ratios):.3f} over "
          f"{len(ratios)} noise levels (target of issue 13, designed + adaptive: <= 0.5)")
    print(f"incremental update (one attitude's information + predicted U) at 72 x 50: "
          f"{incremental_ms():.3f} ms median")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20,
         float(sys.argv[2]) if len(sys.argv) > 2 else 0.05)
