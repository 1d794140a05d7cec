"""Device profiles: the reference ones load; a bad one is refused with one line naming the
file, the line and field, and what was expected."""

from __future__ import annotations

from pathlib import Path

import pytest

from drivers.errors import ProfileError
from drivers.profiles import (
    REFERENCE_PROFILES,
    load_probe_profile,
    load_turntable_profile,
    reference_profile,
)


def test_reference_profiles_describe_the_reference_protocol():
    tcp = load_turntable_profile(reference_profile("turntable-tcp"))
    rtu = load_turntable_profile(reference_profile("turntable-rtu"))
    for p in (tcp, rtu):
        assert p.device_id == 1 and p.angle_encoding == "float32" and p.word_order == "big"
        assert dict(p.holding) == {"target_alpha": 0, "target_theta": 2, "target_phi": 4,
                                   "speed": 6, "command": 10}
        assert dict(p.inputs) == {"actual_alpha": 0, "actual_theta": 2, "actual_phi": 4,
                                  "status": 6, "fault_code": 7, "heartbeat": 8}
        assert p.axis("theta").max_deg == 180.0 and p.axis("alpha").wraps
    assert (tcp.transport, tcp.port) == ("tcp", 5020)
    assert (rtu.transport, rtu.baud) == ("rtu", 115200)
    ascii_ = load_probe_profile(reference_profile("probe-ascii"))
    binary = load_probe_profile(reference_profile("probe-binary"))
    assert (ascii_.framing, ascii_.checksum, ascii_.baud) == ("ascii", "xor8", 115200)
    assert (binary.framing, binary.checksum) == ("binary", "crc16-ccitt-false")
    assert ascii_.fields == ("mx", "my", "mz", "ax", "ay", "az", "temp_c")


def _edit(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = reference_profile(name).read_text()
    assert old in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def _line_of(path: Path, start: str) -> int:
    return 1 + next(i for i, t in enumerate(path.read_text().splitlines())
                    if t.startswith(start))


@pytest.mark.parametrize("name, old, new, field, expected", [
    ("turntable-tcp", 'type = "tcp"', 'type = "udp"', "transport.type",
     "expected one of 'tcp', 'rtu', got 'udp'"),
    ("turntable-tcp", "port = 5020", "port = 70000", "transport.port",
     "expected an integer 0..65535, got 70000"),
    ("turntable-tcp", 'word_order = "big"', 'word_order = "middle"', "encoding.word_order",
     "expected one of 'big', 'little', got 'middle'"),
    ("turntable-tcp", "timeout_s = 0.5", "timeout_s = 0", "timing.timeout_s",
     "expected a number > 0, got 0.0"),
    ("turntable-tcp", "max_deg = 180.0", "max_deg = 200.0", "axes.theta.max_deg",
     "expected a number 0.0..180.0, got 200.0"),
    ("turntable-tcp", "estop = 4", "estop = 16", "status_bits.estop",
     "expected an integer 0..15, got 16"),
    ("probe-ascii", "baud = 115200", 'baud = "fast"', "serial.baud",
     "expected an integer > 0, got 'fast'"),
    ("probe-ascii", 'mag = "nT"', 'mag = "tesla"', "units.mag",
     "expected one of 'nT', 'uT', 'mG', 'G', got 'tesla'"),
    ("probe-ascii", "rate_hz = 100", "rate_hz = 2000", "timing.rate_hz",
     "expected an integer 1..1000, got 2000"),
])
def test_bad_field_names_file_line_field_and_expectation(tmp_path, name, old, new, field,
                                                         expected):
    path = _edit(tmp_path, name, old, new)
    load = load_turntable_profile if name.startswith("turntable") else load_probe_profile
    with pytest.raises(ProfileError) as err:
        load(path)
    line = _line_of(path, new.split(" =")[0] + " = " + new.split("= ")[1])
    assert str(err.value) == f"{path}: line {line}: {field}: {expected}"


def test_missing_field_section_and_file(tmp_path):
    path = _edit(tmp_path, "turntable-tcp", "heartbeat = 8\n", "")
    with pytest.raises(ProfileError, match=r"input.heartbeat: missing; expected an integer"):
        load_turntable_profile(path)
    path = _edit(tmp_path, "probe-ascii", "[units]", "[unit]")
    with pytest.raises(ProfileError, match=r"probe-ascii.toml: \[units\]: missing section"):
        load_probe_profile(path)
    with pytest.raises(ProfileError, match="nope.toml: no such file"):
        load_probe_profile(tmp_path / "nope.toml")


def test_not_toml_and_wrong_kind(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[device\nkind = 1\n")
    with pytest.raises(ProfileError, match=r"bad.toml: not valid TOML \(.*line 1"):
        load_turntable_profile(bad)
    with pytest.raises(ProfileError, match="device.kind: expected 'turntable', got 'probe'"):
        load_turntable_profile(reference_profile("probe-ascii"))


def test_probe_fields_must_name_each_value_once(tmp_path):
    path = _edit(tmp_path, "probe-ascii", '"mx", "my"', '"mx", "mx"')
    with pytest.raises(ProfileError, match="framing.fields: expected each of mx, my"):
        load_probe_profile(path)


def test_every_reference_profile_is_shipped():
    for name in REFERENCE_PROFILES:
        assert reference_profile(name).is_file()


def test_a_misspelt_field_is_refused_not_ignored(tmp_path):
    path = _edit(tmp_path, "probe-ascii", "parity = \"N\"", "parrity = \"E\"")
    line = _line_of(path, "parrity")
    with pytest.raises(ProfileError) as err:
        load_probe_profile(path)
    assert str(err.value) == (f"{path}: line {line}: serial.parrity: unknown field; "
                              "expected one of baud, bytesize, parity, port, stopbits")
    path = _edit(tmp_path, "turntable-tcp", "[motion]", "[motoin]")
    with pytest.raises(ProfileError, match=r"\[motion\]: missing section"):
        load_turntable_profile(path)
