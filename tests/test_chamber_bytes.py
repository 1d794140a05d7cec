"""Exact bytes of the chamber driver on a Modbus RTU line (device id 2), for the int16 x10
reference map and the float32 option; CRCs computed here from the protocol's rule."""

from __future__ import annotations

import dataclasses
import struct

import pytest
from chamber_helpers import float32_profile
from hypothesis import given
from hypothesis import strategies as st
from scripted_device import ScriptedDevice
from test_protocol_bytes import modbus_crc

from drivers.chamber import Chamber
from drivers.profiles import load_chamber_profile, reference_profile
from drivers.registers import decode_value, encode_value


def words(*regs: int) -> bytes:
    return b"".join(struct.pack(">H", r & 0xFFFF) for r in regs)


def test_status_read_setpoint_ramp_and_safe_bytes_int16():
    prof = load_chamber_profile(reference_profile("chamber-rtu"))
    # air -12.3 (0xFF85), working setpoint -10.0, heater -45.6 % (cooling), status bits
    # ramping (1) and alarm (2), heartbeat 513
    regs = (-123, -100, -456, 0b110, 513)
    pairs = [
        # read input registers 0..4 of device 2
        (modbus_crc(bytes([2, 4, 0, 0, 0, 5])), modbus_crc(bytes([2, 4, 10]) + words(*regs))),
        # write single register 0 := -25.5 deg C x 10 = -255 = 0xFF01
        (modbus_crc(bytes([2, 6, 0, 0, 0xFF, 0x01])), modbus_crc(bytes([2, 6, 0, 0, 0xFF, 0x01]))),
        # write single register 1 := 2.5 deg C/min x 10 = 25
        (modbus_crc(bytes([2, 6, 0, 1, 0, 25])), modbus_crc(bytes([2, 6, 0, 1, 0, 25]))),
        # write single register 3 := 1 (reset alarm)
        (modbus_crc(bytes([2, 6, 0, 3, 0, 1])), modbus_crc(bytes([2, 6, 0, 3, 0, 1]))),
        # safe(): write single register 2 := 0 (mode off)
        (modbus_crc(bytes([2, 6, 0, 2, 0, 0])), modbus_crc(bytes([2, 6, 0, 2, 0, 0]))),
    ]
    with ScriptedDevice(pairs) as dev:
        c = Chamber(dataclasses.replace(prof, serial_port=dev.path))
        seen = []
        c.on_status = seen.append
        c.connect()
        (status,) = seen
        assert status.air_c is not None and abs(status.air_c + 12.3) < 1e-9
        assert abs(status.working_setpoint_c + 10.0) < 1e-9
        assert abs(status.heater_pct + 45.6) < 1e-9
        assert (status.ramping, status.alarm, status.at_setpoint, status.sensor_break,
                status.over_temperature) == (True, True, False, False, False)
        assert status.heartbeat == 513
        c.set_setpoint(-25.5)
        c.set_ramp(2.5)
        c.reset_alarm()
        c.safe()
        c.close()


def test_float32_setpoint_is_two_registers_high_word_first_and_sentinel_is_a_break(tmp_path):
    prof = float32_profile(tmp_path, "chamber-rtu")
    # air reads the sensor-break sentinel 3276.7 as float32 (0x454CCB33), status bit 3
    air = struct.unpack(">HH", struct.pack(">f", 3276.7))
    regs = (*air, 0, 0, 0, 0, 0b1000, 7)
    pairs = [
        # inputs 0..7: air, working setpoint, heater (two registers each), status, heartbeat
        (modbus_crc(bytes([2, 4, 0, 0, 0, 8])), modbus_crc(bytes([2, 4, 16]) + words(*regs))),
        # write multiple registers at 0: 150.25 deg C = float32 0x43164000
        (modbus_crc(bytes([2, 0x10, 0, 0, 0, 2, 4, 0x43, 0x16, 0x40, 0x00])),
         modbus_crc(bytes([2, 0x10, 0, 0, 0, 2]))),
    ]
    with ScriptedDevice(pairs) as dev:
        c = Chamber(dataclasses.replace(prof, serial_port=dev.path))
        seen = []
        c.on_status = seen.append
        c.connect()
        assert seen[0].sensor_break and seen[0].air_c is None
        c.set_setpoint(150.25)
        c.close()


@given(st.floats(min_value=-3276.8, max_value=3276.7, allow_nan=False))
def test_int16_tenths_round_trip_to_within_half_a_count(value):
    (word,) = encode_value(value, "int16", scale=10.0)
    assert 0 <= word <= 0xFFFF
    assert abs(decode_value([word], "int16", scale=10.0) - value) <= 0.05 + 1e-9


@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False),
       st.sampled_from(["big", "little"]))
def test_float32_round_trips_to_float32_precision_in_either_word_order(value, order):
    regs = encode_value(value, "float32", order)
    assert len(regs) == 2
    back = decode_value(regs, "float32", order)
    assert abs(back - value) <= 1e-7 * max(1.0, abs(value))


@given(st.floats(min_value=3276.8, max_value=1e9) | st.floats(min_value=-1e9,
                                                               max_value=-3276.86))
def test_a_value_an_int16_cannot_hold_is_refused_not_wrapped(value):
    with pytest.raises(ValueError, match="does not fit an int16"):
        encode_value(value, "int16", scale=10.0)
