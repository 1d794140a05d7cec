"""A recorded thermal session for certificate tests, without the thermal analysis: a real
SQLite store filled as the engine fills it (plan over four temperature plateaus, held-out
attitudes at room temperature), readings from a synthetic probe whose parameters move with
temperature, fitted with calibration.fit at given degrees and stored as a fit revision
whose summary carries per-plateau verdicts made here (procedures.fit_summary)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from calibration.designs import heldout_36, standard_36
from calibration.fit import fit
from calibration.reference import FieldReference
from calibration.synthetic import (
    Noise,
    ProbeTruth,
    SyntheticProbe,
    TriadTruth,
    random_thermal_truth,
)
from procedures.analysis import DEFAULT_FREE, readings_for
from procedures.bench import sim_bench
from procedures.fit_summary import Check, PlateauVerdict
from procedures.store import PlateauRow, ReadingRow, SessionStore

SETPOINTS_C = (25.0, 60.0, 100.0, 150.0)
SOAK = {"band_c": 1.0, "max_slope_c_per_min": 0.5, "window_s": 30.0, "timeout_s": 3600.0}


def plateau_verdicts(passed: Sequence[bool | None]) -> tuple[PlateauVerdict, ...]:
    """One verdict per plateau of SETPOINTS_C (a failing one with its worst finding)."""
    out = []
    for t, ok in zip(SETPOINTS_C, passed, strict=True):
        az = 0.05 if ok else 0.61
        out.append(PlateauVerdict(
            setpoint_c=t, mean_temp_c=t + 0.013, role="fit", n_attitudes=36, passed=ok,
            worst_finding=None if ok else f"azimuth error {az} deg at attitude 7 exceeds "
            "the tolerance 0.5 deg",
            checks={"azimuth": Check(az, 0.5, "deg", bool(ok)),
                    "total_field": Check(12.5, 200.0, "nT", True)}))
    return tuple(out)


def truth_of(seed: int, acc_thermal: bool = True) -> ProbeTruth:
    """The thermal probe truth a session of `seed` is recorded with (`acc_thermal` False:
    an accelerometer that does not move with temperature)."""
    truth = random_thermal_truth(np.random.default_rng(seed))
    if acc_thermal:
        return truth
    return ProbeTruth(truth.mag, TriadTruth(truth.acc.matrix, truth.acc.offset))


def record_thermal_session(
    db: Path,
    *,
    seed: int = 3,
    per_attitude: int = 4,
    degrees: str = "2,1,1",
    passed: Sequence[bool | None] | None = (True, True, True, True),
    serial: str = "SN-THERM-1",
    acc_thermal: bool = True,
    verify_c: float = SETPOINTS_C[0],
) -> int:
    """Record 36 fit attitudes at each of SETPOINTS_C and 12 held-out ones at `verify_c`, fit
    them at `degrees` and store the fit (with plateau verdicts `passed`, None: no plateaus
    in the summary, as a fit made before the thermal analysis)."""
    bench = sim_bench()
    ref = FieldReference(bench.field.total_nt, bench.field.dip_deg, bench.field.gravity_ms2)
    rng = np.random.default_rng(seed + 1000)
    probe = SyntheticProbe(truth_of(seed, acc_thermal),
                           Noise(mag_nt=10.0, acc_ms2=0.002, temp_c=0.02),
                           rng=rng, reference=ref, alpha0_deg=3.0)
    plan: list[tuple[str, str, float, float, float]] = []
    plan_plateaus: list[int | None] = []
    temps: list[float] = []
    for q, t in enumerate(SETPOINTS_C):
        for i, row in enumerate(standard_36()):
            plan.append((f"T{t:g}-fit-{i}", "fit", *map(float, row)))
            plan_plateaus.append(q)
            temps.append(t)
    for i, row in enumerate(heldout_36()[:12]):
        plan.append((f"T{verify_c:g}-verify-{i}", "verify", *map(float, row)))
        plan_plateaus.append(SETPOINTS_C.index(verify_c) if verify_c in SETPOINTS_C else None)
        temps.append(verify_c)
    plateaus = [PlateauRow(q, f"T{t:g}", "fit", t, SOAK) for q, t in enumerate(SETPOINTS_C)]
    with SessionStore(db) as store:
        sid = store.create_session(
            operator="A. Operator", unit_serial=serial, probe_model="MB-SIM-1",
            probe_serial=serial, probe_firmware="2.4.1", bench_id=bench.id,
            bench=bench.to_dict(), procedure_name="thermal 25-150 test",
            procedure_text="# test procedure\n" + json.dumps(plan), plan=plan,
            simulated=True, sim={"seed": seed}, software_version="0.1.0",
            plateaus=plateaus, plan_plateaus=plan_plateaus,
        )
        store.add_event(sid, "start", {})
        clock = 1000.0
        for idx, ((_key, _role, a, th, p), temp_c) in enumerate(zip(plan, temps, strict=True)):
            att = store.start_attempt(sid, idx)
            rows = []
            for k in range(per_attitude):
                mag, acc, temp = probe.sample(a, th, p, temp_c=temp_c)
                rows.append(("acquire", ReadingRow(clock, idx * 100 + k, int(clock * 1000),
                                                    tuple(map(float, mag)),  # type: ignore[arg-type]
                                                    tuple(map(float, acc)),  # type: ignore[arg-type]
                                                    float(temp))))
                clock += 0.1
            ids = store.add_readings(att, rows)
            store.finish_attempt(att, (a, th, p), {"stable": True}, ids[0], ids[-1])
        store.add_event(sid, "stop", {"status": "complete"})
        readings = readings_for(store, sid, "fit")
        result = fit(readings, ref, free=DEFAULT_FREE, degrees=degrees,
                     source=f"session {sid}")
        summary: dict[str, object] = {"passed": None, "verdict": "NOT VERIFIED",
                                      "note": f"thermal fit, degrees {degrees}"}
        if passed is not None:
            summary["plateaus"] = [p.to_dict() for p in plateau_verdicts(passed)]
        store.add_fit(sid, {"free": list(DEFAULT_FREE), "robust": None, "reason": "run",
                            "degrees": degrees}, result.to_json(), None, None, summary)
    return sid
