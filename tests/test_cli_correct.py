"""`magbench correct` (and `magbench fit` of a thermal CSV) end to end in a subprocess."""

import csv
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calibration.azimuth import azimuth, zenith_toolface
from calibration.designs import heldout_36, standard_36
from calibration.readings import Readings, concatenate
from calibration.readings_csv import format_readings_csv
from calibration.reference import FieldReference
from calibration.result import CalibrationResult
from calibration.synthetic import Noise, SyntheticProbe, random_thermal_truth, random_truth

REPO = Path(__file__).resolve().parent.parent
DATA = Path(__file__).parent / "data"
TRUE = FieldReference(50_000.0, 65.0)
ALPHA0_DEG = 2.0
PLATEAUS = (25.0, 60.0, 110.0, 150.0)
HELD_C = (85.0, 170.0)  # 85: between plateaus, not fitted; 170: outside the calibrated range


def magbench(*args):
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=REPO,
    )


def one_error_line(p, *fragments):
    assert p.returncode == 2, p.stdout + p.stderr
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("magbench: error: ")
    for f in fragments:
        assert f in lines[0]
    return lines[0]


def rows(path):
    return list(csv.DictReader(io.StringIO(Path(path).read_text())))


def wrapped_deg(x):
    return np.degrees(np.angle(np.exp(1j * np.radians(x))))


@pytest.fixture(scope="module")
def thermal(tmp_path_factory):
    """A thermal probe fitted by `magbench fit` from four plateaus, and held-out readings."""
    d = tmp_path_factory.mktemp("correct")
    rng = np.random.default_rng(5)
    truth = random_thermal_truth(rng)
    probe = SyntheticProbe(
        truth, Noise(10.0, 0.002, 0.05), rng=rng, reference=TRUE, alpha0_deg=ALPHA0_DEG
    )
    fitted = concatenate([probe.readings(standard_36(), 4, temp_c=t) for t in PLATEAUS])
    fit_csv = d / "fit.csv"
    fit_csv.write_text(format_readings_csv(fitted))
    held = concatenate([probe.readings(heldout_36(), 2, temp_c=t) for t in HELD_C])
    held_csv = d / "held.csv"
    held_csv.write_text(format_readings_csv(held))
    result = d / "result.json"
    p = magbench("fit", fit_csv, "--field-nt", 50000, "--dip-deg", 65, "--out", result)
    assert p.returncode == 0, p.stderr
    return d, truth, fit_csv, held, held_csv, result, p.stdout


def test_fit_of_a_thermal_csv_says_which_model(thermal):
    _, _, _, _, _, result, stdout = thermal
    line = next(x for x in stdout.splitlines() if x.startswith("temperature model:"))
    # Four plateaus: the automatic choice fits a thermal model, valid over what was fitted.
    assert "thermal" in line and "chosen by BIC" in line and "T_ref 25 deg C" in line
    lo, hi = (float(v) for v in line.split("valid ")[1].split(" deg C")[0].split(" to "))
    assert 24.0 < lo < 26.0 and 149.0 < hi < 151.0
    res = CalibrationResult.from_json(result.read_text())
    assert res.temperature is not None and not res.temperature.constant
    # The fit's own check corrects each reading at its temperature: azimuth at noise level
    # (10 nT on a 21000 nT horizontal field is 0.03 deg), not the T_ref constants' error.
    check = next(x for x in stdout.splitlines() if "RMS before -> after" in x)
    assert "each corrected at its own temperature" in check
    after = float(check.split("azimuth ")[1].split(" -> ")[1].split(" deg")[0])
    assert after < 0.1


def test_correct_held_out_temperature_to_the_noise_floor(thermal):
    d, truth, _, held, held_csv, result, _ = thermal
    out = d / "corrected.csv"
    p = magbench("correct", result, held_csv, "--out", out)
    assert p.returncode == 0, p.stderr
    got = rows(out)
    assert len(got) == len(held)
    # Each output row names the input line it came from and its commanded angles.
    assert [int(r["line"]) for r in got] == list(range(2, len(held) + 2))
    np.testing.assert_allclose(
        [float(r["alpha_deg"]) for r in got], np.degrees(held.alpha), atol=1e-9
    )
    flag = np.array([r["out_of_range"] == "1" for r in got])
    temp = np.array([float(r["temp_c"]) for r in got])
    np.testing.assert_array_equal(flag, temp > 151.0)  # the 170 deg C half, only
    # One warning line naming the file, the count and the calibrated range.
    warnings = [x for x in p.stderr.splitlines() if x.startswith("magbench: warning:")]
    assert len(warnings) == 1 and p.stderr.strip() == warnings[0]
    assert f"{held_csv}: {flag.sum()} of {len(held)} readings lie outside" in warnings[0]
    assert "24.9 to 150." in warnings[0] or "25.0 to 150." in warnings[0]

    res = CalibrationResult.from_json(result.read_text())
    az = np.array([float(r["azimuth_deg"]) for r in got])
    zen = np.array([float(r["zenith_deg"]) for r in got])
    commanded = np.degrees(held.alpha) + np.degrees(res.alpha0)
    err = wrapped_deg(az - commanded)[~flag]
    # The noise floor: the same readings corrected with the true parameters at the probe's
    # true temperature (85 deg C), against the true bench zero.
    inside = held.subset(~flag)
    Km, om = truth.mag.at(np.full(len(inside), HELD_C[0]))
    Ka, oa = truth.acc.at(np.full(len(inside), HELD_C[0]))
    m = np.linalg.solve(Km, (inside.mag - om)[:, :, None])[:, :, 0]
    a = np.linalg.solve(Ka, (inside.acc - oa)[:, :, None])[:, :, 0]
    zt, tt = zenith_toolface(a)
    floor = wrapped_deg(np.degrees(azimuth(m, zt, tt)) - np.degrees(inside.alpha) - ALPHA0_DEG)
    rms, rms_floor = np.sqrt(np.mean(err**2)), np.sqrt(np.mean(floor**2))
    print(f"held-out azimuth RMS {rms:.4f} deg, noise floor {rms_floor:.4f} deg")
    assert rms < 1.25 * rms_floor, (rms, rms_floor)
    assert np.all(np.abs(zen[~flag] - np.degrees(inside.theta)) < 6 * np.degrees(0.002 / 9.8))


def test_room_temperature_calibration_misses_at_85_and_flags_it(thermal, tmp_path):
    _, _, fit_csv, _, held_csv, _, _ = thermal
    room_csv = tmp_path / "room.csv"
    lines = fit_csv.read_text().splitlines()
    # The first plateau alone (25 deg C): a room-temperature model, valid near 25 deg C.
    room_csv.write_text("\n".join(lines[: 1 + 36 * 4]) + "\n")
    room = tmp_path / "room.json"
    p = magbench("fit", room_csv, "--field-nt", 50000, "--dip-deg", 65, "--out", room)
    assert p.returncode == 0, p.stderr
    assert "temperature model: room-temperature (degree 0)" in p.stdout
    out = tmp_path / "c.csv"
    p = magbench("correct", room, held_csv, "--out", out)
    assert p.returncode == 0, p.stderr
    assert "144 of 144 readings lie outside" in p.stderr
    assert all(r["out_of_range"] == "1" for r in rows(out))


def test_given_degrees_and_reference_temperature(thermal, tmp_path):
    _, _, fit_csv, _, _, _, _ = thermal
    out = tmp_path / "r.json"
    p = magbench(
        "fit",
        fit_csv,
        "--field-nt",
        50000,
        "--dip-deg",
        65,
        "--degrees",
        "offset=2,sensitivity=1,misalignment=1",
        "--t-ref-c",
        60,
        "--out",
        out,
    )
    assert p.returncode == 0, p.stderr
    assert "offset 2, sensitivity 1, misalignment 1 (given); T_ref 60 deg C" in p.stdout
    doc = json.loads(out.read_text())
    assert doc["temperature"]["t_ref_c"] == pytest.approx(60.0)


def test_degrees_the_plateaus_cannot_support_are_refused(thermal, tmp_path):
    _, _, fit_csv, _, _, _, _ = thermal
    lines = fit_csv.read_text().splitlines()
    two = tmp_path / "two.csv"  # plateaus 25 and 60 deg C: at most degree 1
    two.write_text("\n".join(lines[: 1 + 2 * 36 * 4]) + "\n")
    out = tmp_path / "r.json"
    args = ("--field-nt", 50000, "--dip-deg", 65, "--out", out)
    p = magbench("fit", two, "--degrees", "2,1,1", *args)
    one_error_line(p, "two.csv: 2 temperature plateaus", "offset (degree 2)")
    for bad in ("cubic", "offset=1,offset=2", "heat=1"):
        p = magbench("fit", two, "--degrees", bad, *args)
        one_error_line(p, "--degrees:", repr(bad))
    one_error_line(magbench("fit", two, "--degrees", "5,0,0", *args), "--degrees:", "0..4")
    p = magbench("fit", two, "--t-ref-c", 999, *args)
    one_error_line(p, "--t-ref-c")
    assert not out.exists()


def test_a_v1_result_applies_to_readings_without_temperature(tmp_path):
    rng = np.random.default_rng(10)  # the probe tests/data/result_v1.json was fitted to
    truth = random_truth(rng)
    probe = SyntheticProbe(truth, Noise(10.0, 0.002), rng=rng, reference=TRUE, alpha0_deg=2.0)
    r = probe.readings(heldout_36(), 2)
    bare = Readings(r.alpha, r.theta, r.phi, r.mag, r.acc)
    held = tmp_path / "held.csv"
    held.write_text(format_readings_csv(bare))
    out = tmp_path / "c.csv"
    p = magbench("correct", DATA / "result_v1.json", held, "--out", out)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    assert "no temperature range" in p.stdout
    got = rows(out)
    assert all(x["out_of_range"] == "0" and x["temp_c"] == "" for x in got)
    old = CalibrationResult.from_json((DATA / "result_v1.json").read_text())
    az = np.array([float(x["azimuth_deg"]) for x in got])
    err = wrapped_deg(az - np.degrees(r.alpha) - np.degrees(old.alpha0))
    assert np.sqrt(np.mean(err**2)) < 0.1


def test_thermal_result_needs_temperatures(thermal, tmp_path):
    _, _, _, held, _, result, _ = thermal
    bare = tmp_path / "bare.csv"
    bare.write_text(
        format_readings_csv(Readings(held.alpha, held.theta, held.phi, held.mag, held.acc))
    )
    out = tmp_path / "c.csv"
    p = magbench("correct", result, bare, "--out", out)
    one_error_line(p, "bare.csv", "temp_c")
    assert not out.exists()


def test_never_writes_over_its_inputs(thermal, tmp_path):
    _, _, _, _, held_csv, result, _ = thermal
    before = held_csv.read_bytes(), result.read_bytes()
    link = tmp_path / "alias.csv"
    link.symlink_to(held_csv)
    hard = held_csv.parent / "hard.json"
    if not hard.exists():
        hard.hardlink_to(result)
    for target, what in (
        (held_csv, "the readings being corrected"),
        (result, "the calibration being applied"),
        (link, "the readings being corrected"),
        (hard, "the calibration being applied"),
    ):
        p = magbench("correct", result, held_csv, "--out", target)
        one_error_line(p, f"is {what}; refusing to write over it")
    assert (held_csv.read_bytes(), result.read_bytes()) == before


def test_bad_input_is_one_line_naming_file_line_column(thermal, tmp_path):
    _, _, _, _, held_csv, result, _ = thermal
    text = held_csv.read_text().splitlines()
    fields = text[2].split(",")
    fields[4] = "x1"  # my
    text[2] = ",".join(fields)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(text) + "\n")
    out = tmp_path / "c.csv"
    one_error_line(magbench("correct", result, bad, "--out", out), "bad.csv: line 3, column my")
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    one_error_line(magbench("correct", broken, held_csv, "--out", out), "broken.json")
    one_error_line(magbench("correct", tmp_path / "nope.json", held_csv, "--out", out), "nope.json")
    assert not out.exists()


def test_python_api_gives_what_the_command_wrote(thermal, tmp_path):
    from app.fitting import correct_file, range_warning

    _, _, _, held, held_csv, result, _ = thermal
    out = tmp_path / "api.csv"
    c = correct_file(result, held_csv, out=out)
    p = magbench("correct", result, held_csv, "--out", tmp_path / "cli.csv")
    assert p.returncode == 0
    assert out.read_text() == (tmp_path / "cli.csv").read_text()
    assert c.n_out_of_range == len(held) // 2
    assert f"magbench: warning: {range_warning(c, str(held_csv))}" == p.stderr.strip()
