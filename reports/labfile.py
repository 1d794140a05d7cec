"""The lab file: what a certificate needs that no session records.

    [lab]              name, address, code (certificate-number prefix), accreditation
    [certificate]      authoriser, customer, customer_address, template (path, relative
                       to this file), specification_source
    [turntable]        model, serial, axis_accuracy_deg, calibration
    [field_reference]  description, calibration

Every error names the file, the line of the key (when it is written) and what was expected.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

from reports.errors import ReportInputError

_KNOWN: dict[str, dict[str, type | tuple[type, ...]]] = {
    "lab": {"name": str, "address": str, "code": str, "accreditation": str},
    "certificate": {"authoriser": str, "customer": str, "customer_address": str,
                    "template": str, "specification_source": str},
    "turntable": {"model": str, "serial": str, "axis_accuracy_deg": (int, float),
                  "calibration": str},
    "field_reference": {"description": str, "calibration": str},
}
_REQUIRED = (("lab", "name"), ("lab", "address"), ("lab", "code"))


def _line(text: str, table: str, key: str | None) -> str:
    current = None
    for no, line in enumerate(text.splitlines(), start=1):
        m = re.match(r"^\s*\[\s*([A-Za-z0-9_\-]+)\s*\]", line)
        if m:
            current = m.group(1)
            if key is None and current == table:
                return f":{no}"
            continue
        if key is not None and current == table and re.match(rf"^\s*{re.escape(key)}\s*=", line):
            return f":{no}"
    return ""


def parse(text: str, source: str | Path) -> dict[str, Any]:
    """Validate lab-file text; returns {table: {key: value}} with template made absolute."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ReportInputError(f"{source}: not valid TOML ({exc})") from None
    for table, value in data.items():
        if table not in _KNOWN:
            raise ReportInputError(
                f"{source}{_line(text, table, None)}: unknown table [{table}] "
                f"(expected one of {', '.join(_KNOWN)})"
            )
        if not isinstance(value, dict):
            raise ReportInputError(f"{source}: {table} must be a table [{table}]")
        for key, v in value.items():
            where = f"{source}{_line(text, table, key)}: {table}.{key}"
            typ = _KNOWN[table].get(key)
            if typ is None:
                raise ReportInputError(
                    f"{where}: unknown key (expected one of {', '.join(_KNOWN[table])})"
                )
            if isinstance(v, bool) or not isinstance(v, typ):
                want = "a number" if typ is not str else "text"
                raise ReportInputError(f"{where}: expected {want}, got {v!r}")
            if isinstance(v, str) and not v.strip():
                raise ReportInputError(f"{where}: must not be empty")
    for table, key in _REQUIRED:
        if key not in data.get(table, {}):
            raise ReportInputError(f"{source}: {table}.{key} is missing (required in a lab file)")
    acc = data.get("turntable", {}).get("axis_accuracy_deg")
    if acc is not None and not 0 < acc < 1:
        raise ReportInputError(
            f"{source}{_line(text, 'turntable', 'axis_accuracy_deg')}: "
            f"turntable.axis_accuracy_deg: expected an accuracy in degrees, > 0 and < 1"
        )
    tpl = data.get("certificate", {}).get("template")
    if tpl is not None:
        p = Path(tpl)
        if not p.is_absolute():
            p = Path(source).resolve().parent / p
        data["certificate"]["template"] = str(p)
    return data


def load(path: str | Path) -> dict[str, Any]:
    """Read and validate a lab file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ReportInputError(f"{path}: cannot read the lab file ({exc.strerror})") from None
    return parse(text, path)
