"""`magbench fit` end to end in a subprocess, as a user runs it."""

import json
import subprocess
import sys

import numpy as np
import pytest

from calibration.designs import standard_36
from calibration.readings_csv import format_readings_csv
from calibration.reference import FieldReference
from calibration.result import CalibrationResult
from calibration.synthetic import Noise, SyntheticProbe, random_truth


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "app.cli", "fit", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
    )


@pytest.fixture(scope="module")
def probe_csv(tmp_path_factory):
    d = tmp_path_factory.mktemp("fit")
    rng = np.random.default_rng(11)
    truth = random_truth(rng)
    probe = SyntheticProbe(
        truth, Noise(10.0, 0.002), rng=rng, reference=FieldReference(50_000.0, 65.2), alpha0_deg=3.0
    )
    path = d / "readings.csv"
    path.write_text(format_readings_csv(probe.readings(standard_36(), 20)))
    return d, path, truth


def test_fit_writes_result_and_prints_summary(probe_csv):
    d, path, truth = probe_csv
    out = d / "result.json"
    p = run(path, "--field-nt", 50000, "--dip-deg", 65, "--free", "dip,alpha0", "--out", out)
    assert p.returncode == 0, p.stderr
    assert "720 readings at 36 attitudes" in p.stdout
    assert "alpha0" in p.stdout and "misalignment xy" in p.stdout
    res = CalibrationResult.from_json(out.read_text())
    assert abs(np.degrees(res.alpha0) - 3.0) < 0.01
    assert abs(np.degrees(res.dip) - 65.2) < 0.01
    # The file's matrix and offset correct the raw readings: M K = I.
    doc = json.loads(out.read_text())
    M = np.array(doc["magnetometer"]["matrix"])
    np.testing.assert_allclose(M @ truth.mag.matrix, np.eye(3), atol=1e-4)
    np.testing.assert_allclose(doc["magnetometer"]["offset"], truth.mag.offset, atol=3.0)
    assert doc["accelerometer"]["parameters"]["misalignment_xy"]["unit"] == "deg"


def test_robust_and_no_free(probe_csv):
    d, path, _ = probe_csv
    out = d / "r2.json"
    p = run(
        path,
        "--field-nt",
        50000,
        "--dip-deg",
        65.2,
        "--free",
        "none",
        "--robust",
        "--alpha0-deg",
        3,
        "--out",
        out,
    )
    assert p.returncode == 0, p.stderr
    assert "down-weighted readings: 0" in p.stdout
    doc = json.loads(out.read_text())
    assert doc["fit"]["robust"] == "soft_l1" and doc["fit"]["free"] == []


def write(d, name, text):
    path = d / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "name, text, expected",
    [
        (
            "nocol.csv",
            "alpha_deg,theta_deg,phi_deg,mx,my\n0,0,0,1,2\n",
            "nocol.csv: line 1: missing column 'mz'",
        ),
        (
            "text.csv",
            "alpha_deg,theta_deg,phi_deg,mx,my,mz\n0,30,0,1,x1,3\n",
            "text.csv: line 2, column my: expected a number, got 'x1'",
        ),
        (
            "nan.csv",
            "alpha_deg,theta_deg,phi_deg,mx,my,mz\n0,30,0,1,2,nan\n",
            "nan.csv: line 2, column mz: expected a finite number, got 'nan'",
        ),
        (
            "few.csv",
            "alpha_deg,theta_deg,phi_deg,mx,my,mz\n0,30,0,1,2,3\n0,90,0,1,2,3\n",
            "few.csv: too few attitudes: 2 found, at least 5 needed",
        ),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, name, text, expected):
    path = write(tmp_path, name, text)
    p = run(path, "--field-nt", 50000, "--dip-deg", 65, "--out", tmp_path / "o.json")
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr
    assert lines[0].startswith("magbench: error: ")
    assert expected in lines[0]
    assert not (tmp_path / "o.json").exists()


def test_attitudes_that_cannot_separate_are_refused(tmp_path):
    rng = np.random.default_rng(2)
    probe = SyntheticProbe(random_truth(rng), Noise(5.0, 0.001), rng=rng)
    design = np.array([(a, 90.0, p) for a in (0.0, 180.0) for p in range(0, 360, 60)])
    path = write(tmp_path, "flat.csv", format_readings_csv(probe.readings(design, 3)))
    p = run(path, "--field-nt", 50000, "--dip-deg", 65, "--out", tmp_path / "o.json")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    line = p.stderr.strip()
    assert "\n" not in line
    assert "flat.csv: the 12 attitudes cannot tell apart magnetometer (sensitivity" in line
    assert "dip" in line and "add attitudes at two or more zenith angles" in line


def test_missing_file_and_bad_options(tmp_path):
    p = run(tmp_path / "nope.csv", "--field-nt", 50000, "--dip-deg", 65, "--out", tmp_path / "o")
    assert p.returncode == 2 and "nope.csv: cannot read" in p.stderr
    p = run(
        tmp_path / "nope.csv",
        "--field-nt",
        50000,
        "--dip-deg",
        65,
        "--free",
        "T",
        "--out",
        tmp_path / "o",
    )
    assert p.returncode == 2 and "absorbed by the sensitivities" in p.stderr
    p = run(tmp_path / "nope.csv", "--field-nt", "lots", "--dip-deg", 65, "--out", tmp_path / "o")
    assert p.returncode == 2 and "--field-nt" in p.stderr


def test_summary_names_the_temperature_model(probe_csv, tmp_path):
    d, path, _ = probe_csv
    out = tmp_path / "r.json"
    p = run(path, "--field-nt", 50000, "--dip-deg", 65, "--out", out)
    assert p.returncode == 0, p.stderr
    # One temperature plateau: the automatic choice is the room-temperature model, valid
    # over the temperatures the readings span.
    line = next(x for x in p.stdout.splitlines() if x.startswith("temperature model:"))
    assert "room-temperature (degree 0)" in line and "T_ref 25 deg C" in line
    # A temperature model on one plateau is refused: one line, nothing written.
    p = run(
        path,
        "--field-nt",
        50000,
        "--dip-deg",
        65,
        "--degrees",
        "1,0,0",
        "--out",
        out.with_suffix(".x"),
    )
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "1 temperature plateau" in p.stderr and not out.with_suffix(".x").exists()
    for bad in ("nan", "inf", "400"):
        p = run(path, "--field-nt", 50000, "--dip-deg", 65, "--t-ref-c", bad, "--out", out)
        assert p.returncode == 2 and p.stderr.startswith("magbench: error: --t-ref-c: ")
