"""Coefficient exports for a tool's firmware: a C header and a plain coefficient file.

Both write each coefficient as the certificate's own string (reports.numbers), so the
header, the coefficient file, the JSON and the PDF agree character for character.
Identifiers (serial, model, firmware, number) are escaped wherever they are written, so
whatever a probe or a store holds yields one line per record and a header that compiles.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from typing import Any

from reports import numbers

FORMAT_VERSION = 1
_TRIADS = (("magnetometer", "MAG"), ("accelerometer", "ACC"))


def _c_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\?':  # '?' too: "??/" is a trigraph (a backslash) in strict C
            out.append("\\" + ch)
        elif " " <= ch <= "~":
            out.append(ch)
        else:  # anything else as UTF-8 octal escapes, which every C compiler takes
            out.extend(f"\\{b:03o}" for b in ch.encode("utf-8"))
    return '"' + "".join(out) + '"'


def _c_float(x: float) -> str:
    return numbers.text(x) + "f"


def _c_comment(s: str) -> str:
    """Text inside a one-line ``/* */`` comment: control characters as JSON escapes (a
    newline would start a line of its own), no comment delimiters, no trigraphs."""
    text = json.dumps(s, ensure_ascii=False)[1:-1]
    while True:  # until none is left: "???" -> "? ??" still holds a "??" after one pass
        safe = text.replace("*/", "* /").replace("/*", "/ *").replace("??", "? ?")
        if safe == text:
            return safe
        text = safe


def _guard(serial: str) -> str:
    return "MAGBENCH_CAL_" + re.sub(r"[^A-Za-z0-9]", "_", serial).upper() + "_H"


def c_header(cert: Mapping[str, Any]) -> str:
    """A self-contained C header with M and o of each triad (``v = M (raw - o)``)."""
    c = cert["certificate"]
    item = cert["item"]
    dig = cert["digests"]
    guard = _guard(item["serial"])
    lines = [
        f"/* magbench calibration coefficients, format {FORMAT_VERSION}.",
        f" * Certificate {_c_comment(c['number'])}, issued {_c_comment(c['issued'])}.",
        f" * Probe {_c_comment(item['model'])}, serial {_c_comment(item['serial'])}, "
        f"firmware {_c_comment(item['firmware'])}.",
        " * Correction applied by the tool: v = M (raw - o); magnetometer in nT,",
        " * accelerometer in m/s^2. Generated; do not edit (the certificate's digest covers",
        " * these values). */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"#define MAGBENCH_CAL_FORMAT {FORMAT_VERSION}",
        f"static const char CAL_SERIAL[] = {_c_string(item['serial'])};",
        f"static const char CAL_MODEL[] = {_c_string(item['model'])};",
        f"static const char CAL_CERTIFICATE[] = {_c_string(c['number'])};",
        f"static const char CAL_CONTENT_SHA256[] = {_c_string(dig['content'])};",
        f"static const char CAL_RAW_DATA_SHA256[] = {_c_string(dig['raw_data'])};",
    ]
    for key, prefix in _TRIADS:
        t = cert["results"].get(key)
        if t is None:
            continue
        rows = ",\n    ".join(
            "{" + ", ".join(_c_float(x) for x in row) + "}" for row in t["matrix"]
        )
        lines += [
            "",
            f"/* {key}: correction matrix M (row-major) and offset o ({t['raw_unit']}) */",
            f"static const float {prefix}_M[3][3] = {{\n    {rows}\n}};",
            f"static const float {prefix}_O[3] = "
            f"{{{', '.join(_c_float(x) for x in t['offset_vector'])}}};",
        ]
    lines += ["", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


# printable ASCII without spaces; fullmatch, as "$" would let a final newline through
_BARE = re.compile(r"[!-~]+")


def text_value(s: str) -> str:
    """An identifier in the coefficient file: as it is when plain printable ASCII without
    spaces, quotes, backslashes or '#'; otherwise a JSON string literal ("..." with \\n,
    \\", \\uXXXX escapes), so a value is always one token on its own line."""
    if _BARE.fullmatch(s) and not any(c in s for c in '"\\#'):
        return s
    return json.dumps(s)


def _values(xs: Sequence[float]) -> str:
    return " ".join(numbers.text(x) for x in xs)


def coefficient_file(cert: Mapping[str, Any]) -> str:
    """A plain text file: one ``key value...`` line each, ``#`` comments; M row-major."""
    c = cert["certificate"]
    item = cert["item"]
    dig = cert["digests"]
    lines = [
        f"# magbench coefficients, format {FORMAT_VERSION}: v = M (raw - o), M row-major",
        f"format {FORMAT_VERSION}",
        f"certificate {text_value(c['number'])}",
        f"model {text_value(item['model'])}",
        f"serial {text_value(item['serial'])}",
        f"content_sha256 {dig['content']}",
        f"raw_data_sha256 {dig['raw_data']}",
    ]
    for key, prefix in _TRIADS:
        t = cert["results"].get(key)
        if t is None:
            continue
        lines.append(f"{prefix.lower()}_M {_values([x for row in t['matrix'] for x in row])}")
        lines.append(f"{prefix.lower()}_o {_values(t['offset_vector'])}")
    return "\n".join(lines) + "\n"
