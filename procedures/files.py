"""TOML file reading with errors that name the file and line of the offending key.

tomllib reports syntax errors with line and column; for semantic errors (a wrong type,
a value out of range, an unknown key) the line is found by scanning the text for the
key inside its table, so a technician sees `bench.toml:12: field.dip_deg: ...`.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calibration.limits import Range
from drivers.identifiers import RULE, identifier_problem
from procedures.errors import ProceduresInputError

KeyPath = tuple[str | int, ...]

_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(r"^\s*((?:\"[^\"]*\"|'[^']*'|[A-Za-z0-9_\-]+)(?:\s*\.\s*(?:\"[^\"]*\"|'[^']*'|"
                  r"[A-Za-z0-9_\-]+))*)\s*=")
_TOML_POS = re.compile(r"\(at line (\d+), column (\d+)\)")


def _split_dotted(key: str) -> tuple[str, ...]:
    parts = re.findall(r"\"([^\"]*)\"|'([^']*)'|([A-Za-z0-9_\-]+)", key)
    return tuple(a or b or c for a, b, c in parts)


def line_of(text: str, path: KeyPath) -> int | None:
    """The 1-based line where a key path is written, or of its nearest written parent."""
    lines = text.splitlines()
    table: KeyPath = ()
    aot_count: dict[tuple[str, ...], int] = {}
    found: dict[KeyPath, int] = {}
    for no, line in enumerate(lines, start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        m = _HEADER.match(line)
        if m and not _KEY.match(line):
            names = _split_dotted(m.group(2))
            if m.group(1) == "[[":
                n = aot_count.get(names, -1) + 1
                aot_count[names] = n
                table = (*_with_indices(names[:-1], aot_count), names[-1], n)
            else:
                table = _with_indices(names, aot_count)
            found.setdefault(table, no)
            continue
        k = _KEY.match(line)
        if k:
            key = (*table, *_split_dotted(k.group(1)))
            found.setdefault(key, no)
    for cut in range(len(path), 0, -1):
        if path[:cut] in found:
            return found[path[:cut]]
    return None


def _with_indices(names: tuple[str, ...], aot_count: dict[tuple[str, ...], int]) -> KeyPath:
    """A table path with the current index inserted after every array-of-tables name."""
    out: list[str | int] = []
    for i in range(len(names)):
        out.append(names[i])
        if names[: i + 1] in aot_count:
            out.append(aot_count[names[: i + 1]])
    return tuple(out)


def dotted(path: KeyPath) -> str:
    """A key path as a person reads it: `attitudes[3].theta`; a quoted TOML key with a
    line break or other unprintable character is shown quoted, so a message stays one line."""
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
            continue
        name = p if p.isprintable() and p.strip() == p and p else repr(p)
        out += f".{name}" if out else name
    return out


@dataclass
class TomlDoc:
    """A parsed TOML file that can raise errors pointing at a key's line."""

    path: Path
    text: str
    data: dict[str, Any]

    @classmethod
    def load(cls, path: str | Path, text: str | None = None) -> TomlDoc:
        """Read and parse a TOML file; syntax errors name the file, line and column."""
        p = Path(path)
        if text is None:
            try:
                text = p.read_text(encoding="utf-8")
            except FileNotFoundError:
                raise ProceduresInputError(f"{p}: no such file") from None
            except (OSError, UnicodeDecodeError) as exc:
                raise ProceduresInputError(f"{p}: cannot read: {exc}") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            msg = str(exc)
            m = _TOML_POS.search(msg)
            where = f"{p}:{m.group(1)}:{m.group(2)}" if m else str(p)
            msg = _TOML_POS.sub("", msg).strip()
            raise ProceduresInputError(f"{where}: invalid TOML: {msg}") from None
        return cls(p, text, data)

    def error(self, path: KeyPath, message: str) -> ProceduresInputError:
        """An input error naming the file, the key's line and the key."""
        line = line_of(self.text, path)
        where = f"{self.path}:{line}" if line else str(self.path)
        key = dotted(path)
        return ProceduresInputError(f"{where}: {key}: {message}" if key else f"{where}: {message}")

    def node(self, path: KeyPath) -> Any:
        """The value at a key path (KeyError if absent)."""
        cur: Any = self.data
        for p in path:
            cur = cur[p]
        return cur

    def has(self, path: KeyPath) -> bool:
        """Whether a key path is present."""
        try:
            self.node(path)
        except (KeyError, IndexError, TypeError):
            return False
        return True

    def table(self, path: KeyPath, required: bool = True) -> dict[str, Any]:
        """A table at a key path (empty if absent and not required)."""
        if not self.has(path):
            if required:
                raise self.error(path[:-1], f"missing table [{dotted(path)}]")
            return {}
        value = self.node(path)
        if not isinstance(value, dict):
            raise self.error(path, "expected a table")
        return value

    def known(self, path: KeyPath, allowed: set[str] | frozenset[str]) -> None:
        """Refuse keys a table does not define (so a typo is not silently ignored)."""
        for k in self.table(path, required=False):
            if k not in allowed:
                raise self.error((*path, k), f"unknown key (expected one of: "
                                 f"{', '.join(sorted(allowed))})")

    def number(
        self,
        path: KeyPath,
        default: float | None = None,
        *,
        min: float | None = None,
        max: float | None = None,
        positive: bool = False,
        what: str = "a number",
    ) -> float:
        """A number at a key path, range-checked."""
        if not self.has(path):
            if default is None:
                raise self.error(path, f"missing; expected {what}")
            return default
        v = self.node(path)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.error(path, f"expected {what}, got {v!r}")
        v = float(v)
        if v != v or v in (float("inf"), float("-inf")):
            raise self.error(path, f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            raise self.error(path, f"expected a positive number, got {v:g}")
        if min is not None and v < min or max is not None and v > max:
            raise self.error(path, f"expected {what} from {min:g} to {max:g}, got {v:g}")
        return v

    def quantity(self, path: KeyPath, rng: Range, default: float | None = None) -> float:
        """A number at a key path inside a physical range (calibration.limits)."""
        if not self.has(path):
            if default is None:
                raise self.error(path, f"missing; expected {rng.expected()}")
            return default
        v = self.node(path)
        if isinstance(v, bool) or not isinstance(v, int | float) or not rng.contains(float(v)):
            raise self.error(path, f"expected {rng.expected()}, got {v!r}")
        return float(v)

    def integer(
        self, path: KeyPath, default: int | None = None, *, min: int = 1, max: int | None = None
    ) -> int:
        """An integer at a key path, at least `min` (and at most `max`)."""
        if not self.has(path):
            if default is None:
                raise self.error(path, "missing; expected an integer")
            return default
        v = self.node(path)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(path, f"expected an integer, got {v!r}")
        if v < min:
            raise self.error(path, f"expected an integer of at least {min}, got {v}")
        if max is not None and v > max:
            raise self.error(path, f"expected an integer from {min} to {max}, got {v}")
        return v

    def string(
        self, path: KeyPath, default: str | None = None, *, choices: tuple[str, ...] = ()
    ) -> str:
        """A string at a key path, optionally one of `choices`."""
        if not self.has(path):
            if default is None:
                raise self.error(path, "missing; expected a string")
            return default
        v = self.node(path)
        if not isinstance(v, str) or not v.strip():
            raise self.error(path, f"expected a non-empty string, got {v!r}")
        if choices and v not in choices:
            raise self.error(path, f"expected one of {', '.join(choices)}, got {v!r}")
        return v

    def identifier(self, path: KeyPath, default: str | None = None) -> str:
        """A string at a key path that follows the identifier rule (drivers.identifiers)."""
        if not self.has(path):
            if default is None:
                raise self.error(path, f"missing; expected an identifier ({RULE})")
            return default
        v = self.node(path)
        problem = identifier_problem(v)
        if problem is not None:
            raise self.error(path, f"{v!r} is not an identifier ({problem}); expected {RULE}")
        return str(v)

    def check(self, path: KeyPath, ok: bool | Callable[[], bool], message: str) -> None:
        """Raise an error at `path` unless `ok`."""
        if not (ok() if callable(ok) else ok):
            raise self.error(path, message)
