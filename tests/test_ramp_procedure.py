"""[ramp] in a procedure file (issue 13): what it parses to, what it refuses (one line naming
the file, the line and the key; exit code 2 through the CLI), its estimated duration, the
schedule the engine follows and the simulated world's speed while ramping."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from procedures.bench import Kinematics
from procedures.errors import ProceduresInputError
from procedures.estimate import estimate_s, soak_s
from procedures.procedure import RAMP_KEY, RampSpec, load_procedure, parse_procedure
from procedures.ramp_schedule import REACHED_C, RampSchedule
from procedures.simbench import MAX_FRAMES_PER_WALL_S, ramp_time_scale

ROOT = Path(__file__).resolve().parents[1]

BASE = """[procedure]
name = "r"

[acquisition]
rate_hz = 10
readings = 10

[[attitudes]]
key = "A"
alpha = 0
theta = 45
phi = 0
reversal = ["azimuth", "zenith"]

[[attitudes]]
key = "B"
alpha = 60
theta = 90
phi = 120

[[attitudes]]
key = "V"
alpha = 135
theta = 50
phi = 200
role = "verify"
"""
RAMP = """
[ramp]
from_c = 25
to_c = 150
rate_c_per_min = 2
hold_min = 20
down_to_c = 60
attitudes = ["A", "B"]
readings = 8
"""
VERIFY_90 = """
[[plateau]]
key = "T90"
setpoint_c = 90
role = "verify"
attitudes = ["B", "V"]
"""


def parse(text: str):
    return parse_procedure(text, "p.toml")


def refused(text: str) -> str:
    with pytest.raises(ProceduresInputError) as exc:
        parse(text)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def line_of(text: str, needle: str, after: str = "[ramp]") -> int:
    """The line of the first `needle` after the line holding `after`."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if after in line)
    return next(i for i, line in enumerate(lines[start:], start + 1) if needle in line)


def test_a_ramp_parses_to_its_spec_and_is_the_first_plateau_of_the_plan():
    p = parse(BASE + RAMP + VERIFY_90)
    assert p.ramp == RampSpec(25.0, 150.0, 2.0, 20.0, 60.0,
                              ("A", "A~az", "A~zen", "A~az~zen", "B"), 8)
    ramp, t90 = p.plateaus
    assert (ramp.key, ramp.setpoint_c, ramp.role, ramp.ramp) == (RAMP_KEY, 25.0, "fit", p.ramp)
    assert t90.ramp is None and t90.role == "verify"
    keys = [i.key for i in p.plan_items()]
    # the ramp's entries first, all fitted; the held-out plateau after it
    assert keys == ["ramp.A", "ramp.A~az", "ramp.A~zen", "ramp.A~az~zen", "ramp.B",
                    "T90.B", "T90.V"]
    assert [i.role for i in p.plan_items()] == ["fit"] * 5 + ["verify"] * 2


def test_a_ramp_alone_is_a_thermal_procedure_and_defaults_its_hold_and_readings():
    p = parse(BASE + "[ramp]\nfrom_c = 30\nto_c = 20\nrate_c_per_min = 1\n")
    assert p.ramp is not None and (p.ramp.hold_min, p.ramp.readings, p.ramp.down_to_c) == (
        0.0, 10, None)
    assert p.ramp.attitudes == ("A", "A~az", "A~zen", "A~az~zen", "B")  # "all" fit ones
    assert [q.key for q in p.plateaus] == [RAMP_KEY]


@pytest.mark.parametrize("edit, key, expected", [
    ("rate_c_per_min = 2", "rate_c_per_min = 12", "ramp.rate_c_per_min: expected a ramp in "
     "deg C per minute from 0 to 10, got 12"),
    ("rate_c_per_min = 2", "rate_c_per_min = 0", "ramp.rate_c_per_min: expected a positive"),
    ("hold_min = 20", "hold_min = -1", "ramp.hold_min: expected a hold in minutes from 0 to "
     "720, got -1"),
    ("hold_min = 20", "hold_min = 1e6", "ramp.hold_min: expected a hold in minutes"),
    ("to_c = 150", "to_c = 25", "ramp.to_c: 25 deg C is from_c (25 deg C): a ramp must "
     "change the temperature"),
    ("to_c = 150", "to_c = 400", "ramp.to_c: expected a temperature"),
    ("down_to_c = 60", "down_to_c = 170", "ramp.down_to_c: 170 deg C is not back from to_c"),
    ("readings = 8", "readings = 0", "ramp.readings:"),
    ("readings = 8", "readings = 200000", "ramp.readings:"),
    ('attitudes = ["A", "B"]', 'attitudes = ["A", "V"]', "ramp.attitudes: held-out attitude "
     "V in the ramp's set"),
    ('attitudes = ["A", "B"]', 'attitudes = ["A", "Q"]', "ramp.attitudes[1]: 'Q' is not an "
     "attitude or grid key"),
    ('attitudes = ["A", "B"]', 'attitudes = "few"', "ramp.attitudes: 'few' is not \"all\" or "
     "a subset name"),
    ("readings = 8", "reading = 8", "ramp.reading: unknown key (expected one of: attitudes, "
     "down_to_c, from_c, hold_min, holdout_c, rate_c_per_min, readings, to_c)"),
    ("readings = 8", "readings = 8\nholdout_c = 90", "ramp.holdout_c: expected [low, high] in "
     "deg C (a temperature from"),
    ("readings = 8", "readings = 8\nholdout_c = [90, 95, 100]", "ramp.holdout_c: expected "
     "[low, high]"),
    ("readings = 8", 'readings = 8\nholdout_c = ["80", 100]', "ramp.holdout_c: expected "
     "[low, high]"),
    ("readings = 8", "readings = 8\nholdout_c = [true, 100]", "ramp.holdout_c: expected "
     "[low, high]"),
    ("readings = 8", "readings = 8\nholdout_c = [100, 80]", "ramp.holdout_c: expected "
     "[low, high] in deg C with high at least 5 deg C above low, got [100, 80]"),
    ("readings = 8", "readings = 8\nholdout_c = [90, 92]", "with high at least 5 deg C"),
    ("readings = 8", "readings = 8\nholdout_c = [140, 148]", "ramp.holdout_c: 140-148 deg C "
     "is not inside the ramp's 25-150 deg C with 5 deg C either side"),
    ("readings = 8", "readings = 8\nholdout_c = [20, 40]", "ramp.holdout_c: 20-40 deg C is "
     "not inside"),
])
def test_a_bad_ramp_value_is_one_line_naming_the_file_line_and_key(edit, key, expected):
    text = BASE + RAMP.replace(edit, key)
    msg = refused(text)
    needle = key.splitlines()[-1].split(" =")[0]
    assert msg.startswith(f"p.toml:{line_of(text, needle)}: "), msg
    assert expected in msg, msg


def test_a_held_out_band_parses_and_is_said_in_the_ramps_line():
    p = parse(BASE + RAMP + "holdout_c = [80, 100.5]\n")
    assert p.ramp is not None and p.ramp.holdout_c == (80.0, 100.5)
    assert p.ramp.describe().endswith(", 80-100.5 deg C held out")
    assert parse(BASE + RAMP).ramp.holdout_c is None  # type: ignore[union-attr]


def test_a_ramp_with_a_stop_rule_or_a_plateau_named_ramp_is_refused():
    stop = "\n[stop]\ntarget_u_az_deg = 0.05\n"
    assert "stop: a stop rule works at room temperature only; remove [stop] or [ramp]" in \
        refused(BASE + RAMP + stop)
    named = VERIFY_90.replace('key = "T90"', 'key = "ramp"')
    assert "plateau[0].key: plateau key 'ramp' is the [ramp]'s" in refused(BASE + RAMP + named)


def test_degrees_the_ramp_span_cannot_support_are_refused():
    # 25..150 deg C is 5 groups of 25 deg C: degree 4 fits, degree 4 on a 20 deg C span not
    assert parse(BASE + RAMP + '[model]\ndegrees = "4,4,4"\n').ramp is not None
    narrow = RAMP.replace("to_c = 150", "to_c = 45").replace("down_to_c = 60", "down_to_c = 30")
    msg = refused(BASE + narrow + '[model]\ndegrees = "2,1,1"\n')
    assert "model.degrees: offset degree 2 and sensitivity degree 1 and misalignment degree 1 " \
        "need fitted readings at 3 or more distinct temperatures; this procedure fits at 1 " \
        "(ramp 25..45 deg C: 1 groups of 25 deg C)" in msg, msg
    # a fit plateau outside the span adds a temperature
    fit_100 = '\n[[plateau]]\nkey = "T100"\nsetpoint_c = 100\nattitudes = ["A"]\n'
    assert parse(BASE + narrow + fit_100 + '[model]\ndegrees = "1,1,1"\n').ramp is not None


def test_a_refusal_through_the_cli_is_one_line_and_exit_code_2(tmp_path):
    path = tmp_path / "bad.toml"
    text = BASE + RAMP.replace("rate_c_per_min = 2", "rate_c_per_min = 20")
    path.write_text(text)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-m", "app.cli", "procedures", str(path)],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out
    assert out.stderr.strip().splitlines() == [
        f"magbench: error: {path}:{line_of(text, 'rate_c_per_min')}: ramp.rate_c_per_min: "
        "expected a ramp in deg C per minute from 0 to 10, got 20"]


def test_magbench_procedures_shows_the_ramp_and_its_duration_beside_thermal_4():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-m", "app.cli", "procedures", "thermal-4",
                          "thermal-ramp"], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out
    rows = {ln.split()[0]: ln.split() for ln in out.stdout.splitlines()[2:4]}

    def hours(hms: str) -> float:
        h, m, s = (int(x) for x in hms.split(":"))
        return h + m / 60 + s / 3600

    assert rows["thermal-ramp"][5] == "ramp+0"  # nothing soaked but the ramp's start
    # issue 13's target: at most half the plateau-and-soak procedure's bench hours
    # (the schedule alone is 25 + 40 + 25 min)
    assert 1.25 < hours(rows["thermal-ramp"][3]) <= 0.5 * hours(rows["thermal-4"][3])
    assert ("thermal-ramp: ramp 25 -> 150 deg C at 5 deg C/min, hold 40 min, down to 25 deg C, "
            "12 attitudes x 10 readings per visit, 90-110 deg C held out") in out.stdout


def test_the_estimate_is_the_soak_the_schedule_and_the_held_out_plateau():
    kin = Kinematics()
    p = parse(BASE + RAMP + VERIFY_90)
    alone = parse(BASE + RAMP)
    total, _ = estimate_s(p, kin)
    ramp_only, moves = estimate_s(alone, kin)
    assert moves == 0.0  # the tour runs during the schedule, not after it
    # soak at from_c (from the room, 25 deg C: the window), then up 62.5 min, hold 20, down
    # 45 (125 deg C and 90 deg C at 2 deg C/min)
    window = p.plateaus[0].soak.window_s
    assert ramp_only == pytest.approx(window + (62.5 + 20 + 45) * 60, rel=1e-9)
    # the held-out plateau is soaked from where the ramp left the chamber (60 deg C), its
    # two attitudes run after it
    soak90 = soak_s(60.0, p.plateaus[1].soak, 90.0)
    assert total - ramp_only == pytest.approx(soak90, abs=60.0)
    assert total - ramp_only > soak90


def test_the_builtin_thermal_ramp_is_what_the_issue_describes():
    p = load_procedure("thermal-ramp")
    assert p.ramp is not None
    assert (p.ramp.from_c, p.ramp.to_c, p.ramp.down_to_c, p.ramp.rate_c_per_min) == (
        25.0, 150.0, 25.0, 5.0)
    assert len(p.ramp.attitudes) == 12 and p.acquisition.rate_hz == 10
    assert p.ramp.readings == 10
    # held out: a band of the ramp, passed on the way up and on the way down (its slope
    # and so the channel's lag reversed), not a soaked plateau
    assert p.ramp.holdout_c == (90.0, 110.0)
    assert [q.key for q in p.plateaus] == [RAMP_KEY]


# -- the schedule ------------------------------------------------------------------------
SPEC = RampSpec(25.0, 150.0, 2.0, 20.0, 60.0, ("A",), 10)


def test_the_schedule_holds_after_the_working_setpoint_reaches_to_c_then_goes_down():
    s = RampSchedule(SPEC)
    assert s.advance(100.0, 0.0) == [] and s.target_c == 150.0
    assert s.advance(150.0 - 2 * REACHED_C, 3000.0) == []  # not there yet
    assert s.advance(150.0, 3750.0) == ["hold"] and s.target_c == 150.0
    assert s.advance(150.0, 3750.0 + 20 * 60 - 1) == []
    assert s.advance(150.0, 3750.0 + 20 * 60) == ["down"] and s.target_c == 60.0
    assert s.advance(None, 9000.0) == []  # the chamber not heard: no change
    assert s.advance(60.0, 9000.0) == ["done"] and s.done


def test_no_hold_and_no_down_ends_when_to_c_is_reached():
    s = RampSchedule(RampSpec(25.0, 40.0, 5.0, 0.0, None, ("A",), 10))
    assert s.advance(40.0, 180.0) == ["hold", "done"]


def test_a_chamber_that_does_not_follow_its_ramp_is_overdue():
    s = RampSchedule(SPEC)
    s.advance(30.0, 0.0)
    planned = 125 / 2 * 60
    assert not s.overdue(2 * planned)
    assert s.overdue(2 * planned + 601)


@settings(max_examples=60, deadline=None)
@given(frm=st.floats(-40, 200), span=st.floats(1, 100), up=st.booleans(),
       rate=st.floats(0.1, 10), hold=st.floats(0, 60), back=st.floats(0.6, 1.0))
def test_a_chamber_following_the_ramp_ends_the_schedule_in_its_planned_time(
        frm, span, up, rate, hold, back):
    to = frm + span if up else frm - span
    down = to - (to - frm) * back
    spec = RampSpec(frm, to, rate, hold, down, ("A",), 10)
    s = RampSchedule(spec)
    t, wsp, step = 0.0, frm, 5.0
    while not s.done and t < 10 * spec.schedule_s() + 100:
        s.advance(wsp, t)
        assert not s.overdue(t)
        goal = s.target_c
        wsp += max(-rate * step / 60, min(rate * step / 60, goal - wsp))
        t += step
    assert s.done
    # each of the two ramped stages may end REACHED_C early, and without a hold the way
    # down then starts REACHED_C short of to_c
    assert t == pytest.approx(spec.schedule_s(), abs=3 * step + 4 * REACHED_C / rate * 60)


@pytest.mark.parametrize("scale, rate_hz, expected", [
    (100.0, 10.0, MAX_FRAMES_PER_WALL_S / 10), (100.0, 2.0, 60.0), (5.0, 10.0, 5.0),
    (100.0, 1000.0, 1.0)])
def test_a_simulated_ramp_runs_no_faster_than_the_probe_line_carries(scale, rate_hz,
                                                                     expected):
    assert ramp_time_scale(scale, rate_hz) == pytest.approx(expected)
    assert rate_hz * ramp_time_scale(scale, rate_hz) <= max(MAX_FRAMES_PER_WALL_S, rate_hz)


def test_a_ramp_outside_the_probes_rated_range_is_refused_before_anything_moves(tmp_path):
    from procedures.bench import sim_bench
    from procedures.preflight import plateau_check

    bench = sim_bench(thermal=True)  # probe rated -20..175, chamber -40..180 deg C
    ok = plateau_check(bench, parse(BASE + RAMP).plateaus)
    assert ok.ok, ok
    hot = parse(BASE + RAMP.replace("to_c = 150", "to_c = 178")).plateaus
    check = plateau_check(bench, hot)
    assert not check.ok and "ramp 178 deg C outside the probe's rated range -20 to 175" in \
        check.detail, check
    # through the CLI: one line, exit 2, before a simulator starts
    path = tmp_path / "hot.toml"
    path.write_text(BASE + RAMP.replace("to_c = 150", "to_c = 178"))
    out = subprocess.run([sys.executable, "-m", "app.cli", "run", "--sim", "--procedure",
                          str(path), "--unit", "SN-HOT", "--db", str(tmp_path / "s.sqlite")],
                         cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("magbench: error: pre-flight: "), lines
    assert "ramp 178 deg C outside the probe's rated range" in lines[0]
    assert not (tmp_path / "s.sqlite").exists()  # refused before the store was opened
