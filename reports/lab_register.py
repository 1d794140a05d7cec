"""The lab-wide certificate register: the lab's PostgreSQL database hands out the numbers.

Every bench whose session store is the lab database takes its certificate numbers here,
so two benches never issue the same number. The tables are created by the store's
migrations (procedures.store.pg_schema, version 4) and are append-only by triggers:
`certificate_numbers` holds each reservation, `certificate_issued` the issue of a reserved
number (the reserved -> issued transition is that INSERT, never an UPDATE).

A number is reserved in one transaction holding a transaction-level advisory lock keyed by
the lab code: benches reserving at once are served one after the other, each reading the
lab's MAX(seq) only once the one before it has committed, so the numbers are consecutive;
the primary key (lab, seq) refuses a duplicate even from a client that skipped the lock.
A void reservation stays in the table and MAX(seq) + 1 never hands it out again. The lock
needs no privilege beyond INSERT and SELECT (FOR UPDATE would need UPDATE on a table no
bench role may change).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import psycopg
from psycopg import errors as pgerrors

from reports.errors import RegisterError
from reports.register import Entry, Issued, Register, check_lab_code, format_number

# The first key of the register's advisory lock ('magr'; the store's are 'magb'); the
# second is hashtext(lab): two labs sharing a hash only wait for each other.
_LOCK_CLASS = 0x6D616772

_SELECT = ("SELECT n.number, n.session, n.fit_revision, i.content_sha256, i.issued_at, "
           "i.pdf_sha256 FROM certificate_issued i "
           "JOIN certificate_numbers n ON n.number = i.number ")
# What db copy brought from benches' register files (the same columns)
_SELECT_IMPORTED = (
    "SELECT n.number, n.session, n.fit_revision, i.content_sha256, i.issued_at, "
    "i.pdf_sha256 FROM certificate_imported_issued i JOIN certificate_imported n "
    "ON n.number = i.number AND n.session = i.session ")


@dataclass(frozen=True)
class Imported:
    """What `import_entries` added: numbers and issue records new to the lab register."""

    numbers: int
    issued: int
    already_there: int


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _issued(row: tuple[Any, ...]) -> Issued:
    return Issued(str(row[0]), str(row[1]), int(row[2]), str(row[3]), str(row[4]),
                  None if row[5] is None else str(row[5]))


class LabRegister:
    """The certificate register in the lab database at `url` (`where` names it in
    messages: the URL without its password)."""

    def __init__(self, url: str, where: str, readonly: bool = False,
                 connect_timeout: float = 10.0) -> None:
        self.where = where
        self.readonly = readonly
        try:
            self._db = psycopg.connect(url, autocommit=True,
                                       connect_timeout=max(1, int(connect_timeout)))
        except psycopg.Error as exc:
            raise self._fault(exc) from None
        try:
            if readonly:  # verify: never writes the register
                self._db.execute("SET SESSION CHARACTERISTICS AS TRANSACTION READ ONLY")
            row = self._db.execute("SELECT to_regclass('certificate_numbers') IS NOT NULL, "
                                   "to_regclass('certificate_issued') IS NOT NULL").fetchone()
        except psycopg.Error as exc:
            self._db.close()
            raise self._fault(exc) from None
        if not (row and row[0] and row[1]):
            self._db.close()
            raise RegisterError(f"certificate register in {where}: the database has no "
                                "certificate register tables (open it as a session store "
                                "with this magbench first, which migrates it)")

    def _fault(self, exc: BaseException) -> RegisterError:
        text = str(exc).strip()
        line = text.splitlines()[0].strip() if text else type(exc).__name__
        return RegisterError(f"certificate register in {self.where}: {line}")

    def close(self) -> None:
        """Close the connection."""
        self._db.close()

    def __enter__(self) -> LabRegister:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _query(self, sql: str, params: tuple[Any, ...]) -> list[tuple[Any, ...]]:
        try:
            return list(self._db.execute(sql, params).fetchall())
        except psycopg.Error as exc:
            raise self._fault(exc) from None

    def reserve(self, lab: str, session: str, fit_revision: int) -> str:
        """Take the lab's next number for a session's fit revision (see the module)."""
        check_lab_code(lab)
        try:
            with self._db.transaction():
                self._db.execute("SELECT pg_advisory_xact_lock(%s, hashtext(%s))",
                                 (_LOCK_CLASS, lab))
                # after every number the lab gave out, here or from a bench's file
                row = self._db.execute(
                    "SELECT GREATEST((SELECT MAX(seq) FROM certificate_numbers WHERE lab=%s), "
                    "(SELECT MAX(seq) FROM certificate_imported WHERE lab=%s), 0) + 1",
                    (lab, lab)).fetchone()
                seq = int(row[0])  # type: ignore[index]
                number = format_number(lab, seq)
                self._db.execute(
                    "INSERT INTO certificate_numbers (lab, seq, number, session, "
                    "fit_revision, reserved_at) VALUES (%s,%s,%s,%s,%s,%s)",
                    (lab, seq, number, session, int(fit_revision), _now()))
        except psycopg.Error as exc:
            raise self._fault(exc) from None
        return number

    def mark_issued(self, number: str, content_sha256: str,
                    pdf_sha256: str | None = None) -> None:
        """Record that `number` went out with this content digest (and this PDF)."""
        try:
            self._db.execute(
                "INSERT INTO certificate_issued (number, content_sha256, issued_at, "
                "pdf_sha256) VALUES (%s,%s,%s,%s)", (number, content_sha256, _now(), pdf_sha256))
        except pgerrors.UniqueViolation:
            raise RegisterError(f"certificate register in {self.where}: {number} was already "
                                "issued") from None
        except pgerrors.ForeignKeyViolation:
            raise RegisterError(f"certificate register in {self.where}: {number} was never "
                                "reserved") from None
        except psycopg.Error as exc:
            raise self._fault(exc) from None

    def issued(self, number: str, session: str | None = None) -> Issued | None:
        """What was issued under a number, or None: the lab's own, else one brought from
        a bench's file; where a number went out more than once, the one of `session`."""
        rows = [_issued(r) for r in self._query(_SELECT + "WHERE i.number=%s", (number,))]
        rows += [_issued(r) for r in self._query(_SELECT_IMPORTED + "WHERE i.number=%s",
                                                 (number,))]
        found = [r for r in rows if r.session == session] or rows
        return found[0] if found else None

    def reserved(self, number: str, session: str | None = None) -> bool:
        """True when the register handed out `number` (issued or void), here or in a
        bench's file it holds."""
        return bool(self._query(
            "SELECT 1 FROM certificate_numbers WHERE number=%s UNION ALL "
            "SELECT 1 FROM certificate_imported WHERE number=%s AND "
            "(%s::text IS NULL OR session=%s)", (number, number, session, session)))

    def issued_for(self, session: str) -> list[Issued]:
        """Every certificate issued for a session (here or from its bench's file), oldest
        first."""
        rows = self._query(
            f"SELECT * FROM ({_SELECT} WHERE n.session=%s UNION ALL "
            f"{_SELECT_IMPORTED} WHERE n.session=%s) AS c ORDER BY issued_at, number",
            (session, session))
        return [_issued(r) for r in rows]

    def import_entries(self, entries: Iterable[Entry], source: str) -> Imported:
        """Bring a bench's register file's numbers and issue records in (`magbench db
        copy`), in one transaction; what is already here is left alone, so a second
        import adds nothing. `source` names the file."""
        numbers = issued = seen = 0
        try:
            with self._db.transaction():
                for e in entries:
                    cur = self._db.execute(
                        "INSERT INTO certificate_imported (number, session, lab, seq, "
                        "fit_revision, reserved_at, register, imported_at) VALUES "
                        "(%s,%s,%s,%s,%s,%s,%s,%s) ON CONFLICT DO NOTHING",
                        (e.number, e.session, e.lab, e.seq, e.fit_revision, e.reserved_at,
                         source, _now()))
                    numbers += cur.rowcount
                    added = cur.rowcount
                    if e.issued is not None:
                        cur = self._db.execute(
                            "INSERT INTO certificate_imported_issued (number, session, "
                            "content_sha256, issued_at, pdf_sha256) VALUES (%s,%s,%s,%s,%s) "
                            "ON CONFLICT DO NOTHING",
                            (e.number, e.session, e.issued.content_sha256,
                             e.issued.issued_at, e.issued.pdf_sha256))
                        issued += cur.rowcount
                        added += cur.rowcount
                    seen += not added
        except psycopg.Error as exc:
            raise self._fault(exc) from None
        return Imported(numbers, issued, seen)


if TYPE_CHECKING:  # mypy checks that the lab register is a complete `Register`
    _conforms: Register = LabRegister("postgresql://", "postgresql://")
