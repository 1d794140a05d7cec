"""The one rule for identifiers: unit serials, probe models and firmware, bench ids,
procedure names and attitude keys.

An identifier goes into the session store, certificates, CSV exports, the firmware
coefficients file and C header, and the digest's canonical text. A newline or separator in
one would inject lines or fields into those, so every entry point (the command line, the
probe's ID reply, bench and procedure files) refuses one that breaks the rule, and says
the rule. The drivers are the lowest layer that sees identifiers (from the wire), so the
rule lives here.
"""

from __future__ import annotations

import re

from drivers.errors import DriverError

MAX_LENGTH = 64
#: Letters, digits and a few marks that are no separator in any of the formats above.
_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+~-]*")
_CHAR = re.compile(r"[A-Za-z0-9._+~-]")
RULE = (f"1 to {MAX_LENGTH} characters: ASCII letters, digits and . _ + ~ -, starting "
        "with a letter or digit (no spaces, separators or line breaks)")


class IdentifierError(DriverError):
    """An identifier that breaks the rule (a user's mistake where it is typed)."""


def identifier_problem(text: str) -> str | None:
    """What is wrong with ``text`` as an identifier, or None if nothing is."""
    if not isinstance(text, str):
        return f"expected text, got {type(text).__name__}"
    if not text:
        return "empty"
    if len(text) > MAX_LENGTH:
        return f"{len(text)} characters long"
    if not _PATTERN.fullmatch(text):
        bad = next((c for c in text if not _CHAR.fullmatch(c)), None)
        return f"{bad!r} is not allowed" if bad is not None else f"starts with {text[0]!r}"
    return None


def check_identifier(text: str, what: str) -> str:
    """``text`` if it is a valid identifier; else IdentifierError naming ``what``."""
    problem = identifier_problem(text)
    if problem is not None:
        raise IdentifierError(f"{what}: {text!r} is not an identifier ({problem}); "
                              f"expected {RULE}")
    return text
