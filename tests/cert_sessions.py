"""Recorded sessions for certificate tests: a real SQLite session store filled the way the
run engine fills it (plan, attempts, raw readings from the synthetic probe, events), then
fitted with calibration.fit and stored as a fit revision."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from calibration.designs import heldout_36, standard_36
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_truth
from procedures.analysis import analyse
from procedures.bench import sim_bench
from procedures.store import ReadingRow
from procedures.store.select import open_store

LAB_TOML = """\
[lab]
name = "Test Calibration Laboratory"
address = "2 Bench Lane, Testtown"
code = "TCL"
accreditation = "test accreditation 0000"

[certificate]
authoriser = "B. Metrologist"
customer = "Example Drilling Ltd"
specification_source = "bench file"

[turntable]
model = "NMT-3 non-magnetic turntable"
serial = "T-77"
axis_accuracy_deg = 0.01
calibration = "cert. XYZ-123 of 2026-06-01"

[field_reference]
description = "fluxgate reference magnetometer FR-2"
calibration = "cert. MAG-55 of 2026-03-01"
"""


def write_lab(folder: Path) -> Path:
    """A lab file in `folder` (as lab.toml, found next to the store)."""
    p = folder / "lab.toml"
    p.write_text(LAB_TOML, encoding="utf-8")
    return p


def record_session(
    db: Path | str,
    *,
    seed: int = 1,
    per_attitude: int = 5,
    mag_noise_nt: float = 10.0,
    serial: str = "SN-000123",
    model: str = "MB-SIM-1",
    n_verify: int = 12,
    fits: int = 1,
    key_prefix: str = "",
) -> int:
    """Record a simulated session (36 fit + n_verify held-out attitudes) and fit it, in
    the store `db` names (an SQLite file or a postgresql:// URL)."""
    rng = np.random.default_rng(seed)
    bench = sim_bench()
    ref = FieldReference(bench.field.total_nt, bench.field.dip_deg, bench.field.gravity_ms2)
    probe = SyntheticProbe(random_truth(rng), Noise(mag_nt=mag_noise_nt, acc_ms2=0.002,
                                                    temp_c=0.05),
                           rng=rng, reference=ref, alpha0_deg=3.0)
    plan = [(f"{key_prefix}fit-{i}", "fit", *map(float, row))
            for i, row in enumerate(standard_36())]
    plan += [(f"{key_prefix}verify-{i}", "verify", *map(float, row))
             for i, row in enumerate(heldout_36()[:n_verify])]
    store = open_store(db)
    try:
        sid = store.create_session(
            operator="A. Operator", unit_serial=serial, probe_model=model, probe_serial=serial,
            probe_firmware="2.4.1", bench_id=bench.id, bench=bench.to_dict(),
            procedure_name="standard-36 + 12 held out",
            procedure_text="# test procedure\n" + json.dumps(plan), plan=plan,
            simulated=True, sim={"seed": seed}, software_version="0.1.0",
        )
        store.add_event(sid, "start", {})
        t = 1000.0
        for idx, (_key, _role, a, th, p) in enumerate(plan):
            att = store.start_attempt(sid, idx)
            rows = []
            for k in range(per_attitude):
                mag, acc, temp = probe.sample(a, th, p)
                rows.append(("acquire", ReadingRow(t, idx * 100 + k, int(t * 1000),
                                                    tuple(map(float, mag)),  # type: ignore[arg-type]
                                                    tuple(map(float, acc)),  # type: ignore[arg-type]
                                                    float(temp))))
                t += 0.1
            ids = store.add_readings(att, rows)
            store.finish_attempt(att, (a, th, p), {"stable": True}, ids[0], ids[-1])
        store.add_event(sid, "stop", {"status": "complete"})
        for n in range(fits):
            analyse(store, sid, robust=None if n == 0 else "huber",
                    reason="run" if n == 0 else "refit")
    finally:
        store.close()
    return sid
