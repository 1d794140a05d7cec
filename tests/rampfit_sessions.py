"""A stored session whose fit readings were taken while the chamber ramped (issue 13),
written through the `Store` API the way the engine writes readings, without the
simulators: a synthetic thermal probe whose temperature channel lags its sensors by a
known `channel_lag_s`, toured through standard-36 during a 25 -> 150 -> 110 deg C ramp
(the sensors following the chamber's air and the probe's core as the chamber simulator's
first-order lags), then held out at soaked plateaus. The procedure text is a real
procedure file (its `[model] lag` what the test asks) that the analysis parses."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calibration.designs import heldout_36, standard_36
from calibration.reference import FieldReference
from calibration.synthetic import Noise, ProbeTruth, SyntheticProbe, random_thermal_truth
from calibration.thermal_lag import lagged
from procedures.bench import Bench, sim_bench
from procedures.procedure import parse_procedure
from procedures.store import PlateauRow, ReadingRow, SessionStore

ROOM_C, TOP_C, DOWN_TO_C = 25.0, 150.0, 110.0
RAMP_C_PER_MIN = 4.0
HOLD_S = 300.0
AIR_TAU_S, CORE_TAU_S = 120.0, 600.0  # drivers/sim/chamber_sim.py ChamberSimConfig
VISIT_S = 4.5  # a move, a dwell and the readings of one visit
PER_VISIT = 2
RATE_HZ = 50.0
HELD_C = (85.0, 130.0)
PER_HELD = 10
SOAK = {"band_c": 1.0, "max_slope_c_per_min": 0.5, "window_s": 30.0, "timeout_s": 3600.0}
ALPHA0_DEG = 3.0

# The fit attitudes' plateau (a procedure needs one to be thermal until [ramp] parses) and
# the two held-out plateaus; the stored plan is the ramp's visits and the held-out ones.
PROCEDURE = """\
[procedure]
name = "ramp-test"
title = "fit while ramping, held out soaked"

[[grids]]
key = "F"
alpha = [0, 90, 180, 270]
theta = [30, 90, 150]
phi = [0, 120, 240]

[[grids]]
key = "V"
alpha = [45, 225]
theta = [60, 120]
phi = [60]
role = "verify"

[[plateau]]
key = "ramp"
setpoint_c = 25
attitudes = ["F"]

[[plateau]]
key = "v85"
setpoint_c = 85
role = "verify"
attitudes = ["V"]

[[plateau]]
key = "v130"
setpoint_c = 130
role = "verify"
attitudes = ["V"]

[model]
{model}
"""


def procedure_text(lag: str) -> str:
    """The procedure with `[model] lag = <lag>` (a TOML value: '"estimate"', '0', ...);
    "" leaves the key out."""
    text = PROCEDURE.format(model=f"lag = {lag}" if lag else "")
    parse_procedure(text, "<ramp test>")  # a procedure the analysis can parse
    return text


def ramp_schedule() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(visit start times s, the sensors' true temperature on a 1 s grid, the grid)."""
    up = (TOP_C - ROOM_C) / RAMP_C_PER_MIN * 60.0
    end = up + HOLD_S + (TOP_C - DOWN_TO_C) / RAMP_C_PER_MIN * 60.0
    grid = np.arange(0.0, end + 1.0, 1.0)
    setpoint = np.interp(grid, [0.0, up, up + HOLD_S, end], [ROOM_C, TOP_C, TOP_C, DOWN_TO_C])
    core = lagged(grid, lagged(grid, setpoint, AIR_TAU_S), CORE_TAU_S)
    return np.arange(0.0, end - VISIT_S, VISIT_S), core, grid


@dataclass(frozen=True)
class RampSession:
    """A recorded ramp session: its id, the true probe and what the test compares with."""

    session_id: int
    truth: ProbeTruth
    channel_lag_s: float
    n_fit: int
    span_c: tuple[float, float]


def start_session(store: SessionStore, name: str, serial: str, bench: Bench, lag: str,
                  plan: list[tuple[str, str, float, float, float]], sim: dict[str, Any],
                  plateaus: list[PlateauRow], plan_plateaus: list[int | None]) -> int:
    """A simulated session of procedure `name` (its text with `[model] lag` `lag`) on
    `bench`, created and started as the engine does; its id."""
    sid = store.create_session(
        operator="A. Operator", unit_serial=serial, probe_model="MB-SIM-1",
        probe_serial=serial, probe_firmware="2.4.1", bench_id=bench.id,
        bench=bench.to_dict(), procedure_name=name, procedure_text=procedure_text(lag),
        plan=plan, simulated=True, sim=sim, software_version="0.1.0", plateaus=plateaus,
        plan_plateaus=plan_plateaus)
    store.add_event(sid, "start", {})
    return sid


def record_ramp_session(db: Path, *, lag: str, channel_lag_s: float = 150.0, seed: int = 5,
                        serial: str = "SN-RAMP-1") -> RampSession:
    """Record one ramp session in `db` (created if need be) with procedure lag `lag`; the
    same `seed` gives the same probe and the same readings whatever `lag` says."""
    bench = sim_bench(thermal=True)
    ref = FieldReference(bench.field.total_nt, bench.field.dip_deg, bench.field.gravity_ms2)
    truth = random_thermal_truth(np.random.default_rng(seed))
    probe = SyntheticProbe(truth, Noise(mag_nt=10.0, acc_ms2=0.002, temp_c=0.05),
                           rng=np.random.default_rng(seed + 1), reference=ref,
                           alpha0_deg=ALPHA0_DEG, channel_lag_s=channel_lag_s)
    design = [tuple(map(float, a)) for a in standard_36()]
    starts, core, grid = ramp_schedule()
    plan: list[tuple[str, str, float, float, float]] = []
    plan_plateaus: list[int | None] = []
    for k in range(starts.size):
        plan.append((f"R{k:04d}", "fit", *design[k % len(design)]))
        plan_plateaus.append(None)  # taken while ramping: at no plateau
    for q, _t in enumerate(HELD_C):
        for i, row in enumerate(heldout_36()[:12]):
            plan.append((f"H{q}-{i:02d}", "verify", *map(float, row)))
            plan_plateaus.append(q)
    plateaus = [PlateauRow(q, f"v{t:g}", "verify", t, SOAK) for q, t in enumerate(HELD_C)]
    # The ramp's readings in one pass: the channel's lag runs over the whole ramp.
    t_fit = (starts[:, None] + np.arange(PER_VISIT)[None, :] / RATE_HZ).reshape(-1)
    att = np.repeat(np.array(design * (starts.size // len(design) + 1))[:starts.size],
                    PER_VISIT, axis=0)
    true_c = np.interp(t_fit, grid, core)
    mag, acc, temp = probe.sample_many(att[:, 0], att[:, 1], att[:, 2], t_fit, true_c)
    t0 = 1.8e9
    with SessionStore(db) as store:
        sid = start_session(store, "ramp-test", serial, bench, lag, plan,
                            {"seed": seed, "channel_lag_s": channel_lag_s}, plateaus,
                            plan_plateaus)
        seq = 0
        for idx in range(len(plan)):
            att_id = store.start_attempt(sid, idx)
            if idx < starts.size:
                sl = slice(idx * PER_VISIT, (idx + 1) * PER_VISIT)
                m, g, c, ts = mag[sl], acc[sl], temp[sl], t_fit[sl]
            else:  # soaked held out: the channel and the sensors agree
                _, a, th, p = plan[idx][1:]
                q = plan_plateaus[idx]
                assert q is not None
                n = PER_HELD
                m, g, c = probe.sample_many([a] * n, [th] * n, [p] * n,
                                            temp_c=[HELD_C[q]] * n)
                ts = t_fit[-1] + 3600.0 * (q + 1) + idx * 1.0 + np.arange(n) / RATE_HZ
            rows = []
            for k in range(len(ts)):
                rows.append(("acquire", ReadingRow(
                    t0 + float(ts[k]), seq, int(ts[k] * 1000),
                    (float(m[k][0]), float(m[k][1]), float(m[k][2])),
                    (float(g[k][0]), float(g[k][1]), float(g[k][2])), float(c[k]))))
                seq += 1
            ids = store.add_readings(att_id, rows)
            store.finish_attempt(att_id, plan[idx][2:], {"stable": True}, ids[0], ids[-1])
        store.add_event(sid, "stop", {"status": "complete"})
    return RampSession(sid, truth, channel_lag_s, int(t_fit.size),
                       (float(temp.min()), float(temp.max())))


PLATEAUS_C = (25.0, 70.0, 120.0)


def record_plateau_session(db: Path, *, seed: int = 7, serial: str = "SN-PLAT-1",
                           lag: str = "") -> int:
    """A plateau-and-soak session of the same probe model (its channel lags too, but every
    reading is soaked): standard-36 x 3 readings at PLATEAUS_C, 12 held out at 85 deg C."""
    bench = sim_bench(thermal=True)
    ref = FieldReference(bench.field.total_nt, bench.field.dip_deg, bench.field.gravity_ms2)
    probe = SyntheticProbe(random_thermal_truth(np.random.default_rng(seed)),
                           Noise(mag_nt=10.0, acc_ms2=0.002, temp_c=0.05),
                           rng=np.random.default_rng(seed + 1), reference=ref,
                           alpha0_deg=ALPHA0_DEG, channel_lag_s=150.0)
    plan: list[tuple[str, str, float, float, float]] = []
    plan_plateaus: list[int | None] = []
    temps: list[float] = []
    for q, t in enumerate(PLATEAUS_C):
        for i, row in enumerate(standard_36()):
            plan.append((f"T{t:g}-{i:02d}", "fit", *map(float, row)))
            plan_plateaus.append(q)
            temps.append(t)
    for i, row in enumerate(heldout_36()[:12]):
        plan.append((f"V-{i:02d}", "verify", *map(float, row)))
        plan_plateaus.append(len(PLATEAUS_C))
        temps.append(HELD_C[0])
    plateaus = [PlateauRow(q, f"p{t:g}", "fit", t, SOAK) for q, t in enumerate(PLATEAUS_C)]
    plateaus.append(PlateauRow(len(PLATEAUS_C), f"v{HELD_C[0]:g}", "verify", HELD_C[0], SOAK))
    with SessionStore(db) as store:
        sid = start_session(store, "plateau-test", serial, bench, lag, plan, {"seed": seed},
                            plateaus, plan_plateaus)
        clock, seq = 1.8e9, 0
        for idx, ((_k, _r, a, th, p), temp_c) in enumerate(zip(plan, temps, strict=True)):
            att_id = store.start_attempt(sid, idx)
            m, g, c = probe.sample_many([a] * 3, [th] * 3, [p] * 3, temp_c=[temp_c] * 3)
            rows = []
            for k in range(3):
                rows.append(("acquire", ReadingRow(
                    clock, seq, seq, (float(m[k][0]), float(m[k][1]), float(m[k][2])),
                    (float(g[k][0]), float(g[k][1]), float(g[k][2])), float(c[k]))))
                clock, seq = clock + 0.1, seq + 1
            ids = store.add_readings(att_id, rows)
            store.finish_attempt(att_id, (a, th, p), {"stable": True}, ids[0], ids[-1])
        store.add_event(sid, "stop", {"status": "complete"})
    return sid
