"""Every number is range-checked where it enters (issue 9, section 3, first bullet).

Each case names the file/line/column or option and the expected range in one line, exit 2.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from calibration.designs import standard_36
from calibration.errors import CalibrationInputError
from calibration.limits import DIP_DEG, RAW_READING, TOTAL_FIELD_NT
from calibration.readings import Readings
from calibration.readings_csv import format_readings_csv, parse_readings_csv
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_truth

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def readings_csv(tmp_path_factory):
    d = tmp_path_factory.mktemp("ranges")
    rng = np.random.default_rng(3)
    probe = SyntheticProbe(random_truth(rng), Noise(10.0, 0.002), rng=rng,
                           reference=FieldReference(50_000.0, 65.0), alpha0_deg=3.0)
    path = d / "readings.csv"
    path.write_text(format_readings_csv(probe.readings(standard_36(), 2)))
    return path


def fit_args(path, out, **opts):
    args = [str(path), "--field-nt", "50000", "--dip-deg", "65", "--out", str(out)]
    for k, v in opts.items():
        args.append(f"--{k.replace('_', '-')}={v}")  # "=": "-inf" is not an option
    return args


def one_line_error(capsys, code):
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("magbench: error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("opt", ["alpha0_deg", "field_nt", "dip_deg", "gravity"])
@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "1e308", "-1e308"])
def test_fit_option_out_of_range_is_refused_naming_the_option(readings_csv, tmp_path, capsys,
                                                              opt, value):
    out = tmp_path / "r.json"
    code = main(["fit", *fit_args(readings_csv, out, **{opt: value})])
    line = one_line_error(capsys, code)
    assert f"--{opt.replace('_', '-')}" in line and "expected" in line and " to " in line
    assert not out.exists()


def test_alpha0_1e308_exits_2_in_a_subprocess(readings_csv, tmp_path):
    # Before: exit 0 with a wrong fit (the start value was meaningless).
    out = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "app.cli", "fit",
                        *fit_args(readings_csv, out, alpha0_deg="1e308")],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr.count("\n") == 1 and "--alpha0-deg" in p.stderr
    assert not out.exists()


def test_fit_dip_90_is_refused_with_the_range(readings_csv, tmp_path, capsys):
    code = main(["fit", *fit_args(readings_csv, tmp_path / "r.json", dip_deg=90)])
    line = one_line_error(capsys, code)
    assert "--dip-deg" in line and DIP_DEG.text() in line


def _csv(rows, header="alpha_deg,theta_deg,phi_deg,mx,my,mz"):
    return header + "\n" + "\n".join(rows) + "\n"


GOOD = "0,90,0,20000,0,45000"


@pytest.mark.parametrize(("column", "row"), [
    ("alpha_deg", "1e308,90,0,20000,0,45000"),
    ("alpha_deg", "720.5,90,0,20000,0,45000"),
    ("phi_deg", "0,90,-1e308,20000,0,45000"),
    ("phi_deg", "0,90,400,20000,0,45000"),
    ("mx", "0,90,0,1e308,0,45000"),
    ("my", "0,90,0,20000,-1e200,45000"),
    ("mz", "0,90,0,20000,0,3e7"),
])
def test_csv_column_out_of_range_names_file_line_column_and_range(column, row):
    with pytest.raises(CalibrationInputError) as info:
        parse_readings_csv(_csv([GOOD, row]), source="r.csv")
    msg = str(info.value)
    assert msg.startswith(f"r.csv: line 3, column {column}: ") and "\n" not in msg
    assert " to " in msg


def test_csv_temperature_and_accelerometer_are_range_checked():
    header = "alpha_deg,theta_deg,phi_deg,mx,my,mz,ax,ay,az,temp_c"
    with pytest.raises(CalibrationInputError, match=r"line 2, column temp_c: .*-60 to 250"):
        parse_readings_csv(_csv(["0,90,0,1,2,3,0,0,9.8,1000"], header), source="r.csv")
    with pytest.raises(CalibrationInputError, match=r"line 2, column az: "):
        parse_readings_csv(_csv(["0,90,0,1,2,3,0,0,1e9,25"], header), source="r.csv")


def test_csv_values_at_the_edges_of_their_ranges_are_accepted():
    hi = f"{RAW_READING.hi:g}"
    r = parse_readings_csv(_csv([f"-360,180,360,{hi},-{hi},0", "360,0,-360,1,2,3"]))
    assert len(r) == 2


def test_one_huge_row_in_a_real_file_is_refused_not_fitted(readings_csv, tmp_path, capsys):
    # Before: a row with 1e308 was fitted silently (exit 0); 1e200 crashed the fitter.
    lines = readings_csv.read_text().splitlines()
    for bad in ("1e308", "1e200"):
        fields = lines[5].split(",")
        fields[3] = bad
        path = tmp_path / f"huge-{bad}.csv"
        path.write_text("\n".join([*lines[:5], ",".join(fields), *lines[6:]]) + "\n")
        code = main(["fit", *fit_args(path, tmp_path / "r.json")])
        line = one_line_error(capsys, code)
        assert f"{path}: line 6, column mx:" in line


def test_field_reference_refuses_values_outside_the_physical_range():
    for t, d in ((1e308, 65.0), (TOTAL_FIELD_NT.hi * 2, 65.0), (50_000.0, 90.0),
                 (50_000.0, 89.0), (50_000.0, float("nan"))):
        with pytest.raises(CalibrationInputError):
            FieldReference(t, d)


def test_a_bare_carriage_return_or_open_quote_is_one_line_not_a_csv_error():
    # Found by tests/test_fuzz_parsers.py; before: _csv.Error (a traceback).
    with pytest.raises(CalibrationInputError) as info:
        parse_readings_csv("alpha_deg,theta_deg,phi_deg,mx,my,mz\n,,,,\r,\n", source="r.csv")
    assert str(info.value) == "r.csv: no readings after the header (line 1)"  # blank lines
    # A quote left open at the end reads to the end of the file, as a spreadsheet does.
    r = parse_readings_csv('alpha_deg,theta_deg,phi_deg,mx,my,mz\n0,90,0,1,2,"3\n')
    assert r.mag[0, 2] == 3.0


def test_readings_built_in_code_are_range_checked_too():
    # The API path (scripts, the store's analysis) meets the same ranges as the CSV; before:
    # 1e200 reached the fitter and crashed it with LinAlgError.
    with pytest.raises(CalibrationInputError, match=r"readings: mag has values outside"):
        Readings.from_degrees([0], [90], [0], [[1e200, 0, 0]])
    with pytest.raises(CalibrationInputError, match=r"readings: alpha has values outside"):
        Readings.from_degrees([1e6], [90], [0], [[1, 0, 0]])
    with pytest.raises(CalibrationInputError, match=r"readings: theta has values outside"):
        Readings.from_degrees([0], [-5], [0], [[1, 0, 0]])
    with pytest.raises(CalibrationInputError, match=r"readings: acc has values outside"):
        Readings.from_degrees([0], [90], [0], [[1, 0, 0]], acc=[[0, 0, 1e9]])
