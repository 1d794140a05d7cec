"""Bench files: every value range- and type-checked at load, with file:line: key: message."""

import pytest

from procedures.bench import parse_bench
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
