"""Values <-> 16-bit Modbus registers, as a profile says: float32 or scaled int32 in two
registers (high or low word first), or a scaled signed int16 in one."""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Literal

Encoding = Literal["float32", "int32"]
ValueEncoding = Literal["float32", "int32", "int16"]
WordOrder = Literal["big", "little"]

# registers each encoding takes
WIDTH: dict[str, int] = {"float32": 2, "int32": 2, "int16": 1}


def encode_value(value: float, encoding: ValueEncoding, word_order: WordOrder = "big",
                 scale: float = 1.0) -> list[int]:
    """The registers holding `value` (scaled by `scale` counts per unit when an integer)."""
    if encoding == "float32":
        raw = struct.pack(">f", value)
    else:
        counts = round(value * scale)
        bits = 16 if encoding == "int16" else 32
        if not -(2 ** (bits - 1)) <= counts < 2 ** (bits - 1):
            raise ValueError(f"{value} does not fit an {encoding} at scale {scale}")
        if encoding == "int16":
            return [counts & 0xFFFF]
        raw = struct.pack(">i", counts)
    hi, lo = struct.unpack(">HH", raw)
    return [hi, lo] if word_order == "big" else [lo, hi]


def decode_value(words: Sequence[int], encoding: ValueEncoding, word_order: WordOrder = "big",
                 scale: float = 1.0) -> float:
    """The value held by one (int16) or two (float32, int32) registers."""
    if len(words) != WIDTH[encoding]:
        raise ValueError(f"an {encoding} takes {WIDTH[encoding]} registers, got {len(words)}")
    if encoding == "int16":
        return struct.unpack(">h", struct.pack(">H", words[0] & 0xFFFF))[0] / scale
    hi, lo = (words[0], words[1]) if word_order == "big" else (words[1], words[0])
    raw = struct.pack(">HH", hi & 0xFFFF, lo & 0xFFFF)
    if encoding == "float32":
        return float(struct.unpack(">f", raw)[0])
    return struct.unpack(">i", raw)[0] / scale


def encode_angle(value_deg: float, encoding: Encoding, word_order: WordOrder,
                 scale: float = 1.0) -> list[int]:
    """Two registers holding `value_deg` in the given encoding and word order."""
    try:
        return encode_value(value_deg, encoding, word_order, scale)
    except ValueError:
        raise ValueError(f"{value_deg} deg does not fit an int32 at scale {scale}") from None


def decode_angle(words: Sequence[int], encoding: Encoding, word_order: WordOrder,
                 scale: float = 1.0) -> float:
    """The angle in degrees held by two registers."""
    if len(words) != 2:
        raise ValueError(f"an angle takes 2 registers, got {len(words)}")
    return decode_value(words, encoding, word_order, scale)


def bit(word: int, n: int) -> bool:
    """Bit `n` of a register."""
    return bool((word >> n) & 1)
