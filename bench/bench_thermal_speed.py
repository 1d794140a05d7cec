"""Time of the joint thermal fit: 4 plateaus x 36 attitudes x 50 readings, dip and alpha0
free, both triads, automatic degrees (BIC) and the per-plateau diagnostic fits included
(the default `fit` call). Target under 1 s. Also the room-temperature fit of one plateau
and `correct` of all 7200 readings. One core: run with OPENBLAS_NUM_THREADS=1.

Usage: python bench/bench_thermal_speed.py [repeats, default 7]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_thermal_common import FITTED_C, simulate  # noqa: E402

from calibration.correct import correct  # noqa: E402
from calibration.fit import fit  # noqa: E402
from calibration.thermal import Degrees  # noqa: E402


def timed(f, repeats: int) -> tuple[float, float]:
    """Median wall time and median CPU time of this process (on a shared machine the CPU
    time is what the call costs; the wall time adds waiting for a core)."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        f()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def main() -> int:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 7
    run = simulate(np.random.default_rng(3), 50)
    r = run.fitted
    res = fit(r, run.given)
    one = r.subset(r.temp_c < FITTED_C[0] + 5.0)
    auto = timed(lambda: fit(r, run.given), repeats)
    given = timed(lambda: fit(r, run.given, degrees=Degrees(2, 1, 1)), repeats)
    plateau = timed(lambda: fit(one, run.given), repeats)
    corr = timed(lambda: correct(res, r), repeats)
    print(f"{len(r)} readings ({len(FITTED_C)} plateaus x 36 attitudes x 50), median of "
          f"{repeats}:")
    print(f"  {'':52} {'wall ms':>8} {'cpu ms':>8}")
    for label, (w, c) in (
        ("joint fit, automatic degrees + plateau diagnostics", auto),
        ("joint fit, degrees 2,1,1 given (+ diagnostics)", given),
        ("room-temperature fit of one plateau (1800 readings)", plateau),
        (f"correct() of {len(r)} readings", corr),
    ):
        print(f"  {label:52} {1000 * w:8.0f} {1000 * c:8.0f}")
    print(f"target: joint fit under 1000 ms: {'met' if auto[0] < 1.0 else 'MISSED'} (wall), "
          f"{'met' if auto[1] < 1.0 else 'MISSED'} (cpu)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
