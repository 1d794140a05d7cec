"""Exact bytes on the wire, checksums and CRCs computed here from the protocols' rules."""

from __future__ import annotations

import dataclasses
import struct

from scripted_device import ScriptedDevice

from drivers.probe import Probe
from drivers.profiles import load_probe_profile, load_turntable_profile, reference_profile
from drivers.turntable import Turntable


def xor_frame(body: bytes) -> bytes:
    x = 0
    for b in body:
        x ^= b
    return b"$" + body + b"*" + f"{x:02X}".encode() + b"\r\n"


def modbus_crc(frame: bytes) -> bytes:
    """CRC-16/MODBUS: reflected poly 0xA001, init 0xFFFF, sent low byte first."""
    crc = 0xFFFF
    for b in frame:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return frame + struct.pack("<H", crc)


def test_probe_commands_and_a_data_frame():
    prof = load_probe_profile(reference_profile("probe-ascii"))
    data = xor_frame(b"MAG,41,1000,20000.5,-1.5,45000.0,0.01,-0.02,9.80665,24.50")
    pairs = [
        (b"$CMD,ID*6B\r\n", xor_frame(b"ID,MB-3,SN123,1.2.0")),
        (xor_frame(b"CMD,RATE,50"), xor_frame(b"ACK,RATE,50")),
        (xor_frame(b"CMD,START"), xor_frame(b"ACK,START") + data),
        (xor_frame(b"CMD,STOP"), xor_frame(b"ACK,STOP")),
    ]
    with ScriptedDevice(pairs) as dev, Probe(prof, port=dev.path) as probe:
        ident = probe.identify()
        assert (ident.model, ident.serial, ident.firmware) == ("MB-3", "SN123", "1.2.0")
        probe.set_rate(50)
        probe.start()
        (s,) = probe.collect(n=1)
        assert (s.seq, s.t_ms) == (41, 1000)
        assert s.mag == (20000.5, -1.5, 45000.0)
        assert s.acc == (0.01, -0.02, 9.80665)
        assert s.temp_c == 24.5
        probe.stop()


def test_probe_units_and_field_order_follow_the_profile():
    prof = load_probe_profile(reference_profile("probe-ascii"))
    prof = dataclasses.replace(prof, mag_unit="uT", acc_unit="g",
                               fields=("temp_c", "ax", "ay", "az", "mx", "my", "mz"))
    data = xor_frame(b"MAG,1,2,30.00,0,0,1,20.5,0,-45")
    pairs = [(xor_frame(b"CMD,START"), xor_frame(b"ACK,START") + data)]
    with ScriptedDevice(pairs) as dev, Probe(prof, port=dev.path) as probe:
        probe.start()
        (s,) = probe.collect(n=1)
    assert s.mag == (20500.0, 0.0, -45000.0)
    assert s.acc == (0.0, 0.0, 9.80665)
    assert s.temp_c == 30.0


def test_turntable_rtu_connect_and_stop_bytes():
    prof = load_turntable_profile(reference_profile("turntable-rtu"))
    regs = [0x4348, 0x0000, 0x4234, 0x0000, 0x0000, 0x0000, 0b101, 0, 77]  # 200, 45, 0 deg
    status_reply = bytes([1, 4, 18]) + b"".join(struct.pack(">H", r) for r in regs)
    pairs = [
        # read input registers 0..8 of device 1
        (modbus_crc(bytes([1, 4, 0, 0, 0, 9])), modbus_crc(status_reply)),
        # write multiple registers at 6: speed 20.0 deg/s = float32 0x41A00000, high first
        (modbus_crc(bytes([1, 0x10, 0, 6, 0, 2, 4, 0x41, 0xA0, 0, 0])),
         modbus_crc(bytes([1, 0x10, 0, 6, 0, 2]))),
        # write single register 10 := 3 (stop)
        (modbus_crc(bytes([1, 6, 0, 10, 0, 3])), modbus_crc(bytes([1, 6, 0, 10, 0, 3]))),
    ]
    with ScriptedDevice(pairs) as dev:
        t = Turntable(dataclasses.replace(prof, serial_port=dev.path))
        seen = []
        t.on_status = seen.append
        t.connect()
        assert seen[0].attitude.as_tuple() == (200.0, 45.0, 0.0)
        assert (seen[0].homed, seen[0].moving, seen[0].in_position) == (True, False, True)
        assert seen[0].heartbeat == 77
        t.stop()
        t.close()
