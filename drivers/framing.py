"""Probe frames on the wire: ASCII `$...*HH` lines (XOR checksum) and binary frames
(0xAA 0x55, length, payload, CRC-16/CCITT-FALSE), and a streaming parser that takes
chunks of bytes, resynchronises after garbage and counts what it had to throw away.

The parser works on whole chunks with bytes.find/split and struct, never per byte in
Python, so the reader thread stays cheap at 1000 frames/s.
"""

from __future__ import annotations

import binascii
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

SYNC = b"\xaa\x55"
BINARY_PAYLOAD = struct.Struct("<II7f")     # seq, t_ms, 7 float32
CRC = struct.Struct("<H")


def xor8(data: bytes) -> int:
    """XOR of every byte of `data` (the ASCII checksum)."""
    # Fold the bytes as one big integer: log2(n) C-level steps instead of n Python ones.
    n = len(data)
    if n == 0:
        return 0
    v = int.from_bytes(data, "little")
    width = n
    while width > 1:
        half = (width + 1) // 2
        v = (v & ((1 << (8 * half)) - 1)) ^ (v >> (8 * half))
        width = half
    return v & 0xFF


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final XOR)."""
    return binascii.crc_hqx(data, 0xFFFF)


def ascii_frame(body: str | bytes) -> bytes:
    """`$body*HH\\r\\n` for a body such as 'CMD,ID'."""
    raw = body.encode("ascii") if isinstance(body, str) else body
    return b"$" + raw + b"*" + b"%02X" % xor8(raw) + b"\r\n"


def binary_frame(seq: int, t_ms: int, values: Sequence[float]) -> bytes:
    """A binary data frame: sync, length, payload (seq, t_ms, 7 float32), CRC, all LE."""
    payload = BINARY_PAYLOAD.pack(seq & 0xFFFFFFFF, t_ms & 0xFFFFFFFF, *values)
    body = bytes([len(payload)]) + payload
    return SYNC + body + CRC.pack(crc16_ccitt_false(body))


def format_number(x: float) -> str:
    """Compact decimal form used by the simulator (enough digits for nT and m/s^2)."""
    return f"{x:.6g}" if abs(x) < 1e5 else f"{x:.1f}"


def data_line(seq: int, t_ms: int, values: Sequence[float]) -> bytes:
    """An ASCII data frame `$MAG,seq,t_ms,v1..v7*HH\\r\\n`."""
    body = f"MAG,{seq & 0xFFFFFFFF},{t_ms & 0xFFFFFFFF}," + ",".join(
        format_number(v) for v in values)
    return ascii_frame(body)


@dataclass
class ParsedData:
    """A data frame as parsed: seq, probe time, the 7 values in profile field order."""

    seq: int
    t_ms: int
    values: tuple[float, ...]


@dataclass
class ParseResult:
    """What one `feed` produced: data frames, other messages (e.g. 'ACK,START'), errors."""

    data: list[ParsedData] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)
    checksum_errors: int = 0
    garbage_bytes: int = 0
    #: frames intact on the wire whose values are not finite (nan, inf): dropped here, so
    #: the store never sees them; the gap in seq counts them as lost as well.
    bad_values: int = 0


class StreamParser:
    """Incremental parser for a probe's byte stream (ASCII lines, or binary frames mixed
    with ASCII command replies)."""

    def __init__(self, binary: bool = False, max_line: int = 256, n_values: int = 7) -> None:
        self.binary = binary
        self.max_line = max_line
        self.n_values = n_values
        self._buf = b""

    def reset(self) -> None:
        """Drop any partial frame (after a reconnect)."""
        self._buf = b""

    def feed(self, chunk: bytes) -> ParseResult:
        """Parse as much of the buffered stream as is complete."""
        res = ParseResult()
        buf = self._buf + chunk if self._buf else chunk
        if self.binary:
            self._buf = self._feed_binary(buf, res)
        else:
            self._buf = self._feed_ascii(buf, res)
        return res

    # --- ASCII ---------------------------------------------------------------------
    def _feed_ascii(self, buf: bytes, res: ParseResult) -> bytes:
        lines = buf.split(b"\r\n")
        rest = lines.pop()
        for line in lines:
            self._line(line, res)
        if len(rest) > self.max_line:       # no end of line in sight: garbage
            start = rest.rfind(b"$")
            cut = start if start > 0 and len(rest) - start <= self.max_line else len(rest)
            res.garbage_bytes += cut
            rest = rest[cut:]
        return rest

    def _line(self, line: bytes, res: ParseResult) -> None:
        start = line.rfind(b"$")
        if start < 0:
            res.garbage_bytes += len(line) + 2
            return
        if start:
            res.garbage_bytes += start      # noise before the frame start
            line = line[start:]
        star = len(line) - 3
        if star < 1 or line[star] != 0x2A or len(line) > self.max_line:   # '*'
            res.garbage_bytes += len(line) + 2
            return
        body = line[1:star]
        try:
            want = int(line[star + 1:], 16)
        except ValueError:
            res.garbage_bytes += len(line) + 2
            return
        if xor8(body) != want:
            res.checksum_errors += 1
            return
        if body.startswith(b"MAG,"):
            parts = body.split(b",")
            if len(parts) != 3 + self.n_values:
                res.garbage_bytes += len(line) + 2
                return
            try:
                values = tuple(map(float, parts[3:]))
                data = ParsedData(int(parts[1]), int(parts[2]), values)
            except ValueError:
                res.garbage_bytes += len(line) + 2
                return
            if all(map(math.isfinite, values)):
                res.data.append(data)
            else:
                res.bad_values += 1
            return
        res.messages.append(body.decode("ascii", "replace"))

    # --- binary --------------------------------------------------------------------
    def _feed_binary(self, buf: bytes, res: ParseResult) -> bytes:
        n_payload = BINARY_PAYLOAD.size
        size = 2 + 1 + n_payload + 2
        pos = 0
        end = len(buf)
        while pos < end:
            sync = buf.find(SYNC, pos)
            dollar = buf.find(b"$", pos, sync if sync >= 0 else end)
            if dollar >= 0:                 # an ASCII reply before the next binary frame
                eol = buf.find(b"\r\n", dollar, sync if sync >= 0 else end)
                if eol < 0 and sync >= 0:   # a stray '$' in garbage: skip to the sync
                    res.garbage_bytes += sync - pos
                    pos = sync
                    continue
                if eol < 0:
                    if end - dollar > self.max_line:
                        res.garbage_bytes += end - pos
                        return b""
                    res.garbage_bytes += dollar - pos
                    return buf[dollar:]
                res.garbage_bytes += dollar - pos
                self._line(buf[dollar:eol], res)
                pos = eol + 2
                continue
            if sync < 0:
                keep = 1 if buf.endswith(SYNC[:1]) else 0
                res.garbage_bytes += end - pos - keep
                return buf[end - keep:]
            res.garbage_bytes += sync - pos
            if end - sync < size:
                return buf[sync:]
            if buf[sync + 2] != n_payload:
                res.garbage_bytes += 1          # not a frame start after all: skip a byte
                pos = sync + 1
                continue
            body = buf[sync + 2:sync + 3 + n_payload]
            (crc,) = CRC.unpack_from(buf, sync + 3 + n_payload)
            if crc != crc16_ccitt_false(body):
                res.checksum_errors += 1
                pos = sync + 2                  # resync: look for the next sync after this one
                continue
            seq, t_ms, *vals = BINARY_PAYLOAD.unpack_from(body, 1)
            if all(map(math.isfinite, vals)):
                res.data.append(ParsedData(seq, t_ms, tuple(vals)))
            else:
                res.bad_values += 1
            pos = sync + size
        return b""
