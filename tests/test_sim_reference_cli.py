"""`magbench sim --reference` as a user runs it: both ptys printed, the reference answering
on its own, its printed [reference] line usable in a bench file; mistakes one line, exit 2."""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drivers.profiles import load_refmag_profile, reference_profile
from drivers.refmag import Refmag
from procedures.bench import parse_bench

ROOT = Path(__file__).resolve().parents[1]


def magbench_sim(*extra: str) -> tuple[subprocess.Popen[str], dict[str, str]]:
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "sim", "--port", "0", *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    lines: dict[str, str] = {}
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("Ctrl+C"):
            break
        lines[line.split(":", 1)[0]] = line.strip()
    return proc, lines


def stop(proc: subprocess.Popen[str]) -> None:
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err


def test_sim_with_a_reference_prints_both_ports_and_the_reference_streams():
    proc, lines = magbench_sim("--reference", "--variation", "quiet",
                               "--reference-clock-offset", "-2.5")
    try:
        assert "probe" in lines and "reference" in lines, lines
        probe_path = lines["probe"].split()[1]
        ref_path = lines["reference"].split()[1]
        assert Path(probe_path).exists() and Path(ref_path).exists()
        assert ref_path != probe_path
        # the printed [reference] settings, pasted into a bench file, load
        table = lines["reference"].split("[reference] ", 1)[1].replace(", ", "\n")
        bench = parse_bench('[bench]\nid = "B1"\nlab = "L"\n[location]\nlatitude_deg = 55\n'
                            'longitude_deg = 37\n[field]\nsource = "measured"\n'
                            'total_nt = 50000\ndip_deg = 65\n[turntable]\n'
                            "axis_accuracy_deg = 0.01\n[reference]\n" + table + "\n",
                            "b.toml")
        assert bench.reference is not None and bench.reference.port == ref_path
        prof = dataclasses.replace(load_refmag_profile(reference_profile("refmag")),
                                   port=ref_path)
        with Refmag(prof) as ref:
            assert ref.identify().serial in lines["reference"]
            ref.start()
            got = ref.collect(n=5)
            ref.stop()
    finally:
        stop(proc)
    # the probe's site field (the ideal probe: 50000 nT, dip 65), north-east-down
    b = np.mean([s.field_nt for s in got], axis=0)
    assert np.linalg.norm(b) == pytest.approx(50000.0, abs=100.0)
    assert np.degrees(np.arcsin(b[2] / np.linalg.norm(b))) == pytest.approx(65.0, abs=0.2)


def test_sim_without_a_reference_prints_no_reference_line():
    proc, lines = magbench_sim()
    stop(proc)
    assert "probe" in lines and "reference" not in lines


@pytest.mark.parametrize(("args", "says"), [
    (["--variation", "hurricane"], "--variation: expected one of none, quiet, steps, storm"),
    (["--reference", "--reference-clock-offset", "9"], "--reference-clock-offset: expected"),
    (["--reference", "--reference-clock-offset", "nan"], "--reference-clock-offset: expected"),
    (["--reference-clock-offset", "1"], "--reference-clock-offset: given without --reference"),
])
def test_sim_reference_mistakes_are_one_line_and_exit_2(args, says):
    out = subprocess.run([sys.executable, "-m", "app.cli", "sim", "--port", "0", *args],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stderr
    err = out.stderr.strip()
    assert "\n" not in err and says in err and "Traceback" not in err, err
