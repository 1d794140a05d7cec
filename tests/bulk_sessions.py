"""Stored sessions made fast for lab-scale tests and benchmarks: a plan, attempts and raw
readings from the synthetic probe written through the `Store` API the way the engine
writes them (one add_readings per attitude, then finish_attempt), on either backend,
without running the simulators."""

from __future__ import annotations

import json

import numpy as np

from calibration.designs import heldout_36, standard_36
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_truth
from procedures.analysis import analyse
from procedures.bench import sim_bench
from procedures.store import ReadingRow, Store


def synthesise(store: Store, *, seed: int, serial: str, n_fit: int = 36, n_verify: int = 6,
               per_attitude: int = 25, settle: int = 5, fit: bool = True) -> int:
    """Record one complete session of the synthetic probe `serial` (`n_fit` attitudes of
    standard-36, `n_verify` held out; `settle` settle-phase readings before the
    `per_attitude` acquisition readings of each) and, with `fit`, its first fit revision.
    `n_fit=0` makes a verification-only session (it verifies the unit's stored fit)."""
    rng = np.random.default_rng(seed)
    bench = sim_bench()
    ref = FieldReference(bench.field.total_nt, bench.field.dip_deg, bench.field.gravity_ms2)
    truth = random_truth(np.random.default_rng(sum(map(ord, serial))))  # one per unit
    probe = SyntheticProbe(truth, Noise(mag_nt=10.0, acc_ms2=0.002, temp_c=0.05), rng=rng,
                           reference=ref, alpha0_deg=3.0)
    plan = [(f"fit-{i}", "fit", *map(float, row)) for i, row in enumerate(standard_36()[:n_fit])]
    plan += [(f"verify-{i}", "verify", *map(float, row))
             for i, row in enumerate(heldout_36()[:n_verify])]
    sid = store.create_session(
        operator="lab", unit_serial=serial, probe_model="MB-SIM-1", probe_serial=serial,
        probe_firmware="2.4.1", bench_id=bench.id, bench=bench.to_dict(),
        procedure_name=f"synthetic {n_fit}+{n_verify}",
        procedure_text="# synthetic\n" + json.dumps(plan), plan=plan, simulated=True,
        sim={"seed": seed}, software_version="0.1.0")
    store.add_event(sid, "start", {})
    t, seq = 1.7e9 + seed * 1e4, 0
    for idx, (_key, _role, a, th, p) in enumerate(plan):
        att = store.start_attempt(sid, idx)
        n = settle + per_attitude
        mag, acc, temp = probe.sample_many([a] * n, [th] * n, [p] * n)
        rows = []
        for k in range(n):
            m, g = mag[k].tolist(), acc[k].tolist()
            rows.append(("settle" if k < settle else "acquire",
                         ReadingRow(t, seq, seq * 10, (m[0], m[1], m[2]), (g[0], g[1], g[2]),
                                    float(temp[k]))))
            t, seq = t + 0.01, seq + 1
        ids = store.add_readings(att, rows)
        store.finish_attempt(att, (a, th, p), {"stable": True}, ids[settle], ids[-1])
    store.add_event(sid, "stop", {"status": "complete"})
    if fit:
        analyse(store, sid)
    return sid
