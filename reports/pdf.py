"""Certificate PDF, typeset with typst from a template a lab may replace.

typst embeds its own fonts (Libertinus Serif, DejaVu Sans Mono) and system fonts are
ignored, so a certificate renders the same, offline, on every machine.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from datetime import datetime
from importlib import resources
from pathlib import Path
from typing import Any

import typst

from reports import numbers
from reports.errors import TemplateError


def default_template() -> Path:
    """The template shipped with magbench (reports/templates/certificate.typ)."""
    return Path(str(resources.files("reports").joinpath("templates/certificate.typ")))


def view(data: Any) -> Any:
    """The certificate with every number replaced by the one string it is shown as."""
    if isinstance(data, bool) or data is None or isinstance(data, str):
        return data
    if isinstance(data, int):
        return str(data)
    if isinstance(data, float):
        return numbers.text(data)
    if isinstance(data, Mapping):
        return {k: view(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [view(v) for v in data]
    raise TypeError(f"not JSON data: {type(data).__name__}")


def _timestamp(cert: Mapping[str, Any]) -> int | None:
    # The PDF's creation date is the issue date, so re-rendering gives the same file.
    try:
        return int(datetime.fromisoformat(cert["certificate"]["issued"]).timestamp())
    except (KeyError, ValueError, TypeError):
        return None


def _one_line(exc: typst.TypstError) -> str:
    # typst's diagnostic is multi-line; keep the message and its line:column.
    msg = str(getattr(exc, "message", "") or exc).strip().splitlines()[0]
    m = re.search(r"\.typ:(\d+):(\d+)", str(getattr(exc, "diagnostic", "")))
    return f"line {m.group(1)}, column {m.group(2)}: {msg}" if m else msg


def render(cert: Mapping[str, Any], template: Path | None = None) -> bytes:
    """The certificate as PDF bytes."""
    path = Path(template) if template is not None else default_template()
    if not path.is_file():
        raise TemplateError(f"{path}: certificate template not found")
    try:
        out = typst.compile(
            str(path),
            root=str(path.parent),
            sys_inputs={"cert": json.dumps(view(cert), ensure_ascii=False)},
            ignore_system_fonts=True,
            timestamp=_timestamp(cert),
        )
    except typst.TypstError as exc:
        raise TemplateError(f"{path}: template does not compile: {_one_line(exc)}") from None
    assert isinstance(out, bytes)
    return out
