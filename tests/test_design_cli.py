"""`magbench design` in a subprocess: the written procedure loads, runs on the simulated
bench and says what it predicts; refusals are one line with exit code 2."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from calibration.design import check_reversals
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
