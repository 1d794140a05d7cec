"""The reference magnetometer's exact bytes on the wire (checksums computed here from the
protocol's rule, PROTOCOLS.md "Reference magnetometer"), and frames out of range."""

from __future__ import annotations

import dataclasses

import pytest
from scripted_device import ScriptedDevice

from drivers.errors import ProfileError
from drivers.profiles import load_refmag_profile, reference_profile
from drivers.refmag import Refmag, RefmagNak, RefmagOutOfRange


def xor_frame(body: bytes) -> bytes:
    x = 0
    for b in body:
        x ^= b
    return b"$" + body + b"*" + f"{x:02X}".encode() + b"\r\n"


PROFILE = load_refmag_profile(reference_profile("refmag"))
UTC = b"1797417748607"   # 2026-12-16, the reference's own clock, ms


def test_commands_and_a_data_frame():
    data = xor_frame(b"REF,41," + UTC + b",19976.34,-12.08,44992.98,21.50")
    pairs = [
        (b"$CMD,ID*6B\r\n", xor_frame(b"ID,FG-REF,SN77,2.0.1")),
        (b"$CMD,RATE,20*4A\r\n", xor_frame(b"ACK,RATE,20")),
        (b"$CMD,START*26\r\n", xor_frame(b"ACK,START") + data),
        (b"$CMD,STOP*7E\r\n", xor_frame(b"ACK,STOP")),
    ]
    with ScriptedDevice(pairs) as dev, Refmag(PROFILE, port=dev.path) as ref:
        ident = ref.identify()
        assert (ident.model, ident.serial, ident.firmware) == ("FG-REF", "SN77", "2.0.1")
        ref.set_rate(20)
        ref.start()
        (s,) = ref.collect(n=1)
        assert (s.seq, s.utc_ms) == (41, 1797417748607)
        assert s.field_nt == (19976.34, -12.08, 44992.98)
        assert s.temp_c == 21.5
        ref.stop()
    assert ref.stats.frames == 1 and ref.stats.checksum_errors == 0


def test_checksums_here_match_the_scripted_ones():
    # the literal command bytes above, computed by the protocol's rule
    assert xor_frame(b"CMD,ID") == b"$CMD,ID*6B\r\n"
    assert xor_frame(b"CMD,RATE,20") == b"$CMD,RATE,20*4A\r\n"
    assert xor_frame(b"CMD,START") == b"$CMD,START*26\r\n"
    assert xor_frame(b"CMD,STOP") == b"$CMD,STOP*7E\r\n"


@pytest.mark.parametrize("body", [
    b"REF,1," + UTC + b",100001,0,0,20",          # field beyond max_field_nt
    b"REF,1," + UTC + b",0,-1e6,0,20",
    b"REF,1," + UTC + b",0,0,1e400,20",           # not finite once parsed
    b"REF,1," + UTC + b",0,0,0,120",              # temperature beyond max_temp_c
    b"REF,1,12345,0,0,0,20",                      # a clock that was never set (1970)
    b"REF,1,9999999999999,0,0,0,20",              # year 2286
    b"REF,4294967296," + UTC + b",0,0,0,20",      # seq beyond 32 bits
])
def test_a_frame_out_of_range_is_counted_and_dropped(body):
    good = [xor_frame(b"REF,%d," % i + UTC + b",20000,0,45000,21") for i in (0, 2)]
    pairs = [(xor_frame(b"CMD,START"), xor_frame(b"ACK,START") + good[0] + xor_frame(body)
              + good[1])]
    with ScriptedDevice(pairs) as dev, Refmag(PROFILE, port=dev.path) as ref:
        ref.start()
        got = ref.collect(n=2)
    assert [s.seq for s in got] == [0, 2]
    assert ref.stats.out_of_range == 1
    assert ref.stats.lost_frames == 1        # the dropped frame leaves a gap in seq


@pytest.mark.parametrize("body", [
    b"REF,1," + UTC + b",0,0,0",                  # a value missing
    b"REF,1," + UTC + b",0,0,0,20,5",             # one too many
    b"REF,-1," + UTC + b",0,0,0,20",
    b"REF,1,1.5e12,0,0,0,20",
    b"REF,1," + UTC + b",0,zero,0,20",
    b"REF,1," + UTC + b",0,0,nan,20",             # no number a reference writes
    b"REF,1," + UTC + b",0,0,inf,20",
    b"REF,1," + UTC + b",20_000,0,0,20",          # Python's float() takes these; no
    b"REF,1," + UTC + b", 20000,0,0,20",          # reference sends them
    b"REF,1," + UTC + b",0,0,0,\xd9\xa1",           # an Arabic-Indic digit one
])
def test_a_malformed_frame_is_counted_and_dropped(body):
    good = xor_frame(b"REF,2," + UTC + b",20000,0,45000,21")
    pairs = [(xor_frame(b"CMD,START"), xor_frame(b"ACK,START") + xor_frame(body) + good)]
    with ScriptedDevice(pairs) as dev, Refmag(PROFILE, port=dev.path) as ref:
        ref.start()
        (s,) = ref.collect(n=1)
    assert s.seq == 2 and ref.stats.malformed == 1


def test_frames_only_out_of_range_are_a_typed_fault():
    prof = dataclasses.replace(PROFILE, silence_timeout_s=0.3)
    bad = b"".join(xor_frame(b"REF,%d," % i + UTC + b",0,0,250000,21") for i in range(5))
    pairs = [(xor_frame(b"CMD,START"), xor_frame(b"ACK,START") + bad)]
    with ScriptedDevice(pairs) as dev, Refmag(prof, port=dev.path) as ref:
        ref.start()
        with pytest.raises(RefmagOutOfRange, match="5 frames out of range"):
            ref.collect(n=1, timeout=5)


def test_a_rate_outside_the_protocol_is_refused_before_sending():
    with ScriptedDevice([]) as dev, Refmag(PROFILE, port=dev.path) as ref:
        for bad in (0, 101):
            with pytest.raises(RefmagNak, match="outside 1..100 Hz"):
                ref.set_rate(bad)
        for bad in (2.5, True):  # a bool is not a number of Hz (True once sent rate 1)
            with pytest.raises(RefmagNak, match=r"not a whole number of Hz \(expected 1..100\)"):
                ref.set_rate(bad)


def test_a_nak_is_raised_with_its_reason():
    pairs = [(xor_frame(b"CMD,RATE,100"), xor_frame(b"NAK,RATE"))]
    with ScriptedDevice(pairs) as dev, Refmag(PROFILE, port=dev.path) as ref:
        with pytest.raises(RefmagNak) as err:
            ref.set_rate(100)
    assert err.value.reason == "RATE"


def test_an_id_with_a_comma_or_control_character_is_refused():
    pairs = [(xor_frame(b"CMD,ID"), xor_frame(b"ID,FG\x07REF,SN1,1.0"))]
    with ScriptedDevice(pairs) as dev, Refmag(PROFILE, port=dev.path) as ref:
        with pytest.raises(RefmagNak, match="model"):
            ref.identify()


def _edit(tmp_path, old, new):
    text = reference_profile("refmag").read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "ref.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


@pytest.mark.parametrize(("old", "new", "message"), [
    ("rate_hz = 10", "rate_hz = 200", "timing.rate_hz: expected an integer 1..100, got 200"),
    ("max_field_nt = 100000.0", "max_field_nt = -1.0", "range.max_field_nt: expected a number > 0"),
    ("max_temp_c = 85.0", "max_temp_c = -50.0", "range.max_temp_c: expected a number >= -40.0"),
    ("max_line = 256", "max_lines = 256", "framing.max_lines: unknown field"),
    ('kind = "refmag"', 'kind = "probe"', "device.kind: expected 'refmag', got 'probe'"),
])
def test_a_bad_profile_is_one_line_naming_file_line_and_field(tmp_path, old, new, message):
    path = _edit(tmp_path, old, new)
    with pytest.raises(ProfileError) as err:
        load_refmag_profile(path)
    text = str(err.value)
    assert text.startswith(str(path)) and message in text and "\n" not in text
    if "kind" not in old:
        lines = path.read_text(encoding="utf-8").splitlines()
        line = next(i for i, s in enumerate(lines, 1) if s.startswith(new.split(" ")[0] + " "))
        assert f"line {line}:" in text
