"""`magbench design` in a subprocess: the written procedure loads, runs on the simulated
bench and says what it predicts; refusals are one line with exit code 2."""

from __future__ import annotations

import json
import re
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np

from calibration.design import DesignModel, Predictor, check_reversals, evaluate
from calibration.reference import FieldReference
from procedures.bench import SIM_BENCH_TOML, sim_bench
from procedures.design import design_procedure
from procedures.estimate import estimate_s
from procedures.procedure import load_procedure

ROOT = Path(__file__).resolve().parents[1]
SMALL = "alpha=0:180:45 theta=30:91:30 phi=0:360:60"  # a coarse grid: a quick choice


def magbench(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=600)


def _bench(tmp_path: Path) -> Path:
    b = tmp_path / "bench.toml"
    b.write_text(SIM_BENCH_TOML, encoding="utf-8")
    return b


def _one_line_error(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


def test_designed_procedure_loads_states_its_prediction_and_runs(tmp_path):
    out = tmp_path / "designed.toml"
    bench = _bench(tmp_path)
    proc = magbench("design", "--model", "room", "--target-u-az", "0.05", "--bench",
                    str(bench), "--out", str(out), "--readings", "20", "--candidates", SMALL)
    assert proc.returncode == 0, proc.stderr
    text = out.read_text(encoding="utf-8")
    # The header states the predicted U per quantity and the duration; stdout the same.
    m = re.search(r"Predicted U .*: azimuth ([\d.]+) / [\d.]+, zenith ([\d.]+) / [\d.]+, "
                  r"toolface ([\d.]+)", text)
    assert m, text[:800]
    u_az = float(m.group(1))
    assert 0 < u_az <= 0.05
    printed = re.search(r"azimuth\s+([\d.]+) deg", proc.stdout)
    assert printed and abs(float(printed.group(1)) - u_az) < 1e-3
    dur = re.search(r"Estimated duration on bench SIM-1: (\d+):(\d\d)", text)
    assert dur and f"{dur.group(1)}:{dur.group(2)}" in proc.stdout
    # An ordinary procedure: the loader takes it, its attitudes keep their reversal pairs,
    # and its duration is the one `magbench procedures` estimates.
    p = load_procedure(out)
    check_reversals(np.array([a.angles for a in p.fit_attitudes]))
    assert p.acquisition.readings == 20 and len(p.verify_attitudes) == 8
    total, _ = estimate_s(p, sim_bench().kinematics)
    assert int(dur.group(1)) * 60 + int(dur.group(2)) == round(total)
    run = magbench("run", "--sim", "--procedure", str(out), "--unit", "SIM-DES1", "--db",
                   str(tmp_path / "s.sqlite"), "--quiet", "--seed", "3")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "PASS" in run.stdout
    # The held-out azimuth errors of the run are within what was predicted (k=2 max).
    az = re.search(r"azimuth\s+max \|error\|\s+([\d.]+) deg", run.stdout)
    assert az and float(az.group(1)) < 3 * u_az


def test_out_is_not_overwritten_without_force_nor_ever_the_bench(tmp_path):
    bench = _bench(tmp_path)
    before = bench.read_text(encoding="utf-8")
    proc = magbench("design", "--model", "room", "--target-u-az", "0.05", "--bench",
                    str(bench), "--out", str(bench), "--force")
    assert "is the bench file" in _one_line_error(proc)
    assert bench.read_text(encoding="utf-8") == before
    taken = tmp_path / "taken.toml"
    taken.write_text("# mine\n", encoding="utf-8")
    proc = magbench("design", "--model", "room", "--target-u-az", "0.05", "--sim",
                    "--out", str(taken))
    assert "already exists" in _one_line_error(proc)
    assert taken.read_text(encoding="utf-8") == "# mine\n"


def test_unreachable_target_says_the_best_reachable(tmp_path):
    out = tmp_path / "p.toml"
    proc = magbench("design", "--model", "room", "--target-u-az", "0.0001", "--sim",
                    "--out", str(out), "--readings", "10", "--candidates", SMALL)
    line = _one_line_error(proc)
    assert re.search(r"at best U\(azimuth\) 0\.\d+ deg \(target 0\.0001\)", line), line
    assert not out.exists()


def test_bad_candidates_and_targets_are_one_line(tmp_path):
    out = tmp_path / "p.toml"
    proc = magbench("design", "--model", "room", "--target-u-az", "0.05", "--sim", "--out",
                    str(out), "--candidates", "alpha=0:180:45 theta=30:400:30 phi=0")
    assert "--candidates: theta=30:400:30" in _one_line_error(proc)
    proc = magbench("design", "--model", "room", "--target-u-az", "-1", "--sim", "--out",
                    str(out))
    assert "U(azimuth) must be a positive number" in _one_line_error(proc)
    assert not out.exists()


def test_a_candidate_step_too_fine_is_refused_before_listing_the_angles(tmp_path):
    # 1.8e11 angles: refused from their count, not after building the list
    out = tmp_path / "p.toml"
    proc = magbench("design", "--model", "room", "--target-u-az", "0.05", "--sim", "--out",
                    str(out), "--candidates", "alpha=0:180:1e-9 theta=30:91:30 phi=0")
    assert "--candidates: alpha=0:180:1e-9: expected 1 to 360 angles" in _one_line_error(proc)
    # an infinite stop is a typing mistake, not an overflow traceback
    proc = magbench("design", "--model", "room", "--target-u-az", "0.05", "--sim", "--out",
                    str(out), "--candidates", "alpha=0:inf:1 theta=30:91:30 phi=0")
    assert "--candidates: alpha=0:inf:1: expected start:stop:step" in _one_line_error(proc)
    assert not out.exists()


def test_thermal_design_keeps_the_plateaus_and_soaks():
    d = design_procedure("thermal", {"azimuth": 0.05}, sim_bench(thermal=True), readings=20,
                         candidates=SMALL)
    p = d.procedure
    assert [q.setpoint_c for q in p.plateaus] == [25.0, 70.0, 90.0, 110.0, 150.0]
    assert p.model.degrees == "2,1,1"
    assert d.design.u.of("azimuth") <= 0.05
    # hours of soak dominate, as in thermal-4, and the header says so
    total, _ = estimate_s(p, sim_bench(thermal=True).kinematics, sim_bench(thermal=True).chamber)
    assert total > 3600 and abs(total - d.duration_s) < 1.0
    assert "Estimated duration on bench SIM-1: " in d.text


def test_design_stop_writes_a_stop_rule_whose_run_stops_early(tmp_path):
    # The design assumes a 30 nT probe; the simulated one has 10 nT, so the plan holds
    # about nine times the information needed and the [stop] rule ends it early.
    out = tmp_path / "designed-stop.toml"
    proc = magbench("design", "--model", "room", "--target-u-az", "0.05", "--sim", "--out",
                    str(out), "--readings", "100", "--candidates", SMALL, "--noise-nt", "30",
                    "--stop")
    assert proc.returncode == 0, proc.stderr
    assert "stop rule: the run stops acquiring" in proc.stdout
    p = load_procedure(out)
    assert p.stop is not None and p.stop.target_u_az_deg == 0.05
    assert p.stop.target_u_zen_deg is None and p.stop.target_u_tf_deg is None
    text = out.read_text(encoding="utf-8")
    assert "Envelope: the file's 8 held-out attitudes" in text
    # The header's U is the stop rule's quantity: worst over the file's own held-out
    # attitudes, not over heldout_36.
    m = re.search(r"Predicted U .*: azimuth ([\d.]+) /", text)
    assert m
    verify = np.array([a.angles for a in p.verify_attitudes])
    ref = FieldReference(50_000.0, 70.0)
    fit_atts = np.array([a.angles for a in p.fit_attitudes])
    there = evaluate(Predictor(DesignModel(ref, 30.0, 0.002), verify), fit_atts, 100)
    assert abs(there.u.of("azimuth") - float(m.group(1))) < 2e-4
    assert float(m.group(1)) <= 0.05

    db = tmp_path / "s.sqlite"
    run = magbench("run", "--sim", "--procedure", str(out), "--unit", "SIM-DES2", "--db",
                   str(db), "--quiet", "--seed", "5")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "stop rule: target reached: U(azimuth)" in run.stderr
    with sqlite3.connect(db) as con:
        plan = dict(con.execute("SELECT idx, role FROM plan"))
        done = {int(r[0]) for r in con.execute(
            "SELECT a.plan_idx FROM attempt_done d JOIN attempts a ON a.id = d.attempt_id")}
        (reached,) = [json.loads(r[0]) for r in con.execute(
            "SELECT data_json FROM events WHERE kind='target_reached'")]
    assert {i for i, role in plan.items() if role == "verify"} <= done
    assert len(done) < len(plan)
    assert reached["u_az_deg"] <= 0.05
    assert "PASS" in run.stdout


def test_design_stop_refusals_are_one_line_before_choosing(tmp_path):
    out = tmp_path / "p.toml"
    proc = magbench("design", "--model", "thermal", "--target-u-az", "0.05", "--sim",
                    "--out", str(out), "--stop")
    assert "--stop: the stop rule works at room temperature only" in _one_line_error(proc)
    proc = magbench("design", "--model", "room", "--target-u-az", "0.05", "--sim",
                    "--out", str(out), "--stop", "--statistic", "rms")
    assert "--stop: the stop rule judges the worst held-out attitude" in _one_line_error(proc)
    proc = magbench("design", "--model", "room", "--target-u-az", "0.05",
                    "--target-u-tf", "12", "--sim", "--out", str(out), "--stop")
    assert "--target-u-tf: the stop rule takes a target up to 10 deg" in _one_line_error(proc)
    proc = magbench("design", "--model", "room", "--target-u-az", "nan", "--sim",
                    "--out", str(out), "--stop")
    assert "U(azimuth) must be a positive number" in _one_line_error(proc)
    assert not out.exists()
