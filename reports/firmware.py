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
#: the format of a thermal calibration's files: they add the polynomial coefficients and the
#: validity range (a reader of format 1 would apply the T_ref constants everywhere)
THERMAL_FORMAT_VERSION = 2
_TRIADS = (("magnetometer", "MAG"), ("accelerometer", "ACC"))
#: element names of the 12 model numbers, in the firmware tables' row order
ELEMENTS = tuple(f"K_{a}{b}" for a in "xyz" for b in "xyz") + tuple(f"offset_{a}" for a in "xyz")
#: what the C function returns (documented in docs/firmware.md)
CAL_OK = 0
CAL_OUT_OF_RANGE = 1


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
    thermal = cert.get("temperature")
    fmt = FORMAT_VERSION if thermal is None else THERMAL_FORMAT_VERSION
    lines = [
        f"/* magbench calibration coefficients, format {fmt}.",
        f" * Certificate {_c_comment(c['number'])}, issued {_c_comment(c['issued'])}.",
        f" * Probe {_c_comment(item['model'])}, serial {_c_comment(item['serial'])}, "
        f"firmware {_c_comment(item['firmware'])}.",
        " * Correction applied by the tool: v = M (raw - o); magnetometer in nT,",
        " * accelerometer in m/s^2. Generated; do not edit (the certificate's digest covers",
        " * these values). */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"#define MAGBENCH_CAL_FORMAT {fmt}",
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
    if thermal is not None:
        lines += _c_thermal(cert, thermal)
    lines += ["", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def poly_table(triad: Mapping[str, Any]) -> list[list[float]]:
    """A thermal triad's coefficients as a 12 x (highest power + 1) table: row e is the
    model number ELEMENTS[e] (K row-major, then o), column p the coefficient of dT^p (0
    where that element's degree is lower)."""
    coefs = triad["coefficients"]
    width = 1 + max(int(c["power"]) for c in coefs)
    table = [[0.0] * width for _ in ELEMENTS]
    for c in coefs:
        table[ELEMENTS.index(c["element"])][int(c["power"])] = c["value"]
    return table


def _constant(triad: Mapping[str, Any]) -> bool:
    return all(int(d) == 0 for d in triad["degrees"].values())


def _c_thermal(cert: Mapping[str, Any], th: Mapping[str, Any]) -> list[str]:
    """The temperature model and the function that applies it, as calibration.correct does:
    K(T), o(T) evaluated at the reading's temperature, then v = K(T)^-1 (raw - o(T)); a
    triad whose degrees are all 0 applies its M and o as stored."""
    lo, hi = th["valid_c"]["min"], th["valid_c"]["max"]
    out = [
        "",
        "/* Temperature model: each element of K and o in raw = K v + o is a polynomial in",
        " * dT = T - CAL_T_REF_C of the probe's own temperature reading (deg C). The validity",
        " * range is the certificate's, exactly (double literals). */",
        f"#define CAL_T_REF_C {numbers.text(th['t_ref_c'])}",
        f"static const double CAL_T_MIN_C = {numbers.text(lo)};",
        f"static const double CAL_T_MAX_C = {numbers.text(hi)};",
        f"#define CAL_OK {CAL_OK}",
        f"#define CAL_OUT_OF_RANGE {CAL_OUT_OF_RANGE} /* temperature outside the validity "
        "range (or NaN): the vector is still corrected, by extrapolation */",
    ]
    present = []
    for key, prefix in _TRIADS:
        t = th["triads"].get(key)
        if t is None:
            continue
        present.append((key, prefix))
        table = poly_table(t)
        width = len(table[0])
        rows = ",\n    ".join("{" + ", ".join(_c_float(x) for x in row) + "}" for row in table)
        names = ", ".join(ELEMENTS)
        out += [
            "",
            f"/* {key}: degrees offset {t['degrees']['offset']}, sensitivity "
            f"{t['degrees']['sensitivity']}, misalignment {t['degrees']['misalignment']};",
            f" * {prefix}_POLY[e][p]: coefficient of dT^p in element e ({names}) */",
            f"#define {prefix}_THERMAL {0 if _constant(t) else 1}",
            f"#define {prefix}_POLY_POWERS {width}",
            f"static const float {prefix}_POLY[12][{prefix}_POLY_POWERS] = {{\n    {rows}\n}};",
        ]
    out += [
        "",
        "static inline int cal_in_range(double temp_c)",
        "{",
        "    return temp_c >= CAL_T_MIN_C && temp_c <= CAL_T_MAX_C;",
        "}",
        "",
        "/* v = K^-1 (raw - o) with K(dT), o(dT) from a polynomial table (Cramer's rule). */",
        "static inline void cal_solve_poly_(const float *poly, int powers, double dt,",
        "                                   const double raw[3], double v[3])",
        "{",
        "    double e[12], r[3], det;",
        "    int i, p;",
        "    for (i = 0; i < 12; i++) {",
        "        double sum = 0.0, x = 1.0;",
        "        for (p = 0; p < powers; p++) {",
        "            sum += (double)poly[i * powers + p] * x;",
        "            x *= dt;",
        "        }",
        "        e[i] = sum;",
        "    }",
        "    for (i = 0; i < 3; i++)",
        "        r[i] = raw[i] - e[9 + i];",
        "    det = e[0] * (e[4] * e[8] - e[5] * e[7]) - e[1] * (e[3] * e[8] - e[5] * e[6])",
        "        + e[2] * (e[3] * e[7] - e[4] * e[6]);",
        "    v[0] = (r[0] * (e[4] * e[8] - e[5] * e[7]) - e[1] * (r[1] * e[8] - e[5] * r[2])",
        "        + e[2] * (r[1] * e[7] - e[4] * r[2])) / det;",
        "    v[1] = (e[0] * (r[1] * e[8] - e[5] * r[2]) - r[0] * (e[3] * e[8] - e[5] * e[6])",
        "        + e[2] * (e[3] * r[2] - r[1] * e[6])) / det;",
        "    v[2] = (e[0] * (e[4] * r[2] - r[1] * e[7]) - e[1] * (e[3] * r[2] - r[1] * e[6])",
        "        + r[0] * (e[3] * e[7] - e[4] * e[6])) / det;",
        "}",
        "",
        "/* v = M (raw - o) with the stored M and o (a triad without temperature terms). */",
        "static inline void cal_apply_matrix_(const float M[3][3], const float o[3],",
        "                                     const double raw[3], double v[3])",
        "{",
        "    int i;",
        "    for (i = 0; i < 3; i++)",
        "        v[i] = M[i][0] * (raw[0] - o[0]) + M[i][1] * (raw[1] - o[1])",
        "            + M[i][2] * (raw[2] - o[2]);",
        "}",
    ]
    for key, prefix in present:
        fn = f"cal_correct_{prefix.lower()}"
        apply = (f"cal_apply_matrix_({prefix}_M, {prefix}_O, raw, v);"
                 if _constant(th["triads"][key]) else
                 f"cal_solve_poly_(&{prefix}_POLY[0][0], {prefix}_POLY_POWERS, "
                 "temp_c - CAL_T_REF_C, raw, v);")
        out += [
            "",
            f"/* Corrected {key} vector v ({cert['results'][key]['unit']}, case frame) from "
            f"one raw reading at the probe",
            " * temperature temp_c (deg C). Returns CAL_OK, or CAL_OUT_OF_RANGE outside the",
            " * validity range (magbench correct's out_of_range flag). */",
            f"static inline int {fn}(double temp_c, const double raw[3], double v[3])",
            "{",
            f"    {apply}",
            "    return cal_in_range(temp_c) ? CAL_OK : CAL_OUT_OF_RANGE;",
            "}",
        ]
    return out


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
    thermal = cert.get("temperature")
    fmt = FORMAT_VERSION if thermal is None else THERMAL_FORMAT_VERSION
    lines = [
        f"# magbench coefficients, format {fmt}: v = M (raw - o), M row-major",
        f"format {fmt}",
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
    if thermal is not None:
        lines += [
            "# temperature model: each element of K and o (raw = K v + o) a polynomial in",
            "# dT = T - t_ref_c; *_poly: 12 rows (" + " ".join(ELEMENTS) + ") of *_poly_powers",
            "# coefficients (dT^0 first), row after row; v = K(T)^-1 (raw - o(T))",
            f"t_ref_c {numbers.text(thermal['t_ref_c'])}",
            f"valid_c {_values([thermal['valid_c']['min'], thermal['valid_c']['max']])}",
        ]
        for key, prefix in _TRIADS:
            t = thermal["triads"].get(key)
            if t is None:
                continue
            table = poly_table(t)
            p = prefix.lower()
            lines.append(f"{p}_degrees {t['degrees']['offset']} {t['degrees']['sensitivity']} "
                         f"{t['degrees']['misalignment']}")
            lines.append(f"{p}_poly_powers {len(table[0])}")
            lines.append(f"{p}_poly {_values([x for row in table for x in row])}")
    return "\n".join(lines) + "\n"
