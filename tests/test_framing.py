"""Probe frames: checksums from the protocol's rule, exact bytes, resync after garbage."""

from __future__ import annotations

import struct

from hypothesis import given
from hypothesis import strategies as st

from drivers.framing import StreamParser, ascii_frame, binary_frame, crc16_ccitt_false, xor8


def rule_xor(body: bytes) -> int:
    """The protocol's rule, written out: XOR of every byte between '$' and '*'."""
    x = 0
    for b in body:
        x ^= b
    return x


def rule_crc16_ccitt_false(data: bytes) -> int:
    """Bitwise CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, MSB first, no final XOR."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def test_crc_check_value():
    # The catalogue check value of CRC-16/CCITT-FALSE over "123456789" is 0x29B1.
    assert rule_crc16_ccitt_false(b"123456789") == 0x29B1
    assert crc16_ccitt_false(b"123456789") == 0x29B1


@given(st.binary(max_size=300))
def test_xor_matches_the_rule(data):
    assert xor8(data) == rule_xor(data)


@given(st.binary(max_size=100))
def test_crc_matches_the_rule(data):
    assert crc16_ccitt_false(data) == rule_crc16_ccitt_false(data)


def test_ascii_command_bytes():
    body = b"CMD,ID"
    assert ascii_frame("CMD,ID") == b"$CMD,ID*%02X\r\n" % rule_xor(body)
    assert ascii_frame("CMD,ID") == b"$CMD,ID*6B\r\n"   # 0x6B worked out by hand below
    # C^M^D^,^I^D = 0x43^0x4D^0x44^0x2C^0x49^0x44 = 0x6B


def test_binary_frame_layout():
    vals = [1.0, -2.0, 3.5, 0.25, -9.80665, 9.80665, 25.0]
    frame = binary_frame(7, 1234, vals)
    payload = struct.pack("<II7f", 7, 1234, *vals)
    body = bytes([36]) + payload
    assert frame == b"\xaa\x55" + body + struct.pack("<H", rule_crc16_ccitt_false(body))
    assert len(frame) == 41


def _line(seq: int) -> bytes:
    body = f"MAG,{seq},{seq * 10},1.5,-2.5,3.0,0.1,0.2,9.8,25.0".encode()
    return b"$" + body + b"*%02X\r\n" % rule_xor(body)


def test_ascii_parser_resyncs_after_garbage_and_counts_bad_checksums():
    bad = bytearray(_line(3))
    bad[10] ^= 0x01                       # corrupt a digit: checksum no longer matches
    stream = b"\x00\xff noise" + _line(1) + b"junk$MA" + _line(2) + bytes(bad) + _line(4)
    p = StreamParser()
    res = p.feed(stream)
    assert [d.seq for d in res.data] == [1, 2, 4]
    assert res.checksum_errors == 1
    assert res.garbage_bytes == len(b"\x00\xff noise") + len(b"junk$MA")
    assert res.data[0].values == (1.5, -2.5, 3.0, 0.1, 0.2, 9.8, 25.0)


@given(st.lists(st.integers(0, 2**32 - 1), min_size=1, max_size=20),
       st.integers(1, 50), st.binary(max_size=60))
def test_any_chunking_gives_the_same_frames(seqs, chunk, noise):
    vals = [0.5] * 7
    stream = noise.replace(b"\xaa", b"") + b"".join(binary_frame(s, s, vals) for s in seqs)
    p = StreamParser(binary=True)
    got = []
    for i in range(0, len(stream), chunk):
        got += [d.seq for d in p.feed(stream[i:i + chunk]).data]
    assert got == seqs


def test_binary_parser_resyncs_after_bad_crc_and_keeps_ascii_replies():
    vals = [1.0] * 7
    bad = bytearray(binary_frame(2, 2, vals))
    bad[-1] ^= 0xFF
    reply = b"$ACK,STOP*%02X\r\n" % rule_xor(b"ACK,STOP")
    stream = b"\x12\xaa" + binary_frame(1, 1, vals) + bytes(bad) + reply + binary_frame(3, 3,
                                                                                          vals)
    res = StreamParser(binary=True).feed(stream)
    assert [d.seq for d in res.data] == [1, 3]
    assert res.checksum_errors == 1
    assert res.messages == ["ACK,STOP"]
