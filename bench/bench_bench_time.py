"""Bench time to a certificate with U(azimuth, k=2) <= target at room temperature:
designed + adaptive (`magbench design --stop`) vs standard-36, both run through the real
engine on the simulators (`procedures.api.run_calibration`, as `magbench run --sim`), side
by side for each probe, at equal readings noise.

Probes: the hidden-style probes of issue 2 (calibration.synthetic.random_truth, as
bench_design.py makes them: the simulator's `unit_truth` of serial BT-NN), alpha0 uniform
+-20 deg, the magnetometer noise given (default 10 nT), 0.002 m/s^2.

- standard-36: the built-in procedure with its readings per attitude raised to the fewest
  whose predicted U(azimuth) meets the target (as bench_design.py does);
- designed + adaptive: `design_procedure(..., stop=True)` for the same target, run with its
  [stop] rule acting as in production.

Both are predicted at the procedures' 8 held-out attitudes (worst, k=2), the quantity the
stop rule computes; the design assumes the noise given as `assumed` (default: the true one).
Bench time: the engine's run segment on the simulated bench at time scale 1 (the store's
`start` to `stop` events: moves, settle, acquisition, and for the adaptive run the waits for
the stop rule), so simulated seconds = wall seconds; `estimate_s` of each full plan is
printed beside it. Accuracy: the held-out azimuth RMS (heldout_36 x 20 fresh readings of
the same probe) of the stored fit divided by the noise floor (the same readings corrected
with the true K, o and alpha0), as bench_accuracy.py does.

Table: `sim` (default), the built-in simulated bench's 200 deg/s table (its simulator at
10x its reference profile), or `real`, the simulator at 1x: 20 deg/s, 60 deg/s^2, the
bench's kinematics set to match (a real table's move times; each run takes minutes).

Usage: python bench/bench_bench_time.py [probes, 10] [noise nT, 10] [assumed noise nT,
the noise] [target deg, 0.05] [table sim|real, sim]
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.bench_accuracy import ACC_NOISE, az_errors, rms  # noqa: E402
from calibration.design import DesignModel, Predictor, evaluate  # noqa: E402
from calibration.designs import heldout_36, standard_36  # noqa: E402
from calibration.reference import FieldReference  # noqa: E402
from calibration.result import CalibrationResult  # noqa: E402
from calibration.synthetic import Noise, SyntheticProbe  # noqa: E402
from procedures.api import open_store, run_calibration  # noqa: E402
from procedures.bench import Bench, Kinematics, sim_bench  # noqa: E402
from procedures.design import design_procedure, mmss  # noqa: E402
from procedures.estimate import estimate_s  # noqa: E402
from procedures.procedure import Acquisition, Procedure, load_procedure  # noqa: E402
from procedures.simbench import SimOptions, unit_truth  # noqa: E402

HELD_READINGS = 20
#: the simulated turntable's reference profile (its speed_scale 1), as bench.py states it
REAL_TABLE = Kinematics(20.0, 60.0, 0.1)


@dataclasses.dataclass(frozen=True)
class Run:
    """One engine run: its bench seconds, attitudes recorded / planned, az / floor."""

    bench_s: float
    done: int
    total: int
    az_floor: float
    passed: bool | None


def run_one(proc: Procedure, serial: str, opt: SimOptions, db: Path, seed: int,
            site: FieldReference, bench: Bench) -> Run:
    out = run_calibration(proc, serial, bench=bench, sim=opt, db=db, seed=seed)
    if out.status != "completed":
        raise RuntimeError(f"{serial} {proc.name}: {out.status} ({out.error})")
    store = open_store(db)
    try:
        events = store.events(out.session_id)
        t0 = next(t for t, kind, _, _ in events if kind == "start")
        t1 = [t for t, kind, _, _ in events if kind == "stop"][-1]
        done = len(store.done(out.session_id))
        res = CalibrationResult.from_json(store.fits(out.session_id)[-1].result_json)
    finally:
        store.close()
    truth = unit_truth(serial)
    probe = SyntheticProbe(truth, Noise(opt.mag_noise_nt, opt.acc_noise_ms2),
                           rng=np.random.default_rng(seed + 10_000), reference=site,
                           alpha0_deg=opt.alpha0_deg)
    held = probe.readings(heldout_36(), HELD_READINGS)
    assert res.accelerometer is not None
    floor = rms(az_errors(held, np.linalg.inv(truth.mag.matrix), truth.mag.offset,
                          np.linalg.inv(truth.acc.matrix), truth.acc.offset,
                          math.radians(opt.alpha0_deg)))
    ours = rms(az_errors(held, res.magnetometer.matrix, res.magnetometer.offset,
                         res.accelerometer.matrix, res.accelerometer.offset, res.alpha0))
    return Run(t1 - t0, done, out.total, ours / floor, out.passed)


def verdict(r: Run) -> str:
    return {True: "PASS", False: "FAIL", None: "-"}[r.passed]


def main(probes: int = 10, noise: float = 10.0, assumed: float | None = None,
         target: float = 0.05, table: str = "sim") -> None:
    assumed = noise if assumed is None else assumed
    if table not in ("sim", "real"):
        raise SystemExit(f"table: expected sim or real, got {table!r}")
    bench = sim_bench()
    speed_scale = SimOptions().speed_scale
    if table == "real":
        bench, speed_scale = dataclasses.replace(bench, kinematics=REAL_TABLE), 1.0
    site = FieldReference(bench.field.total_nt, bench.field.dip_deg, bench.field.gravity_ms2)
    s36 = load_procedure("standard-36")
    verify = np.array([a.angles for a in s36.verify_attitudes], dtype=float)
    pred = Predictor(DesignModel(site, assumed, ACC_NOISE), verify)
    u1 = evaluate(pred, standard_36(), 1).u.of("azimuth")
    n36 = max(1, math.ceil((u1 / target) ** 2 - 1e-9))
    u36 = evaluate(pred, standard_36(), n36).u.of("azimuth")
    p36 = dataclasses.replace(s36, acquisition=Acquisition(s36.acquisition.rate_hz, n36, None))
    d = design_procedure("room", {"azimuth": target}, bench, mag_noise_nt=assumed,
                         acc_noise_ms2=ACC_NOISE, stop=True)
    des = d.design
    e36, _ = estimate_s(p36, bench.kinematics)
    print(f"target U(azimuth, k=2) <= {target:g} deg (worst of the 8 held-out attitudes); "
          f"noise {noise:g} nT (design assumes {assumed:g}), {ACC_NOISE:g} m/s^2; simulated "
          f"bench {bench.id} ({bench.kinematics.speed_deg_s:g} deg/s); {probes} probes")
    print(f"standard-36: 36 x {n36} readings, predicted U {u36:.4f}, estimate {mmss(e36)}; "
          f"designed + [stop]: {len(des.attitudes_deg)} x {des.readings}, predicted U "
          f"{des.u.of('azimuth'):.4f}, estimate of the whole plan {mmss(d.duration_s)}")
    print(f"{'probe':>6} | {'std-36 s':>8}{'az/floor':>9}{'':>5} | {'des+stop s':>10}{'run':>7}"
          f"{'az/floor':>9}{'':>5} | {'ratio':>6}")
    rng = np.random.default_rng(2026)
    rows: list[tuple[Run, Run]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(probes):
            serial = f"BT-{i + 1:02d}"
            opt = SimOptions(mag_noise_nt=noise, acc_noise_ms2=ACC_NOISE,
                             alpha0_deg=float(rng.uniform(-20.0, 20.0)),
                             speed_scale=speed_scale)
            a = run_one(p36, serial, opt, Path(tmp) / f"s36-{i}.sqlite", i, site, bench)
            b = run_one(d.procedure, serial, opt, Path(tmp) / f"des-{i}.sqlite", i, site, bench)
            rows.append((a, b))
            print(f"{serial:>6} | {a.bench_s:>8.1f}{a.az_floor:>9.4f}{verdict(a):>5} | "
                  f"{b.bench_s:>10.1f}{f'{b.done}/{b.total}':>7}{b.az_floor:>9.4f}"
                  f"{verdict(b):>5} | "
                  f"{b.bench_s / a.bench_s:>6.3f}", flush=True)
    ratios = [b.bench_s / a.bench_s for a, b in rows]
    med = statistics.median
    print(f"median: standard-36 {med(a.bench_s for a, _ in rows):.1f} s, designed + stop "
          f"{med(b.bench_s for _, b in rows):.1f} s; time ratio median {med(ratios):.3f} "
          f"(worst {max(ratios):.3f}; target <= 0.5)")
    print(f"held-out azimuth / floor median (worst): standard-36 "
          f"{med(a.az_floor for a, _ in rows):.4f} ({max(a.az_floor for a, _ in rows):.4f}), "
          f"designed + stop {med(b.az_floor for _, b in rows):.4f} "
          f"({max(b.az_floor for _, b in rows):.4f}); stopped early in "
          f"{sum(b.done < b.total for _, b in rows)} of {len(rows)}; passed "
          f"{sum(bool(a.passed) for a, _ in rows)} / {sum(bool(b.passed) for _, b in rows)}")


if __name__ == "__main__":
    args = sys.argv[1:]
    main(int(args[0]) if args else 10, float(args[1]) if len(args) > 1 else 10.0,
         float(args[2]) if len(args) > 2 else None, float(args[3]) if len(args) > 3 else 0.05,
         args[4] if len(args) > 4 else "sim")
