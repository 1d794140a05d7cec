"""Angle values <-> pairs of 16-bit Modbus registers, as a profile says (float32 or
scaled int32, high or low word first)."""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Literal

Encoding = Literal["float32", "int32"]
WordOrder = Literal["big", "little"]


def encode_angle(value_deg: float, encoding: Encoding, word_order: WordOrder,
                 scale: float = 1.0) -> list[int]:
    """Two registers holding `value_deg` in the given encoding and word order."""
    if encoding == "float32":
        raw = struct.pack(">f", value_deg)
    else:
        counts = round(value_deg * scale)
        if not -(2**31) <= counts < 2**31:
            raise ValueError(f"{value_deg} deg does not fit an int32 at scale {scale}")
        raw = struct.pack(">i", counts)
    hi, lo = struct.unpack(">HH", raw)
    return [hi, lo] if word_order == "big" else [lo, hi]


def decode_angle(words: Sequence[int], encoding: Encoding, word_order: WordOrder,
                 scale: float = 1.0) -> float:
    """The angle in degrees held by two registers."""
    if len(words) != 2:
        raise ValueError(f"an angle takes 2 registers, got {len(words)}")
    hi, lo = (words[0], words[1]) if word_order == "big" else (words[1], words[0])
    raw = struct.pack(">HH", hi & 0xFFFF, lo & 0xFFFF)
    if encoding == "float32":
        return float(struct.unpack(">f", raw)[0])
    return struct.unpack(">i", raw)[0] / scale


def bit(word: int, n: int) -> bool:
    """Bit `n` of a register."""
    return bool((word >> n) & 1)
