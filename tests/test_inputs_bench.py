"""Bench files: every value range- and type-checked at load, with file:line: key: message."""

import numpy as np
import pytest

from procedures.bench import Bench, load_bench, parse_bench, sim_bench
from procedures.errors import ProceduresInputError


def bench_text(field='source = "measured"\ntotal_nt = 50000\ndip_deg = 65',
               turntable="axis_accuracy_deg = 0.01", probe="", location="latitude_deg = 55.7\n"
               "longitude_deg = 37.6"):
    return (f'[bench]\nid = "B1"\nlab = "L"\n[location]\n{location}\n[field]\n{field}\n'
            f"[turntable]\n{turntable}\n[probe]\n{probe}\n")


def refused(text):
    with pytest.raises(ProceduresInputError) as info:
        parse_bench(text, "b.toml")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("b.toml:")
    return msg


def line_of(text, needle):
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


@pytest.mark.parametrize("dip", ["90", "-90", "89.5", "nan", "inf"])
def test_a_dip_that_can_never_be_fitted_is_refused_at_load(dip):
    # Before: dip 90 was accepted; then no run on the bench could ever be fitted.
    text = bench_text(field=f'source = "measured"\ntotal_nt = 50000\ndip_deg = {dip}')
    msg = refused(text)
    assert msg.startswith(f"b.toml:{line_of(text, 'dip_deg')}: field.dip_deg: ")


@pytest.mark.parametrize("total", ["1e308", "0", "-5", "500", "inf"])
def test_a_total_field_outside_the_earths_range_is_refused(total):
    text = bench_text(field=f'source = "measured"\ntotal_nt = {total}\ndip_deg = 65')
    assert f"b.toml:{line_of(text, 'total_nt')}: field.total_nt: " in refused(text)


@pytest.mark.parametrize("source", ["igrf", "wmm"])
def test_a_geomagnetic_model_result_that_cannot_be_used_is_refused(source):
    # IGRF (ppigrf) at the geographic pole returns NaN; WMM gives a dip of 88 deg there.
    # Before: the NaN was stored as the session's reference field.
    text = bench_text(field=f'source = "{source}"\ndate = 2026-01-01',
                      location="latitude_deg = 90\nlongitude_deg = 0")
    msg = refused(text)
    assert f"b.toml:{line_of(text, 'source =')}: field.source: " in msg
    assert source.upper() in msg and "latitude" in msg


@pytest.mark.parametrize(("table", "entry", "key"), [
    ("turntable", "speed_deg_sec = 5", "turntable.speed_deg_sec"),  # a typo
    ("probe", "baud = 9600", "probe.baud"),
    ("probe", 'prot = "/dev/ttyUSB0"', "probe.prot"),
])
def test_unknown_keys_in_device_tables_are_refused(table, entry, key):
    # Before: ignored, so the typo silently fell back to the profile's default.
    kw = {table: ("axis_accuracy_deg = 0.01\n" if table == "turntable" else "") + entry}
    text = bench_text(**kw)
    msg = refused(text)
    assert msg.startswith(f"b.toml:{line_of(text, entry)}: {key}: unknown key")


@pytest.mark.parametrize(("table", "entry", "key"), [
    ("turntable", 'port = "502"', "turntable.port"),
    ("turntable", "port = 70000", "turntable.port"),
    ("turntable", "host = 127", "turntable.host"),
    ("turntable", 'device_id = "1"', "turntable.device_id"),
    ("turntable", "device_id = 300", "turntable.device_id"),
    ("turntable", "serial_port = 5", "turntable.serial_port"),
    ("turntable", "profile = 5", "turntable.profile"),
    ("probe", "port = 5", "probe.port"),
    ("probe", "profile = []", "probe.profile"),
    ("turntable", "speed_deg_s = inf", "turntable.speed_deg_s"),
    ("turntable", "accel_deg_s2 = 1e308", "turntable.accel_deg_s2"),
])
def test_wrong_types_in_device_tables_are_refused_with_the_key(table, entry, key):
    # Before: accepted, then TypeError (or a hang) when the run connected.
    kw = {table: ("axis_accuracy_deg = 0.01\n" if table == "turntable" else "") + entry}
    text = bench_text(**kw)
    assert refused(text).startswith(f"b.toml:{line_of(text, entry)}: {key}: ")


def test_a_device_table_that_is_not_a_table_is_refused():
    text = 'probe = "probe-ascii"\n' + bench_text().replace("[probe]\n", "")
    assert "probe: expected a table" in refused(text)


def test_the_connection_overrides_a_bench_may_state_are_kept():
    text = bench_text(turntable='axis_accuracy_deg = 0.01\nprofile = "turntable-tcp"\n'
                      'host = "10.0.0.5"\nport = 1502\ndevice_id = 3',
                      probe='profile = "probe-ascii"\nport = "/dev/ttyUSB1"')
    b = parse_bench(text, "b.toml")
    assert b.turntable["port"] == 1502 and b.turntable["host"] == "10.0.0.5"
    assert b.probe["port"] == "/dev/ttyUSB1"


def test_a_quoted_key_with_a_line_break_is_named_on_one_line():
    # Found by tests/test_fuzz_parsers.py; before: the message itself had a line break.
    text = bench_text().replace('lab = "L"\n', 'lab = "L"\n"a\\nb" = 1\n')
    msg = refused(text)
    assert msg.startswith("b.toml:1: bench.'a\\nb': unknown key")  # the line of [bench]


@pytest.mark.parametrize(("entry", "key"), [
    ("azimuth_deg = 1e308", "tolerances.default.azimuth_deg"),
    ("total_field_nt = inf", "tolerances.default.total_field_nt"),
    ("dip_deg = 90", "tolerances.default.dip_deg"),
])
def test_tolerances_are_bounded(entry, key):
    # Before: 1e308 accepted: every unit would pass whatever its errors.
    text = bench_text() + "[tolerances.default]\n" + entry + "\n"
    assert refused(text).startswith(f"b.toml:{line_of(text, entry)}: {key}: ")


# --- [reference]: the reference magnetometer (issue 12) ---------------------------------

def with_reference(body='profile = "refmag"'):
    return bench_text() + "[reference]\n" + body + "\n"


def test_a_reference_table_becomes_the_benchs_reference_setup():
    text = with_reference('profile = "refmag"\nport = "/dev/ttyUSB2"\n'
                          'axes = ["east", "north", "up"]\noptional = true\n'
                          "rate_limit_nt_per_s = 5\nfield_limit_nt = 1500")
    ref = parse_bench(text, "b.toml").reference
    assert ref is not None
    assert (ref.profile, ref.port, ref.axes, ref.optional) == (
        "refmag", "/dev/ttyUSB2", ("east", "north", "up"), True)
    assert ref.rate_limit_nt_per_s == 5.0 and ref.field_limit_nt == 1500.0
    # east-north-up: the reference's x is NED's east, its z is minus down
    assert np.allclose(ref.to_ned() @ [1.0, 2.0, 3.0], [2.0, 1.0, -3.0])


def test_a_bench_without_a_reference_has_none_and_the_defaults_are_north_east_down():
    assert parse_bench(bench_text(), "b.toml").reference is None
    ref = parse_bench(with_reference(), "b.toml").reference
    assert ref is not None and ref.axes == ("north", "east", "down") and not ref.optional
    assert ref.port is None


def test_a_reference_survives_the_sessions_bench_dict():
    b = parse_bench(with_reference('profile = "refmag"\naxes = ["south", "west", "down"]'),
                    "b.toml")
    assert Bench.from_dict(b.to_dict()) == b
    assert "reference" not in parse_bench(bench_text(), "b.toml").to_dict()


def test_a_profile_file_next_to_the_bench_file_is_found_there(tmp_path, monkeypatch):
    from drivers.profiles import reference_profile

    (tmp_path / "lab").mkdir()
    (tmp_path / "lab" / "fluxgate.toml").write_text(
        reference_profile("refmag").read_text(encoding="utf-8"))
    bench = tmp_path / "lab" / "bench.toml"
    bench.write_text(with_reference('profile = "fluxgate.toml"'))
    monkeypatch.chdir(tmp_path)   # not where the bench file is
    ref = load_bench(bench).reference
    assert ref is not None and ref.profile == str(tmp_path / "lab" / "fluxgate.toml")


@pytest.mark.parametrize(("body", "key", "says"), [
    ('port = "/dev/ttyUSB2"', "reference.profile", "missing"),
    ('profile = "nosuch"', "reference.profile", "no profile file 'nosuch'"),
    ('profile = "probe-ascii"', "reference.profile", "not a usable reference magnetometer"),
    ("profile = 5", "reference.profile", "expected a non-empty string"),
    ('profile = "refmag"\nport = 2', "reference.port", "expected a non-empty string"),
    ('profile = "refmag"\nbaud = 9600', "reference.baud", "unknown key"),
    ('profile = "refmag"\noptional = "yes"', "reference.optional", "true or false"),
    ('profile = "refmag"\nrate_limit_nt_per_s = 0', "reference.rate_limit_nt_per_s",
     "positive"),
    ('profile = "refmag"\nrate_limit_nt_per_s = 1001', "reference.rate_limit_nt_per_s",
     "nT/s"),
    ('profile = "refmag"\nrate_limit_nt_per_s = nan', "reference.rate_limit_nt_per_s",
     "finite"),
    ('profile = "refmag"\nfield_limit_nt = -1', "reference.field_limit_nt", "positive"),
    ('profile = "refmag"\nfield_limit_nt = 100001', "reference.field_limit_nt", "nT"),
    ('profile = "refmag"\naxes = ["north", "east"]', "reference.axes", "3 direction names"),
    ('profile = "refmag"\naxes = ["north", "east", "dwon"]', "reference.axes",
     "3 direction names"),
    ('profile = "refmag"\naxes = "north,east,down"', "reference.axes", "3 direction names"),
    ('profile = "refmag"\naxes = ["north", "south", "down"]', "reference.axes",
     "3 different axes"),
    ('profile = "refmag"\naxes = ["north", "north", "down"]', "reference.axes",
     "3 different axes"),
    ('profile = "refmag"\naxes = ["east", "north", "down"]', "reference.axes",
     "left-handed"),
    ('profile = "refmag"\naxes = ["north", "east", "up"]', "reference.axes", "left-handed"),
])
def test_a_reference_mistake_is_one_line_naming_the_key(body, key, says):
    # Before: [reference] was an unknown table, refused whatever it said.
    text = with_reference(body)
    msg = refused(text)
    needle = "[reference]" if "missing" in says else body.splitlines()[-1]
    assert msg.startswith(f"b.toml:{line_of(text, needle)}: {key}: "), msg
    assert says in msg


def test_the_built_in_simulated_bench_with_a_reference_parses():
    b = sim_bench(reference=True)
    assert b.reference is not None and b.reference.profile == "refmag"
    assert sim_bench().reference is None
    assert sim_bench(thermal=True, reference=True).chamber
