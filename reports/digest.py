"""SHA-256 of a certificate's content over its canonical JSON.

Canonical JSON: UTF-8, keys sorted, no whitespace (separators ``,`` and ``:``), floats as
Python's ``repr`` (the shortest decimal that reads back to the same double), non-ASCII
characters as themselves. The content digest covers the whole certificate except the
``digests.content`` field that holds it and ``digests.pdf_sha256`` (the PDF shows the
content digest, so its own digest can only be taken after; the register records it).
Every number in a certificate has already been rounded (reports.numbers), so parsing and
re-serialising a certificate gives the same bytes.
"""

from __future__ import annotations

import copy
import hashlib
import json
from collections.abc import Mapping
from typing import Any

# digests fields outside the content digest (see the module docstring)
UNSEALED = ("content", "pdf_sha256")


def canonical_json(data: Any) -> bytes:
    """The canonical bytes of a JSON value (see the module docstring)."""
    return json.dumps(
        data, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    ).encode("utf-8")


def sha256_hex(data: bytes) -> str:
    """Lower-case hex SHA-256."""
    return hashlib.sha256(data).hexdigest()


def content_digest(cert: Mapping[str, Any]) -> str:
    """SHA-256 of the certificate without its ``digests.content`` and ``pdf_sha256``."""
    body = copy.deepcopy(dict(cert))
    digests = dict(body.get("digests", {}))
    for k in UNSEALED:
        digests.pop(k, None)
    body["digests"] = digests
    return sha256_hex(canonical_json(body))


def seal(cert: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of the certificate with ``digests.content`` set."""
    out = copy.deepcopy(dict(cert))
    out.setdefault("digests", {})
    out["digests"]["content"] = content_digest(out)
    return out


def short(hexdigest: str) -> str:
    """The first 16 hex digits, grouped in fours, for page footers."""
    h = hexdigest[:16]
    return " ".join(h[i : i + 4] for i in range(0, 16, 4))
