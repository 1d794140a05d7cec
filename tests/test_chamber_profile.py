"""Chamber profiles: the reference ones describe the reference map; a bad one is refused
with one line naming the file, the line and field, and what was expected."""

from __future__ import annotations

import pytest
from chamber_helpers import FLOAT32_EDITS, edited_profile, float32_profile

from drivers.errors import ProfileError
from drivers.profiles import load_chamber_profile, load_turntable_profile, reference_profile


def test_reference_chamber_profiles_describe_the_reference_map():
    tcp = load_chamber_profile(reference_profile("chamber-tcp"))
    rtu = load_chamber_profile(reference_profile("chamber-rtu"))
    for p in (tcp, rtu):
        assert p.device_id == 2 and p.driver == "modbus-pid"
        assert (p.value_encoding, p.value_scale, p.value_width) == ("int16", 10.0, 1)
        assert dict(p.holding) == {"setpoint": 0, "ramp_rate": 1, "mode": 2, "command": 3}
        assert dict(p.inputs) == {"air": 0, "working_setpoint": 1, "heater_output": 2,
                                  "status": 3, "heartbeat": 4}
        assert dict(p.modes) == {"off": 0, "auto": 1}
        assert dict(p.status_bits) == {"at_setpoint": 0, "ramping": 1, "alarm": 2,
                                       "sensor_break": 3, "over_temperature": 4}
        assert (p.min_c, p.max_c) == (-40.0, 180.0)
    assert (tcp.transport, tcp.port) == ("tcp", 5021)
    assert (rtu.transport, rtu.baud, rtu.serial_port) == ("rtu", 19200, "/dev/ttyUSB1")


def test_float32_is_a_profile_option(tmp_path):
    p = float32_profile(tmp_path)
    assert (p.value_encoding, p.value_width, p.word_order) == ("float32", 2, "big")


def _refused(path) -> str:
    with pytest.raises(ProfileError) as err:
        load_chamber_profile(path)
    text = str(err.value)
    assert "\n" not in text and text.startswith(str(path))
    return text


def _line(path, start: str) -> int:
    return 1 + next(i for i, t in enumerate(path.read_text().splitlines())
                    if t.startswith(start))


@pytest.mark.parametrize("old, new, field, expected", [
    ('value = "int16"', 'value = "int8"', "encoding.value",
     "expected one of 'int16', 'float32', got 'int8'"),
    ("max_c = 180.0", "max_c = -50.0", "range.max_c", "expected a number >= -40.0, got -50.0"),
    ("device_id = 2", "device_id = 300", "transport.device_id",
     "expected an integer 0..247, got 300"),
    ("alarm = 2", "alarm = 16", "status_bits.alarm", "expected an integer 0..15, got 16"),
    ("max_c = 180.0", "max_c = 4000.0", "range.max_c", "does not fit an int16 at scale 10"),
    ("timeout_s = 0.5", "timeout_s = 0", "timing.timeout_s", "expected a number > 0"),
    ("reset_alarm = 1", "reset_alarm = 0", "commands.reset_alarm",
     "expected an integer 1..65535, got 0"),
])
def test_a_bad_field_is_refused_with_its_line(tmp_path, old, new, field, expected):
    path = edited_profile(tmp_path, [(old, new)])
    text = _refused(path)
    key = field.split(".")[1]
    assert f"line {_line(path, key + ' =')}: {field}: " in text
    assert expected in text


def test_a_missing_register_a_typo_and_a_wrong_kind_are_refused(tmp_path):
    text = _refused(edited_profile(tmp_path, [("heartbeat = 4 ", "#heartbeat = 4 ")]))
    assert "input.heartbeat: missing; expected an integer 0..65535" in text
    # an optional field misspelt must not fall back to its default silently
    path = edited_profile(tmp_path, [("word_order =", "wordorder =")])
    assert "encoding.wordorder: unknown field; expected one of" in _refused(path)
    assert "device.kind: expected 'chamber', got 'turntable'" in _refused(
        reference_profile("turntable-tcp"))
    with pytest.raises(ProfileError, match="expected 'turntable', got 'chamber'"):
        load_turntable_profile(reference_profile("chamber-tcp"))


def test_float32_values_must_not_overlap_the_next_register(tmp_path):
    # float32 with the int16 map's addresses: the setpoint's second word is the ramp
    path = edited_profile(tmp_path, [FLOAT32_EDITS[0]])
    text = _refused(path)
    assert "holding.setpoint: overlaps holding.ramp_rate (a float32 value takes 2 registers)" \
        in text
