"""Incremental refit (issue 13): the cost of one update of calibration.incremental after each
attitude of a 72-attitude x 50-reading run (magnetometer and accelerometer, dip and alpha0
free, U predicted at 8 held-out attitudes), beside the full calibration.fit of the same
readings, measured in one run on one core; target: an update under 20 ms.

The first identifiable update also finds the start (the alpha0 scan and a nonlinear fit, as
calibration.fit starts); it is printed apart from the steady updates. Several passes over
the run (median of the per-update medians) smooth out a shared machine.

Usage: python bench/bench_incremental.py [passes]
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

from calibration.designs import heldout_36, standard_72  # noqa: E402
from calibration.fit import fit  # noqa: E402
from calibration.incremental import IncrementalFit  # noqa: E402
from calibration.reference import FieldReference  # noqa: E402
from calibration.synthetic import Noise, SyntheticProbe, random_truth  # noqa: E402

TARGET_MS = 20.0


def one_pass(att: np.ndarray, per: list[tuple[np.ndarray, np.ndarray]],
             ref: FieldReference) -> tuple[list[float], list[float], int | None, int]:
    """Wall and CPU seconds per update, the first identifiable one, relinearisations."""
    inc = IncrementalFit(ref, heldout_36()[:8], alpha0_deg=0.0)
    times, cpu, first, relin = [], [], None, 0
    for k, (mag, acc) in enumerate(per):
        t, c = time.perf_counter(), time.thread_time()
        pred = inc.add(*att[k], mag, acc)
        times.append(time.perf_counter() - t)
        cpu.append(time.thread_time() - c)
        if pred.identifiable and first is None:
            first = k
        relin += int(pred.relinearised)
    return times, cpu, first, relin


def main() -> int:
    passes = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    rng = np.random.default_rng(1)
    ref = FieldReference(50_000.0, 65.0)
    probe = SyntheticProbe(random_truth(rng), Noise(20.0, 0.002), rng=rng, reference=ref,
                           alpha0_deg=5.0)
    att = standard_72()
    rng.shuffle(att)  # a run's order, not the grid's
    r = probe.readings(att, 50)
    assert r.attitude_id is not None and r.acc is not None
    per = [(r.mag[r.attitude_id == k], r.acc[r.attitude_id == k]) for k in range(len(att))]
    one_pass(att, per, ref)  # warm-up (imports, caches)
    fit(r, ref)
    medians, maxima, starts, full, cpu_med, cpu_max = [], [], [], [], [], []
    relin, first = 0, None
    for _ in range(passes):
        times, cpu, first, relin = one_pass(att, per, ref)
        assert first is not None
        steady = times[first + 1:]
        medians.append(float(np.median(steady)))
        maxima.append(max(steady))
        cpu_med.append(float(np.median(cpu[first + 1:])))
        cpu_max.append(max(cpu[first + 1:]))
        starts.append(times[first])
        t = time.perf_counter()
        fit(r, ref)
        full.append(time.perf_counter() - t)
    med, mx = float(np.median(medians)), float(np.median(maxima))
    print(f"incremental update, 72 attitudes x 50 readings ({passes} passes, updates "
          f"{(first or 0) + 2}..72): median {1e3 * med:.2f} ms, max {1e3 * mx:.2f} ms "
          f"(median over passes of each pass's max); target < {TARGET_MS:g} ms: "
          f"{'met' if mx * 1e3 < TARGET_MS else 'MISSED'}")
    print(f"  the same in this thread's CPU time (what a loaded machine does not inflate): "
          f"median {1e3 * float(np.median(cpu_med)):.2f} ms, max "
          f"{1e3 * float(np.median(cpu_max)):.2f} ms ("
          f"{'met' if float(np.median(cpu_max)) * 1e3 < TARGET_MS else 'MISSED'}); load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"first identifiable update (attitude {(first or 0) + 1}, finds the start): "
          f"median {1e3 * float(np.median(starts)):.2f} ms; relinearisations per run: {relin}")
    print(f"full calibration.fit of the same 72 x 50 readings: median "
          f"{1e3 * float(np.median(full)):.2f} ms (a refit from scratch after every "
          f"attitude would cost about {1e3 * float(np.median(full)) * 72 / 2:.0f} ms per run "
          f"in total vs {1e3 * med * 72:.0f} ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
