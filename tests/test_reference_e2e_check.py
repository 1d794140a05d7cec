"""`magbench check` on a bench file with [reference], in a subprocess, against a `magbench
sim` process and a simulated reference on a pty: the reference answers with its identity
and its field agrees with the bench's (exit 0); a field off the bench's, or no reference
on the line, is a FAIL line naming what to do (exit 2, no traceback)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.sim.refmag_sim import RefmagSimConfig, RefmagSimulator
from tests.sim_process import bench_file, magbench_sim

ROOT = Path(__file__).resolve().parents[1]
TOTAL_NT, DIP_DEG = 50000.0, 70.0


def reference_config(extra_down_nt: float = 0.0) -> RefmagSimConfig:
    dip = math.radians(DIP_DEG)
    return RefmagSimConfig(main_ned_nt=(TOTAL_NT * math.cos(dip), 0.0,
                                        TOTAL_NT * math.sin(dip) + extra_down_nt))


def check(bench: Path, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", "check", "--bench", str(bench),
                           "--db", str(tmp_path / "s.sqlite")],
                          cwd=ROOT, env=os.environ, capture_output=True, text=True,
                          timeout=120)


def with_reference(bench: Path, port: str, optional: bool = False) -> Path:
    bench.write_text(bench.read_text() + f'[reference]\nprofile = "refmag"\nport = "{port}"\n'
                     + ("optional = true\n" if optional else ""))
    return bench


def lines_of(done: subprocess.CompletedProcess[str], name: str) -> list[str]:
    return [ln for ln in done.stdout.splitlines() if f"  {name}:" in ln]


@pytest.fixture(scope="module")
def sim():
    with magbench_sim() as s:
        yield s


def test_check_talks_to_the_reference_and_finds_its_field_agrees(tmp_path, sim):
    with RefmagSimulator(reference_config()) as ref:
        bench = with_reference(bench_file(tmp_path, sim.port, sim.probe, dip_deg=DIP_DEG),
                               ref.path)
        done = check(bench, tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    (answers,) = lines_of(done, "reference magnetometer answers")
    assert answers.startswith("ok") and ref.path in answers and "serial" in answers
    (field,) = lines_of(done, "reference field agrees with the bench's")
    assert field.startswith("ok")
    total = float(field.split("total ")[1].split(" nT")[0])
    assert abs(total - TOTAL_NT) < 50.0  # the simulator's field, not the bench's number


def test_a_reference_field_off_the_bench_is_a_fail_line(tmp_path, sim):
    with RefmagSimulator(reference_config(3000.0)) as ref:
        bench = with_reference(bench_file(tmp_path, sim.port, sim.probe, dip_deg=DIP_DEG),
                               ref.path)
        done = check(bench, tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stdout + done.stderr
    assert lines_of(done, "reference magnetometer answers")[0].startswith("ok")
    (field,) = lines_of(done, "reference field agrees with the bench's")
    assert field.startswith("FAIL") and "field_limit_nt" in field and "50000 nT" in field


@pytest.mark.parametrize("optional", [False, True])
def test_no_reference_on_the_line_is_a_fail_line(tmp_path, sim, optional):
    gone = str(tmp_path / "no-such-tty")
    bench = with_reference(bench_file(tmp_path, sim.port, sim.probe, dip_deg=DIP_DEG), gone,
                           optional=optional)
    done = check(bench, tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stdout + done.stderr
    (line,) = lines_of(done, "reference magnetometer line")
    assert line.startswith("FAIL") and gone in line and "[reference] port" in line
    assert ("optional" in line) == optional
    # the other devices were still checked
    assert lines_of(done, "probe identity")[0].startswith("ok")
