"""Coverage: do the k=2 intervals of the corrected parameters at held-out temperatures
contain the truth about 95 % of the time? Target 93-97 %.

Set-up in bench/bench_thermal_common.py (fitted 25/60/110/150 deg C, automatic degrees).
For each probe, both triads' 12 physical parameters (sensitivities, misalignments,
offsets) at 85 and 130 deg C from `CalibrationResult.triad_at` (delta method from the
coefficient covariance) against the truth's polynomials there: 48 intervals per probe.

Usage: python bench/bench_thermal_coverage.py [probes, default 200] [readings per attitude, 20]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_thermal_common import HELD_C, simulate  # noqa: E402

from calibration.error_model import PARAM_NAMES  # noqa: E402
from calibration.fit import fit  # noqa: E402


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    per = int(sys.argv[2]) if len(sys.argv) > 2 else 20
    rng = np.random.default_rng(20261217)
    inside = []
    t0 = time.perf_counter()
    for _ in range(n):
        run = simulate(rng, per)
        res = fit(run.fitted, run.given)
        row = []
        for name, truth in (("magnetometer", run.truth.mag), ("accelerometer", run.truth.acc)):
            for t in HELD_C:
                est = res.triad_at(name, t)
                err = est.params.vector() - truth.params_at([t])[0]
                row.append(np.abs(err) <= 2.0 * est.sigma)
        inside.append(np.concatenate(row))
    hits = np.array(inside)  # (probes, 48): mag 85, mag 130, acc 85, acc 130 x 12
    rate = 100.0 * hits.mean()
    print(f"k=2 coverage at {HELD_C} deg C over {n} probes x {hits.shape[1]} parameters, "
          f"{per} readings x 36 attitudes per plateau ({time.perf_counter() - t0:.0f} s): "
          f"{rate:.2f} %  (target 93-97 %: {'met' if 93.0 <= rate <= 97.0 else 'MISSED'})")
    groups = {"sensitivity": slice(0, 3), "misalignment": slice(3, 9), "offset": slice(9, 12)}
    for b, label in enumerate(("magnetometer", "accelerometer")):
        parts = []
        for g, sl in groups.items():
            cols = np.concatenate([np.arange(12)[sl] + 12 * (2 * b + k) for k in range(2)])
            parts.append(f"{g} {100.0 * hits[:, cols].mean():.1f} %")
        print(f"  {label}: " + ", ".join(parts))
    assert len(PARAM_NAMES) == 12
    return 0


if __name__ == "__main__":
    sys.exit(main())
