"""Temperature plateaus in procedure files, [chamber] in bench files, and the pre-flight
that refuses a plateau outside the chamber's or the probe's rated range."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration.limits import TEMPERATURE_C
from procedures.bench import parse_bench, sim_bench
from procedures.errors import ProceduresInputError
from procedures.estimate import estimate_s, soaks_s
from procedures.preflight import plateau_check
from procedures.procedure import (
    MAX_PLATEAUS,
    SoakRule,
    builtin_names,
    load_procedure,
    parse_procedure,
)
from procedures.store import SessionStore

ROOT = Path(__file__).resolve().parents[1]
BASE = ('[procedure]\nname = "t"\n[acquisition]\nreadings = 20\n'
        '[[attitudes]]\nkey = "A"\nalpha = 0\ntheta = 45\nphi = 0\nreversal = ["azimuth"]\n'
        '[[attitudes]]\nkey = "B"\nalpha = 60\ntheta = 90\nphi = 120\n'
        '[[grids]]\nkey = "G"\nalpha = [90]\ntheta = [30, 150]\nphi = [0]\n')


def refused(text: str) -> str:
    with pytest.raises(ProceduresInputError) as info:
        parse_procedure(text, "p.toml")
    msg = str(info.value)
    assert msg.startswith("p.toml:") and "\n" not in msg
    return msg


def line_of(text: str, needle: str, nth: int = 1) -> int:
    return [i for i, line in enumerate(text.splitlines(), 1) if needle in line][nth - 1]


def test_a_procedure_without_plateaus_plans_each_attitude_once_as_before():
    for name in builtin_names():
        p = load_procedure(name)
        if p.plateaus:
            continue
        items = p.plan_items()
        assert [i.key for i in items] == [a.key for a in p.attitudes]
        assert all(i.plateau is None and i.role == i.attitude.role for i in items)


def test_plateaus_select_all_a_subset_or_listed_keys_in_procedure_order():
    text = BASE + ('[subsets]\nfew = ["B", "A"]\n'
                   '[[plateau]]\nsetpoint_c = 25\n'
                   '[[plateau]]\nkey = "hot"\nsetpoint_c = 120\nattitudes = "few"\n'
                   '[[plateau]]\nsetpoint_c = 90\nrole = "verify"\nattitudes = ["G", "A~az"]\n')
    p = parse_procedure(text, "p.toml")
    assert [q.key for q in p.plateaus] == ["T1", "hot", "T3"]
    assert p.plateaus[0].attitudes == ("A", "A~az", "B", "G-01", "G-02")
    assert p.plateaus[1].attitudes == ("A", "A~az", "B")  # "A" brings its reversal partner
    assert p.plateaus[2].attitudes == ("A~az", "G-01", "G-02")
    items = p.plan_items()
    assert [i.key for i in items][:2] == ["T1.A", "T1.A~az"]
    assert len({i.key for i in items}) == len(items) == 5 + 3 + 3
    # every attitude at the held-out plateau is a verify attitude
    assert {i.role for i in items if i.plateau is p.plateaus[2]} == {"verify"}


def test_the_soak_rule_is_per_procedure_with_per_plateau_overrides():
    text = BASE + ('[soak]\nband_c = 0.5\nwindow_s = 120\n'
                   '[[plateau]]\nsetpoint_c = 25\n'
                   '[[plateau]]\nsetpoint_c = 150\nsoak = { timeout_s = 9000 }\n')
    a, b = parse_procedure(text, "p.toml").plateaus
    assert a.soak == SoakRule(band_c=0.5, window_s=120, timeout_s=SoakRule().timeout_s)
    assert b.soak == SoakRule(band_c=0.5, window_s=120, timeout_s=9000)


@pytest.mark.parametrize(("extra", "needle", "key", "says"), [
    ('[[plateau]]\nsetpoint_c = 400\n', "setpoint_c", "plateau[0].setpoint_c",
     TEMPERATURE_C.expected()),
    ('[[plateau]]\nsetpoint_c = "hot"\n', "setpoint_c", "plateau[0].setpoint_c",
     TEMPERATURE_C.expected()),
    ('[[plateau]]\nsetpoint_c = 25\nrole = "check"\n', "role", "plateau[0].role",
     "expected one of fit, verify"),
    ('[[plateau]]\nsetpoint_c = 25\ntemp = 3\n', "temp", "plateau[0].temp", "unknown key"),
    ('[[plateau]]\nsetpoint_c = 25\nattitudes = ["Z"]\n', 'attitudes = ["Z"]',
     "plateau[0].attitudes[0]", "'Z' is not an attitude or grid key"),
    ('[[plateau]]\nsetpoint_c = 25\nattitudes = "some"\n', 'attitudes = "some"',
     "plateau[0].attitudes", "not \"all\" or a subset name"),
    ('[[plateau]]\nsetpoint_c = 25\n[[plateau]]\nsetpoint_c = 25.2\n', "25.2",
     "plateau[1].setpoint_c", "each plateau once"),
    ('[[plateau]]\nsetpoint_c = 25\nrole = "verify"\n', "[[plateau]]", "plateau[0]",
     "at least one must be fitted"),
    ('[soak]\nwindow_s = 600\ntimeout_s = 60\n[[plateau]]\nsetpoint_c = 25\n', "timeout_s",
     "soak.timeout_s", "shorter than its window"),
    ('[soak]\nband_c = 0\n[[plateau]]\nsetpoint_c = 25\n', "band_c", "soak.band_c",
     "positive"),
    ('[[plateau]]\nsetpoint_c = 25\nsoak = { max_slope_c_per_min = 1e9 }\n', "soak =",
     "plateau[0].soak.max_slope_c_per_min", "a slope in deg C per minute"),
    ('[soak]\nband_c = 1\n', "[soak]", "soak", "without [[plateau]]"),
])
def test_a_bad_plateau_is_one_line_naming_file_line_and_key(extra, needle, key, says):
    text = BASE + extra
    msg = refused(text)
    assert msg.startswith(f"p.toml:{line_of(text, needle)}: {key}: "), msg
    assert says in msg


def test_the_number_of_plateaus_is_bounded():
    text = BASE + "".join(f"[[plateau]]\nsetpoint_c = {i}\n" for i in range(MAX_PLATEAUS + 1))
    msg = refused(text)
    assert msg.startswith(f"p.toml:{line_of(text, '[[plateau]]', MAX_PLATEAUS + 1)}: "
                          f"plateau[{MAX_PLATEAUS}]: ")
    assert f"1 to {MAX_PLATEAUS}" in msg


@settings(max_examples=40, deadline=None)
@given(st.lists(st.sampled_from(["all", "A", "B", "G", "A~az"]), min_size=1, max_size=6),
       st.lists(st.integers(-40, 200), min_size=1, max_size=5, unique=True))
def test_every_attitude_of_every_plateau_is_planned_exactly_once(selections, temps):
    temps = [t for i, t in enumerate(temps) if all(abs(t - u) >= 1 for u in temps[:i])]
    rows = ""
    for i, t in enumerate(temps):
        sel = selections[i % len(selections)]
        rows += f'[[plateau]]\nsetpoint_c = {t}\n'
        rows += "" if sel == "all" else f'attitudes = ["{sel}"]\n'
    p = parse_procedure(BASE + rows, "p.toml")
    items = p.plan_items()
    pairs = [(i.plateau.key, i.attitude.key) for i in items if i.plateau is not None]
    assert len(pairs) == len(set(pairs)) == sum(len(q.attitudes) for q in p.plateaus)
    assert len({i.key for i in items}) == len(items)


def test_the_builtin_thermal_procedure_holds_a_verify_plateau_between_fitted_ones():
    p = load_procedure("thermal-4")
    fit = [q.setpoint_c for q in p.plateaus if q.role == "fit"]
    held = [q.setpoint_c for q in p.plateaus if q.role == "verify"]
    assert fit == [25, 70, 110, 150] and held == [90]
    assert min(fit) < held[0] < max(fit)


def test_estimated_duration_includes_the_soaks():
    p = load_procedure("thermal-4")
    bench = sim_bench(thermal=True)
    total, moves = estimate_s(p, bench.kinematics, bench.chamber)
    soaks = soaks_s(p.plateaus, bench.chamber["ramp_c_per_min"], bench.chamber["probe_lag_s"])
    # 125 deg C of ramp at 1 deg C/min alone is over two hours
    assert soaks > 125 * 60
    assert total > soaks + moves


def run_cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_magbench_procedures_lists_plateaus_and_hours(tmp_path):
    out = run_cli("procedures", "--sim")
    assert out.returncode == 0, out.stderr
    line = next(x for x in out.stdout.splitlines() if x.startswith("thermal-4"))
    fields = line.split()
    assert fields[5] == "5"  # plateaus
    h, m, s = (int(x) for x in fields[3].split(":"))
    assert h >= 2


def test_magbench_procedures_refuses_a_bad_plateau_in_one_line(tmp_path):
    f = tmp_path / "hot.toml"
    f.write_text(BASE + "[[plateau]]\nsetpoint_c = 999\n")
    out = run_cli("procedures", str(f))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and f"hot.toml:{line_of(f.read_text(), 'setpoint_c')}:" in lines[0]
    assert "Traceback" not in out.stderr


# -- bench files --------------------------------------------------------------------------
BENCH = ('[bench]\nid = "B1"\nlab = "L"\n[location]\nlatitude_deg = 55.7\n'
         'longitude_deg = 37.6\n[field]\nsource = "measured"\ntotal_nt = 50000\n'
         'dip_deg = 65\n[turntable]\naxis_accuracy_deg = 0.01\n')


def bench_refused(text: str) -> str:
    with pytest.raises(ProceduresInputError) as info:
        parse_bench(text, "b.toml")
    msg = str(info.value)
    assert msg.startswith("b.toml:") and "\n" not in msg
    return msg


def test_a_bench_states_its_chamber_and_the_probes_rated_range():
    b = parse_bench(BENCH + '[chamber]\nprofile = "chamber-rtu"\nserial_port = "/dev/ttyUSB1"\n'
                    'min_c = -20\nmax_c = 160\n[probe]\nmin_c = -10\nmax_c = 175\n', "b.toml")
    assert b.chamber_range() == (-20.0, 160.0) and b.probe_range() == (-10.0, 175.0)
    assert b.chamber["serial_port"] == "/dev/ttyUSB1"
    from procedures.bench import Bench
    assert Bench.from_dict(b.to_dict()) == b


def test_a_bench_without_a_chamber_stores_what_it_always_has():
    d = parse_bench(BENCH, "b.toml").to_dict()
    assert "chamber" not in d


@pytest.mark.parametrize(("extra", "needle", "key", "says"), [
    ('[chamber]\nmin_c = -20\n', "min_c", "chamber.min_c", "add max_c"),
    ('[chamber]\nmin_c = 100\nmax_c = 50\n', "max_c", "chamber.max_c", "above min_c"),
    ('[chamber]\nmin_c = -20\nmax_c = 1e9\n', "max_c", "chamber.max_c",
     TEMPERATURE_C.expected()),
    ('[chamber]\nheater = 1\n', "heater", "chamber.heater", "unknown key"),
    ('[chamber]\nport = 0\n', "port", "chamber.port", "at least 1"),
    ('[probe]\nmax_c = 175\n', "max_c", "probe.max_c", "add min_c"),
])
def test_a_bad_chamber_or_probe_range_is_one_line(extra, needle, key, says):
    text = BENCH + extra
    msg = bench_refused(text)
    assert msg.startswith(f"b.toml:{line_of(text, needle)}: {key}: "), msg
    assert says in msg


# -- pre-flight ---------------------------------------------------------------------------
class _Profile:
    min_c, max_c, path = -40.0, 180.0, "chamber-tcp.toml"


def test_plateaus_inside_every_rated_range_pass():
    p = load_procedure("thermal-4")
    assert plateau_check(sim_bench(thermal=True), p.plateaus, _Profile()).ok


@pytest.mark.parametrize(("extra", "says"), [
    ("", "has no [chamber]"),
    ("[chamber]\nmin_c = -40\nmax_c = 180\n", "[probe] min_c, max_c"),
    ("[chamber]\nmin_c = -40\nmax_c = 180\n[probe]\nmin_c = -20\nmax_c = 125\n",
     "T150 150 deg C outside the probe's rated range -20 to 125 deg C"),
    ("[chamber]\nmin_c = 0\nmax_c = 120\n[probe]\nmin_c = -20\nmax_c = 175\n",
     "T150 150 deg C outside the chamber's rated range 0 to 120 deg C"),
])
def test_a_plateau_outside_a_rated_range_is_refused_before_anything_moves(extra, says):
    bench = parse_bench(BENCH + extra, "b.toml")
    check = plateau_check(bench, load_procedure("thermal-4").plateaus, _Profile())
    assert not check.ok and says in check.detail, check.detail


def test_the_chamber_profiles_own_range_is_checked_too():
    class Narrow(_Profile):
        max_c = 100.0
    check = plateau_check(sim_bench(thermal=True), load_procedure("thermal-4").plateaus,
                          Narrow())
    assert not check.ok and "the chamber profile's range -40 to 100 deg C" in check.detail


def test_magbench_run_refuses_a_plateau_outside_the_probes_range_before_anything_starts(
        tmp_path):
    f = tmp_path / "hot.toml"
    f.write_text(BASE + "[[plateau]]\nsetpoint_c = 25\n[[plateau]]\nsetpoint_c = 200\n")
    db = tmp_path / "s.sqlite"
    out = run_cli("run", "--procedure", str(f), "--unit", "SN-HOT", "--sim", "--db", str(db),
                  "--quiet")
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr
    assert "T2 200 deg C outside the probe's rated range -20 to 175 deg C" in lines[0]
    assert "nothing was moved or recorded" in lines[0]
    assert not db.exists() or not SessionStore(db).session_ids()
