"""The procedure's [model] table: the temperature model's degrees and T_ref, refused at
load (file:line: key: message) when the fit plateaus cannot support the degrees."""

from __future__ import annotations

from pathlib import Path

import pytest

from procedures.errors import ProceduresInputError
from procedures.fit_summary import Check, FitSummary, PlateauVerdict
from procedures.procedure import ModelSpec, parse_procedure

THERMAL_3 = (Path(__file__).parent / "data" / "thermal-3.toml").read_text()
ROOM = """\
[procedure]
name = "room"

[[attitudes]]
alpha = 0
theta = 45
phi = 0
reversal = ["azimuth", "zenith"]
"""


def _with_model(text: str, body: str) -> tuple[str, int]:
    full = text + "\n[model]\n" + body
    first = full.splitlines().index(body.splitlines()[0]) + 1
    return full, first


def test_without_model_the_degrees_are_automatic_at_25_deg_c():
    # and a plateau procedure ignores the channel lag (lag_s 0: soaked, it does not see it)
    assert parse_procedure(THERMAL_3, "t.toml").model == ModelSpec("auto", 25.0, 0.0)


@pytest.mark.parametrize("text, want", [
    ('degrees = "auto"\n', "auto"),
    ('degrees = "2,1,1"\n', "2,1,1"),
    ('degrees = "offset=2,sensitivity=1,misalignment=1"\n',
     "offset=2,sensitivity=1,misalignment=1"),
])
def test_degrees_three_fit_plateaus_support(text, want):
    full, _ = _with_model(THERMAL_3, text + "t_ref_c = 30\n")
    m = parse_procedure(full, "t.toml").model
    assert m == ModelSpec(want, 30.0, 0.0)


@pytest.mark.parametrize("body, says", [
    ('degrees = "3,0,0"\n', "offset degree 3 needs fitted readings at 4 or more distinct "
                            "temperatures; this procedure fits at 3 (25.0, 70.0, 120.0 deg C)"),
    ('degrees = "quadratic"\n', "expected 'auto', three integers"),
    ('degrees = "offset=5"\n', "offset must be an integer 0..4"),
    ('degrees = 2\n', "expected a non-empty string"),
    ('t_ref_c = 900\n', "t_ref_c: expected"),
    ('order = 2\n', "unknown key"),
])
def test_a_bad_model_is_one_line_naming_the_key(body, says):
    full, line = _with_model(THERMAL_3, body)
    with pytest.raises(ProceduresInputError) as info:
        parse_procedure(full, "t.toml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"t.toml:{line}: model.")
    assert says in msg


def test_the_held_out_plateau_does_not_count_for_the_degrees():
    # 25 and 120 fitted, 70 and 95 held out: two fit temperatures, a linear model at most
    text = THERMAL_3.replace('key = "T070"\nsetpoint_c = 70\n',
                             'key = "T070"\nsetpoint_c = 70\nrole = "verify"\n')
    full, line = _with_model(text, 'degrees = "offset=2"\n')
    with pytest.raises(ProceduresInputError, match=r"fits at 2 \(25.0, 120.0 deg C\)"):
        parse_procedure(full, "t.toml")
    ok, _ = _with_model(text, 'degrees = "1,1,1"\n')
    assert parse_procedure(ok, "t.toml").model.degrees == "1,1,1"


def test_a_room_temperature_procedure_fits_degree_zero_only():
    full, _ = _with_model(ROOM, 'degrees = "0,1,0"\n')
    with pytest.raises(ProceduresInputError, match="room temperature, no \\[\\[plateau\\]\\]"):
        parse_procedure(full, "r.toml")
    assert parse_procedure(_with_model(ROOM, 'degrees = "0,0,0"\n')[0], "r.toml").model.degrees \
        == "0,0,0"


def test_summary_lines_end_with_one_line_per_plateau():
    ok = Check(0.0123, 0.3, "deg", True)
    bad = Check(103.7, 40.0, "nT", False)
    d = FitSummary.from_dict({"passed": False, "checks": {"azimuth": ok.to_dict()}}).to_dict()
    d["plateaus"] = [
        PlateauVerdict(25.0, 24.13, "fit", 2, True, None, {"azimuth": ok}).to_dict(),
        PlateauVerdict(50.0, 49.2, "verify", 1, False, "total field at attitude 17: ...",
                       {"azimuth": ok, "total_field": bad}).to_dict(),
        PlateauVerdict(70.0, 69.0, "fit", 0, None, None, {}).to_dict(),
    ]
    s = FitSummary.from_dict(d)
    assert FitSummary.from_dict(s.to_dict()) == s
    tail = s.lines()[-3:]
    assert tail[0] == ("plateau 25 deg C (fit, probe 24.1 deg C, 2 held-out attitudes): PASS, "
                       "azimuth max |error| 0.0123 deg")
    assert tail[1].startswith("plateau 50 deg C (verify, probe 49.2 deg C, 1 held-out "
                              "attitude): FAIL")
    assert tail[1].endswith("; FAIL because total field at attitude 17: ...")
    assert tail[2] == "plateau 70 deg C (fit, probe 69.0 deg C, 0 held-out attitudes): " \
                      "NOT VERIFIED"
