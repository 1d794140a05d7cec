"""The Modbus transport block ([transport]) of the turntable and the chamber profiles: one
parser, so every mistake in it reads the same in both, and each profile keeps the values
it gives. The messages are pinned here word for word (file, line, field, expectation)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from drivers.errors import ProfileError
from drivers.profiles import load_chamber_profile, load_turntable_profile, reference_profile

LOADERS = {"turntable": load_turntable_profile, "chamber": load_chamber_profile}

# (transport, what is replaced, by what, the message after "<path>: line N: ")
MISTAKES = [
    ("tcp", r'type = "tcp"', 'type = "udp"', "transport.type: expected one of 'tcp', 'rtu', "
     "got 'udp'"),
    ("tcp", r'host = "127.0.0.1"', "host = 5", "transport.host: expected a string, got 5"),
    ("tcp", r"port = \d+", "port = 70000", "transport.port: expected an integer 0..65535, "
     "got 70000"),
    ("tcp", r"port = \d+", "port = true", "transport.port: expected an integer 0..65535, "
     "got True"),
    ("tcp", r"device_id = \d+", "device_id = 300", "transport.device_id: expected an integer "
     "0..247, got 300"),
    ("rtu", r'serial_port = "[^"]+"', "serial_port = 1", "transport.serial_port: expected a "
     "string, got 1"),
    ("rtu", r"baud = \d+", "baud = 0", "transport.baud: expected an integer > 0, got 0"),
    ("rtu", r'parity = "N"', 'parity = "X"', "transport.parity: expected one of 'N', 'E', "
     "'O', got 'X'"),
    ("rtu", r"stopbits = 1", "stopbits = 3", "transport.stopbits: expected one of 1, 2, "
     "got 3"),
    ("rtu", r"bytesize = 8", "bytesize = 9", "transport.bytesize: expected one of 7, 8, "
     "got 9"),
    ("rtu", r"device_id = \d+", 'device_id = "1"', "transport.device_id: expected an integer "
     "0..247, got '1'"),
    ("rtu", r"\nbaud = \d+", "\nbaud = 9600\nflow = 1", "transport.flow: unknown field; "
     "expected one of baud, bytesize, device_id, host, parity, port, serial_port, stopbits, "
     "type"),
]


@pytest.mark.parametrize("device", sorted(LOADERS))
@pytest.mark.parametrize(("transport", "old", "new", "said"), MISTAKES,
                         ids=[f"{m[0]}-{m[2]}" for m in MISTAKES])
def test_a_transport_mistake_reads_the_same_in_both_profiles(tmp_path, device, transport,
                                                              old, new, said):
    text = Path(reference_profile(f"{device}-{transport}")).read_text()
    bad, n = re.subn(old, new, text, count=1)
    assert n == 1, (device, old)
    path = tmp_path / f"{device}.toml"
    path.write_text(bad)
    with pytest.raises(ProfileError) as err:
        LOADERS[device](path)
    msg = str(err.value)
    assert re.fullmatch(rf"{re.escape(str(path))}: (line \d+: )?{re.escape(said)}", msg), msg


@pytest.mark.parametrize("device", sorted(LOADERS))
def test_a_missing_transport_key_reads_the_same(tmp_path, device):
    text = Path(reference_profile(f"{device}-tcp")).read_text()
    path = tmp_path / f"{device}.toml"
    path.write_text(re.sub(r"\nhost = .*", "", text, count=1))
    with pytest.raises(ProfileError, match=r"transport\.host: missing; expected a string$"):
        LOADERS[device](path)


@pytest.mark.parametrize("device", sorted(LOADERS))
def test_both_profiles_keep_every_transport_value(tmp_path, device):
    text = Path(reference_profile(f"{device}-rtu")).read_text()
    text = re.sub(r"baud = \d+", "baud = 38400", text)
    text = text.replace('parity = "N"', 'parity = "E"').replace("stopbits = 1", "stopbits = 2")
    text = re.sub(r"bytesize = 8", "bytesize = 7", text)
    text = re.sub(r"device_id = \d+", "device_id = 17", text)
    path = tmp_path / f"{device}.toml"
    path.write_text(text)
    p = LOADERS[device](path)
    assert (p.transport, p.host, p.port, p.baud, p.parity, p.stopbits, p.bytesize,
            p.device_id) == ("rtu", "", 0, 38400, "E", 2, 7, 17)
    assert p.serial_port.startswith("/dev/ttyUSB")
    tcp = LOADERS[device](reference_profile(f"{device}-tcp"))
    assert (tcp.transport, tcp.host, tcp.serial_port, tcp.baud) == ("tcp", "127.0.0.1", "", 0)
    assert (tcp.parity, tcp.stopbits, tcp.bytesize) == ("N", 1, 8)   # the defaults
