"""Speed: one fit of 72 attitudes x 100 readings (magnetometer and accelerometer, dip and
alpha0 free) on one core; target under 50 ms. Also the robust fit and one synthetic sample.

Usage: python bench/bench_speed.py
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")  # one core

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calibration.designs import standard_72  # noqa: E402
from calibration.fit import fit  # noqa: E402
from calibration.reference import FieldReference  # noqa: E402
from calibration.synthetic import Noise, SyntheticProbe, random_truth  # noqa: E402


def best_of(f, repeat: int) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times), float(np.median(times))


def main() -> int:
    rng = np.random.default_rng(1)
    ref = FieldReference(50_000.0, 65.0)
    probe = SyntheticProbe(
        random_truth(rng), Noise(20.0, 0.002), rng=rng, reference=ref, alpha0_deg=5.0
    )
    r = probe.readings(standard_72(), 100)
    fit(r, ref)  # warm-up (imports, caches)
    best, med = best_of(lambda: fit(r, ref), 30)
    print(
        f"fit 72 attitudes x 100 readings, dip+alpha0 free: best {1e3 * best:.1f} ms, "
        f"median {1e3 * med:.1f} ms (target < 50 ms: {'met' if med < 0.05 else 'MISSED'})"
    )
    best0, med0 = best_of(lambda: fit(r, ref, free=()), 30)
    print(
        f"same, linear only (nothing free): best {1e3 * best0:.1f} ms, median {1e3 * med0:.1f} ms"
    )
    bestr, medr = best_of(lambda: fit(r, ref, robust="soft_l1"), 5)
    print(
        f"same, robust soft_l1 on 7200 readings: best {1e3 * bestr:.1f} ms, "
        f"median {1e3 * medr:.1f} ms"
    )
    n = 20000
    t = time.perf_counter()
    for k in range(n):
        probe.sample(10.0, 45.0, float(k % 360), k * 1e-3)
    per = (time.perf_counter() - t) / n
    t = time.perf_counter()
    probe.sample_many(np.full(n, 10.0), np.full(n, 45.0), np.arange(n) % 360.0, np.arange(n) * 1e-3)
    per_many = (time.perf_counter() - t) / n
    print(
        f"SyntheticProbe.sample: {1e6 * per:.1f} us per reading; sample_many: "
        f"{1e6 * per_many:.2f} us per reading ({per / per_many:.0f}x)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
