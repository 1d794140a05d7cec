"""Fuzzing the parsers a person feeds (issue 9, section 3, "Fuzz the parsers").

Each either succeeds or raises its package's one-line input error (exit 2 for the CLI):
never another exception, never a hang (hypothesis deadline), never a silent change of
meaning (what is written and read back is the same).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from app.cli import main
from calibration.designs import standard_36
from calibration.errors import CalibrationInputError
from calibration.limits import RAW_READING, TEMPERATURE_C
from calibration.readings import Readings
from calibration.readings_csv import REQUIRED, format_readings_csv, parse_readings_csv
from calibration.reference import FieldReference
from calibration.synthetic import Noise, SyntheticProbe, random_truth
from procedures.bench import SIM_BENCH_TOML, parse_bench
from procedures.errors import ProceduresInputError
from procedures.procedure import BUILTIN_DIR, parse_procedure

FUZZ = settings(max_examples=150, deadline=5000,
                suppress_health_check=[HealthCheck.function_scoped_fixture])

HOSTILE = st.sampled_from([
    "", " ", "nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e400", "1e-400", "0x10",
    "1_000", "١٢", "1e", "--", "\x00", "\u2028", '"', "'", "\\", "\r", "\n", "#", ",",
    "9" * 400, "-0", "+5", "1,5", "  7  ", "\ufeff1",
])
CELL = st.one_of(HOSTILE, st.floats().map(repr), st.integers(-10**30, 10**30).map(str),
                 st.text(max_size=6))


def one_line(exc: BaseException) -> str:
    msg = str(exc)
    assert msg and "\n" not in msg and "\r" not in msg, repr(msg)
    return msg


# --- the readings CSV ---------------------------------------------------------------


@FUZZ
@given(st.text(max_size=400))
def test_csv_any_text_parses_or_is_one_line_error(text):
    try:
        r = parse_readings_csv(text, "f.csv")
    except CalibrationInputError as exc:
        assert one_line(exc).startswith("f.csv")
        return
    assert len(r) >= 1 and np.all(np.isfinite(r.mag))


@FUZZ
@given(st.lists(st.lists(CELL, min_size=6, max_size=7), min_size=1, max_size=8),
       st.booleans())
def test_csv_hostile_cells_parse_or_name_line_and_column(rows, quoted):
    def cell(c: str) -> str:
        return '"' + c.replace('"', '""') + '"' if quoted else c
    text = ",".join(REQUIRED) + "\n" + "".join(",".join(map(cell, r)) + "\n" for r in rows)
    try:
        r = parse_readings_csv(text, "f.csv")
    except CalibrationInputError as exc:
        assert one_line(exc).startswith("f.csv: ")
        return
    # Whatever was accepted is inside every column's range.
    assert np.all(np.abs(r.mag) <= RAW_READING.hi)
    assert np.all((0 <= r.theta) & (r.theta <= math.pi))


finite_raw = st.floats(RAW_READING.lo, RAW_READING.hi, allow_nan=False)
angle6 = st.floats(-360, 360).map(lambda x: round(x, 6))


@FUZZ
@given(st.lists(st.tuples(angle6, st.floats(0, 180).map(lambda x: round(x, 6)), angle6,
                          finite_raw, finite_raw, finite_raw,
                          st.floats(TEMPERATURE_C.lo, TEMPERATURE_C.hi)),
                min_size=1, max_size=20),
       st.booleans())
def test_csv_format_then_parse_gives_the_same_readings(rows, with_acc):
    a = np.array(rows)
    acc = a[:, 3:6][:, ::-1].copy() if with_acc else None
    r = Readings.from_degrees(a[:, 0], a[:, 1], a[:, 2], a[:, 3:6], acc=acc, temp_c=a[:, 6])
    back = parse_readings_csv(format_readings_csv(r), "f.csv")
    assert np.array_equal(back.mag, r.mag) and np.array_equal(back.temp_c, r.temp_c)
    assert (back.acc is None) == (acc is None)
    if acc is not None:
        assert np.array_equal(back.acc, r.acc)
    for got, want in ((back.alpha, a[:, 0]), (back.theta, a[:, 1]), (back.phi, a[:, 2])):
        np.testing.assert_allclose(np.degrees(got), want, rtol=0, atol=1e-9)
    assert back.n_attitudes == r.n_attitudes


# --- the TOML loaders ---------------------------------------------------------------

TOML_VALUES = st.sampled_from([
    "nan", "inf", "-inf", "1e308", "-1", "0", "1e-300", "99999999999999999999", "true",
    '""', '" "', '"a\\nb"', '"x,y"', "[]", "[1, 2]", '["a", 1]', "{}", "{start = 0}",
    "2026-12-13", "1979-05-27T07:32:00Z", "'''multi\nline'''", '"\\u0000"', "360.0000001",
    "-0.0", '"standard-36"', "[[1]]", "{ start = 0, stop = 360, step = 1e-9 }",
])


NEW_KEYS = st.sampled_from(["x", "alpha", '"a b"', '"a\\nb"', '"key"'])


def _mutate(text: str, data) -> str:
    lines = text.splitlines()
    for _ in range(data.draw(st.integers(1, 3))):
        keyed = [i for i, line in enumerate(lines)
                 if "=" in line and not line.lstrip().startswith("#")]
        i = data.draw(st.sampled_from(keyed))
        key = lines[i].split("=", 1)[0]
        choice = data.draw(st.integers(0, 3))
        if choice == 0:
            lines[i] = f"{key}= {data.draw(TOML_VALUES)}"
        elif choice == 1:
            lines[i] = data.draw(NEW_KEYS) + " = 1"
        elif choice == 2:
            lines.insert(i, data.draw(st.sampled_from(["[x]", "[[attitudes]]", "[[grids]]",
                                                       "[turntable]", "[probe]"])))
        else:
            del lines[i]
    return "\n".join(lines) + "\n"


PROCEDURES = sorted(BUILTIN_DIR.glob("*.toml"))


@FUZZ
@given(st.sampled_from(PROCEDURES), st.data())
def test_procedure_mutations_load_or_name_file_and_line(path, data):
    text = _mutate(path.read_text(), data)
    try:
        p = parse_procedure(text, "p.toml")
    except ProceduresInputError as exc:
        assert one_line(exc).startswith("p.toml")
        return
    assert 1 <= len(p.attitudes) and len({a.key for a in p.attitudes}) == len(p.attitudes)


@FUZZ
@given(st.text(max_size=300))
def test_procedure_any_text_loads_or_is_one_line(text):
    try:
        parse_procedure(text, "p.toml")
    except ProceduresInputError as exc:
        assert one_line(exc).startswith("p.toml")


BENCH = SIM_BENCH_TOML + '[probe]\nprofile = "probe-ascii"\nport = "/dev/ttyUSB1"\n'


@FUZZ
@given(st.data())
def test_bench_mutations_load_or_name_file_and_line(data):
    try:
        b = parse_bench(_mutate(BENCH, data), "b.toml")
    except ProceduresInputError as exc:
        assert one_line(exc).startswith("b.toml")
        return
    FieldReference(b.field.total_nt, b.field.dip_deg, b.field.gravity_ms2)  # usable


# --- the command line's argument checks (in process, for speed) --------------------


@pytest.fixture(scope="module")
def small_csv(tmp_path_factory) -> Path:
    rng = np.random.default_rng(8)
    probe = SyntheticProbe(random_truth(rng), Noise(10.0, 0.002), rng=rng,
                           reference=FieldReference(50_000.0, 65.0), alpha0_deg=2.0)
    path = tmp_path_factory.mktemp("fuzzcli") / "r.csv"
    path.write_text(format_readings_csv(probe.readings(standard_36(), 1)))
    return path


NUMBER_ARG = st.one_of(HOSTILE, st.floats().map(repr), st.sampled_from(["50000", "65", "0"]))


@settings(max_examples=40, deadline=20000,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.fixed_dictionaries({}, optional={
    "--field-nt": NUMBER_ARG, "--dip-deg": NUMBER_ARG, "--alpha0-deg": NUMBER_ARG,
    "--gravity": NUMBER_ARG,
    "--free": st.one_of(HOSTILE, st.sampled_from(["dip", "none", "dip,alpha0,T", "x,,y"])),
    "--robust": st.sampled_from(["huber", "cauchy", "soft_l1", "nope", ""]),
}))
def test_fit_arguments_succeed_or_exit_2_with_one_line(small_csv, tmp_path, capsys, opts):
    out = tmp_path / "r.json"
    argv = ["fit", str(small_csv), "--out", str(out)]
    opts.setdefault("--field-nt", "50000")
    opts.setdefault("--dip-deg", "65")
    for k, v in opts.items():
        argv.append(f"{k}={v}")
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: usage line and one error line, exit 2
        err = capsys.readouterr().err
        assert exc.code == 2 and "Traceback" not in err
        assert err.strip().splitlines()[-1].startswith("magbench fit: error: ")
        return
    captured = capsys.readouterr()
    if code == 0:
        assert out.exists() and "wrote" in captured.out
        return
    assert code == 2, captured.err
    assert len(captured.err.strip().splitlines()) == 1, captured.err
    assert captured.err.startswith("magbench: error: ")
    assume(True)
