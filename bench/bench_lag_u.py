"""Does the channel lag's stated uncertainty cover the truth? (task lagu)

Seeded synthetic ramp sessions as tests/rampfit_sessions.py records them (25 -> 150 deg C,
held 300 s, down to 110 deg C; the sensors follow the setpoint through the chamber's air
(120 s) and the probe's core (600 s); standard-36 toured, 2 readings per 4.5 s visit;
10 nT, 0.002 m/s^2, 0.05 deg C noise) with a channel lag drawn per seed in 60-300 s,
fitted by `calibration.thermal_lag.fit_with_lag` (dip and alpha0 free, as a session's
analysis). Prints per seed: the true lag, the fitted one, the stated U (k=2), whether
|fitted - true| <= U, the same for the deviance's curvature alone (`LagSearch.
curvature_u1_s`), the number of fits and the CPU seconds of the search; then the coverage
per rate.

Usage: python bench/bench_lag_u.py [seeds, default 8] [rates deg C/min, default 2,5]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calibration.designs import standard_36  # noqa: E402
from calibration.fit import fit  # noqa: E402
from calibration.readings import Readings  # noqa: E402
from calibration.reference import FieldReference  # noqa: E402
from calibration.synthetic import Noise, SyntheticProbe, random_thermal_truth  # noqa: E402
from calibration.thermal_lag import fit_with_lag, lagged  # noqa: E402

FIELD = FieldReference(50_000.0, 65.0)
ROOM_C, TOP_C, DOWN_TO_C, HOLD_S = 25.0, 150.0, 110.0, 300.0
AIR_TAU_S, CORE_TAU_S = 120.0, 600.0  # drivers/sim/chamber_sim.py ChamberSimConfig
VISIT_S, PER_VISIT, RATE_HZ = 4.5, 2, 50.0
LAG_S = (60.0, 300.0)
MAX_LAG_S = 600.0


def ramp(seed: int, rate_c_per_min: float) -> tuple[Readings, np.ndarray, float]:
    """(readings, their times s, the true channel lag s) of one seeded ramp session."""
    rng = np.random.default_rng(seed)
    lag = float(rng.uniform(*LAG_S))
    probe = SyntheticProbe(random_thermal_truth(rng), Noise(10.0, 0.002, 0.05), rng=rng,
                           reference=FIELD, alpha0_deg=3.0, channel_lag_s=lag)
    up = (TOP_C - ROOM_C) / rate_c_per_min * 60.0
    end = up + HOLD_S + (TOP_C - DOWN_TO_C) / rate_c_per_min * 60.0
    grid = np.arange(0.0, end + 1.0, 1.0)
    sp = np.interp(grid, [0.0, up, up + HOLD_S, end], [ROOM_C, TOP_C, TOP_C, DOWN_TO_C])
    core = lagged(grid, lagged(grid, sp, AIR_TAU_S), CORE_TAU_S)
    starts = np.arange(0.0, end - VISIT_S, VISIT_S)
    t = (starts[:, None] + np.arange(PER_VISIT)[None, :] / RATE_HZ).reshape(-1)
    design = standard_36()
    att = design[np.arange(starts.size) % design.shape[0]].repeat(PER_VISIT, axis=0)
    mag, acc, temp = probe.sample_many(att[:, 0], att[:, 1], att[:, 2], t,
                                       np.interp(t, grid, core))
    ids = np.repeat(np.arange(starts.size), PER_VISIT)
    return Readings.from_degrees(att[:, 0], att[:, 1], att[:, 2], mag, acc, temp,
                                 attitude_id=ids), t, lag


def main() -> int:
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    rates = [float(x) for x in (sys.argv[2] if len(sys.argv) > 2 else "2,5").split(",")]
    print(f"{'rate':>5} {'seed':>4} {'true s':>7} {'fit s':>7} {'err s':>6} {'U k=2':>6} "
          f"{'cov':>4} {'U curv':>6} {'cov':>4} {'fits':>4} {'cpu s':>6}")
    for rate in rates:
        hits = curv_hits = 0
        for seed in range(seeds):
            r, t, lag = ramp(seed, rate)
            c0 = time.process_time()
            res, search = fit_with_lag(r, t, fit, FIELD, free=["dip", "alpha0"],
                                       degrees="auto", max_lag_s=MAX_LAG_S, diagnose=False)
            cpu = time.process_time() - c0
            assert res.temperature is not None and res.temperature.channel_lag is not None
            cl = res.temperature.channel_lag
            err, u = cl.tau_s - lag, 2.0 * cl.u1_s
            hits += abs(err) <= u
            uc = 2.0 * search.curvature_u1_s  # the curvature's alone (before the sandwich)
            curv_hits += abs(err) <= uc
            print(f"{rate:5g} {seed:4d} {lag:7.1f} {cl.tau_s:7.1f} {err:6.1f} {u:6.1f} "
                  f"{'yes' if abs(err) <= u else 'NO':>4} {uc:6.1f} "
                  f"{'yes' if abs(err) <= uc else 'NO':>4} "
                  f"{len(search.tau_s):4d} {cpu:6.1f}",
                  flush=True)
        print(f"rate {rate:g} deg C/min: U (k=2) covers the true lag in {hits}/{seeds} "
              f"(the curvature's alone: {curv_hits}/{seeds})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
