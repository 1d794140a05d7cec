"""Held-out azimuth error of simulated standard-36 runs against the noise floor.

Runs `procedures.api.run_calibration("standard-36", ..., sim=True)` for several units
(the real engine, simulators over loopback TCP and a pty), then compares, on the held-out
attitudes, the fitted calibration with the probe's true one (`procedures.simcheck`).
Prints each run and the pooled ratio (sqrt of summed squares over all runs).

    python bench/bench_heldout.py [RUNS] [PROCEDURE]
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
from pathlib import Path

from procedures.api import run_calibration
from procedures.simcheck import heldout_vs_noise_floor
from procedures.store import SessionStore


def main(runs: int = 3, procedure: str = "standard-36") -> None:
    db = Path(tempfile.mkdtemp(prefix="magbench-heldout-")) / "s.sqlite"
    sums = {k: [0.0, 0.0] for k in ("per_reading", "per_attitude")}
    print(f"procedure {procedure}, simulated bench, {runs} units")
    print(f"{'unit':<10}{'run s':>7}{'reading fit':>13}{'floor':>9}{'ratio':>7}"
          f"{'attitude fit':>14}{'floor':>9}{'ratio':>7}   (azimuth RMS, deg)")
    for k in range(runs):
        unit = f"SIM-H{k:02d}"
        t0 = time.time()
        out = run_calibration(procedure, unit, sim=True, db=db)
        dt = time.time() - t0
        f = heldout_vs_noise_floor(SessionStore(db), out.session_id)
        row = f"{unit:<10}{dt:>7.0f}"
        for label in ("per_reading", "per_attitude"):
            a = f[label]["azimuth"]
            n = f["n_readings"] if label == "per_reading" else f["n_attitudes"]
            sums[label][0] += a["fitted_rms_deg"] ** 2 * n
            sums[label][1] += a["floor_rms_deg"] ** 2 * n
            row += f"{a['fitted_rms_deg']:>13.5f}{a['floor_rms_deg']:>9.5f}{a['ratio']:>7.3f}"
        print(row + ("" if out.passed else "  FAIL"), flush=True)
    print("pooled ratio: per reading "
          f"{math.sqrt(sums['per_reading'][0] / sums['per_reading'][1]):.3f}, per attitude "
          f"{math.sqrt(sums['per_attitude'][0] / sums['per_attitude'][1]):.3f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3,
         sys.argv[2] if len(sys.argv) > 2 else "standard-36")
