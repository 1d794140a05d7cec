"""`make demo`: the calibration core on synthetic readings, then a full simulated bench run.

Part 1: a random probe (0.5 deg misalignments, 2 % sensitivity spread, 300 nT offsets) is
read at the standard 36-attitude design, fitted with dip and alpha0 free, and checked at
36 held-out attitudes.

Part 2: `magbench run --sim --procedure standard-36` through the Python API: the turntable
simulator behind a real Modbus TCP server, the probe simulator on a pty, the engine
moving, settling and recording every reading into a session store in demo-out/, then the
fit, the held-out verification against the probe's true calibration, and an export of
the readings as READINGS.csv.

Part 3: the session's certificate (PDF, JSON, C header, coefficient file) and a
`magbench verify` of it against the store.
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
    """Both parts."""
    core_demo(seed)
    print()
    return bench_demo()


def bench_demo(out_dir: str = "demo-out", unit: str = "DEMO-0001") -> int:
    """A full simulated bench run that ends with a stored session."""
    from pathlib import Path

    from app.commands._store_args import Progress, print_outcome
    from app.commands.export import export_csv
    from procedures.api import run_calibration
    from procedures.simcheck import heldout_vs_noise_floor
    from procedures.store import SessionStore

    out = Path(out_dir)
    out.mkdir(exist_ok=True)
    db = out / "sessions.sqlite"
    print(f"magbench demo, part 2: simulated bench run of standard-36 on unit {unit} "
          f"(store {db})")
    progress = Progress()
    try:
        result = run_calibration("standard-36", unit, sim=True, db=db, operator="demo",
                                 listeners=[progress])
    finally:
        progress.close()
    print_outcome(result)
    store = SessionStore(db)
    s = store.summary(result.session_id)
    print(f"stored session {s.info.id} ({s.info.uid}): {s.status}, {s.n_done}/{s.n_planned} "
          f"attitudes, {s.n_readings} raw readings, raw data sha256 "
          f"{store.raw_digest(result.session_id)[:16]}...")
    if result.status == "completed":
        f = heldout_vs_noise_floor(store, result.session_id)
        for label in ("per_reading", "per_attitude"):
            a = f[label]["azimuth"]
            print(f"held-out azimuth RMS {label.replace('_', ' ')}: fitted "
                  f"{a['fitted_rms_deg']:.4f} deg vs noise floor (true calibration) "
                  f"{a['floor_rms_deg']:.4f} deg, ratio {a['ratio']:.3f}")
        csv_path = out / f"{unit}-readings.csv"
        from procedures.outputs import store_files, write_atomic

        write_atomic(csv_path, export_csv(store, result.session_id),
                     [("the session store", p) for p in store_files(db)])
        print(f"readings exported to {csv_path}; list sessions with: "
              f"magbench sessions --db {db}")
        print()
        from app.demo_certificate import certificate_step

        # Part 3: the session's calibration certificate, then `magbench verify` of it.
        if certificate_step(db, result.session_id, out / "certificates") != 0:
            return 2
    return 0 if result.exit_code in (0, 1) else result.exit_code


def core_demo(seed: int = 2026) -> int:
    """Part 1: simulate readings, fit, verify, print."""
    rng = np.random.default_rng(seed)
    truth = random_truth(rng)
    bench_field = FieldReference(50_000.0, 65.3)  # what the bench really has
    given = FieldReference(50_000.0, 65.0)  # what the operator types in
    probe = SyntheticProbe(
        truth, Noise(10.0, 0.002), rng=rng, reference=bench_field, alpha0_deg=4.0
    )
    readings = probe.readings(standard_36(), per_attitude=20)
    result = fit(readings, given, free=("dip", "alpha0"))
    print("magbench demo, part 1: simulated probe, 36 attitudes x 20 readings, 10 nT noise")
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
