"""Recorded calibrations of one unit for the lab views: sessions filled the way the run
engine fills them (plan, attempts, raw readings of the synthetic probe), on any `Store`
backend, then fitted and verified by procedures.analysis (a real fit revision)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from calibration.designs import heldout_36, standard_36
from calibration.reference import FieldReference
from calibration.synthetic import Noise, ProbeTruth, SyntheticProbe, random_truth
from procedures.analysis import analyse
from procedures.bench import SIM_BENCH_TOML, Bench, parse_bench, sim_bench
from procedures.store import ReadingRow, Store

SERIAL = "CS-0042"


def bench(bench_id: str = "SIM-1", check_standard: str | None = None) -> Bench:
    """The simulated bench under another id, naming a check standard when given."""
    text = SIM_BENCH_TOML.replace('id = "SIM-1"', f'id = "{bench_id}"')
    if check_standard is not None:
        text += f'\n[check_standard]\nserial = "{check_standard}"\n'
    return parse_bench(text, f"<bench {bench_id}>")


def unit(seed: int = 7) -> ProbeTruth:
    """One unit's error model (the same unit every time it is called with `seed`)."""
    return random_truth(np.random.default_rng(seed))


def shifted(truth: ProbeTruth, mag_offset_x_nt: float) -> ProbeTruth:
    """The unit after its magnetometer's x offset moved (a knock, a magnetised part)."""
    o = np.array(truth.mag.offset, dtype=float)
    o[0] += mag_offset_x_nt
    return dataclasses.replace(truth, mag=dataclasses.replace(truth.mag, offset=o))


def record(store: Store, truth: ProbeTruth, *, seed: int, serial: str = SERIAL,
           on: Bench | None = None, per_attitude: int = 3, n_verify: int = 8,
           fit_attitudes: bool = True) -> int:
    """Record one calibration session of `truth` on bench `on` (default SIM-1) and fit it
    (without `fit_attitudes`: a verification only, verify-only against the stored one)."""
    b = on or sim_bench()
    rng = np.random.default_rng(seed)
    ref = FieldReference(b.field.total_nt, b.field.dip_deg, b.field.gravity_ms2)
    probe = SyntheticProbe(truth, Noise(mag_nt=10.0, acc_ms2=0.002, temp_c=0.05),
                           rng=rng, reference=ref, alpha0_deg=3.0)
    plan = [(f"fit-{i}", "fit", *map(float, row)) for i, row in enumerate(standard_36())
            if fit_attitudes]
    plan += [(f"verify-{i}", "verify", *map(float, row))
             for i, row in enumerate(heldout_36()[:n_verify])]
    sid = store.create_session(
        operator="A. Operator", unit_serial=serial, probe_model="MB-SIM-1",
        probe_serial=serial, probe_firmware="2.4.1", bench_id=b.id, bench=b.to_dict(),
        procedure_name="lab-views-test", procedure_text="# test\n" + json.dumps(plan),
        plan=plan, simulated=True, sim={"seed": seed}, software_version="0.1.0")
    t = 1000.0
    for idx, (_key, _role, a, th, p) in enumerate(plan):
        att = store.start_attempt(sid, idx)
        rows = []
        for k in range(per_attitude):
            mag, acc, temp = probe.sample(a, th, p)
            rows.append(("acquire", ReadingRow(
                t, idx * 100 + k, int(t * 1000), (float(mag[0]), float(mag[1]), float(mag[2])),
                (float(acc[0]), float(acc[1]), float(acc[2])), float(temp))))
            t += 0.1
        ids = store.add_readings(att, rows)
        store.finish_attempt(att, (a, th, p), {"stable": True}, ids[0], ids[-1])
    analyse(store, sid)
    return sid


def calibrations(store: Store, n: int = 6, jump_nt: float = 100.0) -> list[int]:
    """`n` calibrations of SERIAL alternating between benches SIM-1 and LAB-2 (both naming
    it their check standard), the last after its x offset jumped by `jump_nt`."""
    truth = unit()
    return [record(store, shifted(truth, jump_nt) if i == n - 1 else truth, seed=100 + i,
                   on=bench("LAB-2" if i % 2 else "SIM-1", check_standard=SERIAL))
            for i in range(n)]
