"""Procedure and bench files: what they generate, and errors that name file and line."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from procedures.bench import load_bench, parse_bench, sim_bench
from procedures.errors import ProceduresInputError
from procedures.procedure import builtin_names, load_procedure, parse_procedure

BASE = """\
[procedure]
name = "t"

[acquisition]
readings = 20
"""


def test_builtins_have_the_documented_sizes():
    assert builtin_names() == ["full-72", "quick-12", "standard-36", "thermal-4",
                               "thermal-ramp", "verification"]
    sizes = {n: (len(load_procedure(n).fit_attitudes), len(load_procedure(n).verify_attitudes))
             for n in builtin_names()}
    assert sizes == {"quick-12": (12, 4), "standard-36": (36, 8), "full-72": (72, 12),
                     "thermal-4": (12, 2), "thermal-ramp": (12, 0), "verification": (0, 12)}


def test_standard_has_full_reversal_pairs():
    p = load_procedure("standard-36")
    fit = {tuple(round(x, 6) for x in a.angles) for a in p.fit_attitudes}
    assert len(fit) == 36
    for a, t, f in fit:
        assert ((a + 180) % 360, t, f) in fit  # azimuth reversal
        assert (a, 180 - t, (f + 180) % 360) in fit  # zenith reversal
    held = {tuple(round(x, 6) for x in a.angles) for a in p.verify_attitudes}
    assert not held & fit


def test_grid_with_range_and_reversal():
    p = parse_procedure(BASE + """
[[grids]]
alpha = {start = 0, stop = 180, step = 90}
theta = [45, 60]
phi = [0, 180]
reversal = ["azimuth"]
""", "g.toml")  # 0 to 360 by 90 with its azimuth partners would visit each attitude twice
    angles = sorted(a.angles for a in p.attitudes)
    assert len(angles) == 16 == len(set(angles))  # 2 x 2 x 2, each with its azimuth partner
    assert angles[0] == (0.0, 45.0, 0.0) and (270.0, 45.0, 180.0) in angles


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ("[[attitudes]]\nalpha = 0\ntheta = 200\nphi = 0\n",
         "bad.toml:9: attitudes[0].theta: expected an angle in degrees from 0 to 180, got 200"),
        ("[[attitudes]]\nalpha = 0\ntheta = 90\nphi = 0\n[[attitudes]]\nalpha = 0\nthetta = 9\n",
         "bad.toml:13: attitudes[1].thetta: unknown key"),
        ("[[attitudes]]\nalpha = 'north'\ntheta = 90\nphi = 0\n",
         "bad.toml:8: attitudes[0].alpha: expected an angle in degrees, got 'north'"),
        ("[settle]\ntimeout_s = -1\n[[attitudes]]\nalpha = 0\ntheta = 9\nphi = 0\n",
         "bad.toml:8: settle.timeout_s: expected a positive number, got -1"),
        ("[ordering]\nmode = 'fastest'\n[[attitudes]]\nalpha = 0\ntheta = 9\nphi = 0\n",
         "bad.toml:8: ordering.mode: expected one of optimised, as-written, got 'fastest'"),
        ("[[attitudes]]\nalpha = 0\ntheta = 90\nphi = = 0\n", "bad.toml:10:7: invalid TOML"),
        ("", "bad.toml: no attitudes"),
    ],
)
def test_broken_procedure_names_file_and_line(body, expected):
    with pytest.raises(ProceduresInputError) as info:
        parse_procedure(BASE + "\n" + body, "bad.toml")
    msg = str(info.value)
    assert msg.startswith(expected), msg
    assert "\n" not in msg


def test_missing_procedure_lists_builtins():
    with pytest.raises(ProceduresInputError, match="no built-in of that name.*standard-36"):
        load_procedure("standrad")


BENCH = """\
[bench]
id = "B7"
lab = "Lab"

[location]
latitude_deg = 55.75
longitude_deg = 37.62
height_m = 150

[field]
{field}

[turntable]
axis_accuracy_deg = 0.01

[tolerances.default]
azimuth_deg = 0.5

[tolerances."MB-100"]
azimuth_deg = 0.2
"""


def test_bench_measured_field_and_tolerances(tmp_path):
    f = tmp_path / "b.toml"
    f.write_text(BENCH.format(field='source = "measured"\ntotal_nt = 51000\ndip_deg = 71.5'))
    b = load_bench(f)
    assert (b.field.total_nt, b.field.dip_deg, b.field.model) == (51000.0, 71.5, None)
    assert b.tolerance_for("MB-100").azimuth_deg == 0.2
    assert b.tolerance_for("OTHER").azimuth_deg == 0.5
    assert b.tolerance_for("OTHER").dip_deg == 0.25


@pytest.mark.parametrize(("source", "model"), [("igrf", "IGRF-14"), ("wmm", "WMM-2025")])
def test_bench_model_field_is_recorded(source, model):
    b = parse_bench(BENCH.format(field=f'source = "{source}"\ndate = 2026-12-13'), "b.toml")
    # Moscow: about 53,100 nT and 71.7 deg dip; the two models agree within their error
    assert abs(b.field.total_nt - 53_120) < 300
    assert abs(b.field.dip_deg - 71.74) < 0.3
    assert b.field.model == model and b.field.date == "2026-12-13"
    assert b.field.model_version and "ppigrf" in b.field.model_version or source == "wmm"


@pytest.mark.parametrize(
    ("field", "expected"),
    [
        ('source = "measured"\ntotal_nt = 500\ndip_deg = 70',
         "b.toml:12: field.total_nt: expected a total field from 10000 to 80000 nT, got 500"),
        ('source = "measured"\ntotal_nt = 50000', "b.toml:10: field.dip_deg: missing"),
        ('source = "igrf"\ndate = "yesterday"',
         "b.toml:12: field.date: expected a date like 2026-12-13, got 'yesterday'"),
        ('source = "compass"', "b.toml:11: field.source: expected one of measured, igrf, wmm"),
    ],
)
def test_broken_bench_names_file_and_line(field, expected):
    with pytest.raises(ProceduresInputError) as info:
        parse_bench(BENCH.format(field=field), "b.toml")
    assert str(info.value).startswith(expected), str(info.value)


def test_bench_round_trips_through_its_stored_form():
    from procedures.bench import Bench

    b = sim_bench()
    assert Bench.from_dict(b.to_dict()) == b


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 8), bad=st.data(), blank=st.lists(st.integers(0, 3), min_size=8,
                                                         max_size=8))
def test_error_line_is_the_line_of_the_bad_key(n, bad, blank):
    k = bad.draw(st.integers(0, n - 1))
    lines = ["[procedure]", "name = 'p'"]
    where = 0
    for i in range(n):
        lines += [""] * blank[i] + ["[[attitudes]]", f"alpha = {10 * i}"]
        if i == k:
            where = len(lines) + 1
            lines.append("theta = 181")
        else:
            lines.append("theta = 45")
        lines.append("phi = 0")
    with pytest.raises(ProceduresInputError) as info:
        parse_procedure("\n".join(lines) + "\n", "h.toml")
    assert str(info.value).startswith(f"h.toml:{where}: attitudes[{k}].theta:")
