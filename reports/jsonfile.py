"""Certificate JSON text and files, validated against the schema of the version they state
(certificate-v2.json for new ones, certificate-v1.json for those issued before; files are
written by procedures.certify through procedures.outputs, atomically)."""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema

from reports.errors import SchemaError

#: schema version -> the schema file shipped in reports/schema/
SCHEMA_FILES = {1: "schema/certificate-v1.json", 2: "schema/certificate-v2.json"}
#: the version new certificates are written in (reports.content builds it)
CURRENT = max(SCHEMA_FILES)


@cache
def schema(version: int = CURRENT) -> dict[str, Any]:
    """The certificate JSON Schema (draft 2020-12) of one version, from reports/schema/."""
    text = resources.files("reports").joinpath(SCHEMA_FILES[version]).read_text("utf-8")
    data: dict[str, Any] = json.loads(text)
    return data


def schema_ids() -> tuple[str, ...]:
    """The ``$id`` of every certificate schema version (a file naming one is a certificate)."""
    return tuple(str(schema(v)["$id"]) for v in SCHEMA_FILES)


def _where(err: jsonschema.ValidationError) -> str:
    path = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err.absolute_path)
    return path.lstrip(".") or "(top level)"


def version_of(cert: dict[str, Any], source: str = "certificate") -> int:
    """The schema version a certificate states (one-line SchemaError if none we read)."""
    v = cert.get("schema_version")
    if isinstance(v, bool) or not isinstance(v, int) or v not in SCHEMA_FILES:
        known = ", ".join(map(str, SCHEMA_FILES))
        raise SchemaError(f"{source}: field 'schema_version': {v!r} is not a certificate "
                          f"schema version this magbench reads ({known})")
    return v


def validate(cert: dict[str, Any], source: str = "certificate") -> None:
    """Raise SchemaError naming the field of the first schema violation (against the
    schema of the version the certificate states)."""
    version = version_of(cert, source)
    validator = jsonschema.Draft202012Validator(schema(version))
    errors = sorted(validator.iter_errors(cert), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        raise SchemaError(f"{source}: field '{_where(e)}': {e.message} "
                          f"(schema certificate-v{version})")


def dumps(cert: dict[str, Any]) -> str:
    """The certificate as indented, human-readable JSON text."""
    return json.dumps(cert, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


def load(path: Path) -> dict[str, Any]:
    """Read and validate a certificate JSON file; errors name the file, line or field."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise SchemaError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise SchemaError(
            f"{path}: line {line}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
            f"{exc.start}); a certificate JSON is UTF-8"
        ) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SchemaError(
            f"{path}: line {exc.lineno}, column {exc.colno}: not valid JSON ({exc.msg})"
        ) from None
    except RecursionError:
        raise SchemaError(f"{path}: not a certificate (JSON nested too deeply)") from None
    if not isinstance(data, dict):
        kind = type(data).__name__
        raise SchemaError(f"{path}: expected a JSON object (a certificate), got {kind}")
    validate(data, str(path))
    return data
