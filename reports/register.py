"""Certificate numbers: sequential per lab, surviving restarts, never reused.

`Register` is what certification asks of a register; two keep one: this module's SQLite
file (`CertificateRegister`, for a bench with an SQLite session store) and the lab
database's tables (`reports.lab_register.LabRegister`, for a PostgreSQL store, shared by
every bench of the lab). Both hand out the same numbers the same way.

The SQLite register is a small file (by default next to the session store, shared by every
bench of a lab that points at it). A number is *reserved* in one ``BEGIN IMMEDIATE``
transaction (so two processes never take the same one) before the certificate is built,
because the number is part of the content the digest covers; it is marked *issued* with
that digest once the files are written. A reserved number whose certificate failed stays
void and is never handed out again. Triggers make both tables append-only.

Versions (``PRAGMA user_version``): 0 the first; 1 adds ``issued.pdf_sha256`` (the SHA-256
of the PDF issued, NULL for certificates issued before). A register is migrated when it is
opened for writing; opened read-only (``verify``) it is read as it is.
"""

from __future__ import annotations

import re
import sqlite3
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from reports.errors import RegisterError, ReportInputError

_SCHEMA = """
CREATE TABLE IF NOT EXISTS numbers (
    lab TEXT NOT NULL,
    seq INTEGER NOT NULL,
    number TEXT NOT NULL UNIQUE,
    session TEXT NOT NULL,
    fit_revision INTEGER NOT NULL,
    reserved_at TEXT NOT NULL,
    PRIMARY KEY (lab, seq)
);
CREATE TABLE IF NOT EXISTS issued (
    number TEXT PRIMARY KEY REFERENCES numbers(number),
    content_sha256 TEXT NOT NULL,
    issued_at TEXT NOT NULL
);
CREATE TRIGGER IF NOT EXISTS numbers_no_update BEFORE UPDATE ON numbers
BEGIN SELECT RAISE(ABORT, 'certificate numbers are never changed'); END;
CREATE TRIGGER IF NOT EXISTS numbers_no_delete BEFORE DELETE ON numbers
BEGIN SELECT RAISE(ABORT, 'certificate numbers are never deleted'); END;
CREATE TRIGGER IF NOT EXISTS issued_no_update BEFORE UPDATE ON issued
BEGIN SELECT RAISE(ABORT, 'issued certificates are never changed'); END;
CREATE TRIGGER IF NOT EXISTS issued_no_delete BEFORE DELETE ON issued
BEGIN SELECT RAISE(ABORT, 'issued certificates are never deleted'); END;
"""

REGISTER_VERSION = 1
_MIGRATIONS = {1: "ALTER TABLE issued ADD COLUMN pdf_sha256 TEXT"}

_LAB_CODE = re.compile(r"^[A-Z0-9][A-Z0-9-]{0,15}$")


@dataclass(frozen=True)
class Issued:
    """One issued certificate as the register knows it."""

    number: str
    session: str
    fit_revision: int
    content_sha256: str
    issued_at: str
    pdf_sha256: str | None = None  # None: issued before the register recorded it


@dataclass(frozen=True)
class Entry:
    """One number a register handed out, with its issue record (None: void or pending)."""

    lab: str
    seq: int
    number: str
    session: str
    fit_revision: int
    reserved_at: str
    issued: Issued | None


class Register(Protocol):
    """A certificate-number register: numbers reserved in a transaction (never the same
    twice, a void one never handed out again), marked issued once, read back."""

    #: where the register is, for messages (a file's path, a database's URL)
    where: str

    def reserve(self, lab: str, session: str, fit_revision: int) -> str:
        """Take the lab's next number for a session's fit revision."""
        ...

    def mark_issued(self, number: str, content_sha256: str,
                    pdf_sha256: str | None = None) -> None:
        """Record that `number` went out with this content digest (and this PDF)."""
        ...

    def issued(self, number: str, session: str | None = None) -> Issued | None:
        """What was issued under a number, or None. `session` (a uid) picks the one of
        that session where a number went out more than once (the lab register holding
        two benches' files)."""
        ...

    def reserved(self, number: str, session: str | None = None) -> bool:
        """True when the register handed out `number` (issued or void)."""
        ...

    def issued_for(self, session: str) -> list[Issued]:
        """Every certificate issued for a session (by uid), oldest first."""
        ...

    def close(self) -> None:
        """Let the register go."""
        ...


def check_lab_code(lab: str) -> None:
    """Refuse a lab code a certificate number cannot start with."""
    if not _LAB_CODE.match(lab):
        raise ReportInputError(
            f"lab code {lab!r}: expected 1-16 upper-case letters, digits or '-'"
        )


def format_number(lab: str, seq: int) -> str:
    """The certificate number of a lab's seq-th certificate, e.g. ``BSCL-000042``."""
    return f"{lab}-{seq:06d}"


def default_path(db: Path) -> Path:
    """The register used with a session store when none is named: same folder."""
    return Path(db).resolve().parent / "certificates.sqlite"


class CertificateRegister:
    """The file that hands out certificate numbers and remembers what was issued."""

    def __init__(self, path: str | Path, timeout: float = 10.0, readonly: bool = False) -> None:
        self.path = Path(path)
        self.where = str(self.path)
        self.readonly = readonly
        try:
            if readonly:  # verify: never creates, migrates or writes a register
                uri = self.path.resolve().as_uri() + "?mode=ro"
                self._db = sqlite3.connect(uri, uri=True, timeout=timeout,
                                           isolation_level=None)
                self._version()
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._db = sqlite3.connect(str(self.path), timeout=timeout,
                                           isolation_level=None)
                self._db.executescript(_SCHEMA)
                self._migrate()
        except sqlite3.DatabaseError as exc:
            raise RegisterError(f"certificate register {self.path}: {exc}") from None
        except OSError as exc:
            raise RegisterError(f"certificate register {self.path}: {exc}") from None

    def _version(self) -> int:
        (v,) = self._db.execute("PRAGMA user_version").fetchone()
        if int(v) > REGISTER_VERSION:
            raise RegisterError(f"certificate register {self.path}: version {v} is newer "
                                f"than this magbench's ({REGISTER_VERSION}); update magbench")
        return int(v)

    def _migrate(self) -> None:
        self._db.execute("BEGIN IMMEDIATE")  # one process migrates; the others then see it
        try:
            for v in range(self._version() + 1, REGISTER_VERSION + 1):
                self._db.execute(_MIGRATIONS[v])
                self._db.execute(f"PRAGMA user_version = {v}")
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    def _has_pdf(self) -> bool:
        return any(r[1] == "pdf_sha256"
                   for r in self._db.execute("PRAGMA table_info(issued)").fetchall())

    def close(self) -> None:
        """Close the file."""
        self._db.close()

    def __enter__(self) -> CertificateRegister:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def reserve(self, lab: str, session: str, fit_revision: int) -> str:
        """Take the lab's next number for a session's fit revision."""
        check_lab_code(lab)
        try:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                (seq,) = self._db.execute(
                    "SELECT COALESCE(MAX(seq), 0) + 1 FROM numbers WHERE lab=?", (lab,)
                ).fetchone()
                number = format_number(lab, int(seq))
                self._db.execute(
                    "INSERT INTO numbers VALUES (?,?,?,?,?,?)",
                    (lab, seq, number, session, int(fit_revision), _now()),
                )
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")
        except sqlite3.DatabaseError as exc:
            raise RegisterError(f"certificate register {self.path}: {exc}") from None
        return number

    def mark_issued(self, number: str, content_sha256: str,
                    pdf_sha256: str | None = None) -> None:
        """Record that `number` went out with this content digest (and this PDF)."""
        try:
            self._db.execute(
                "INSERT INTO issued (number, content_sha256, issued_at, pdf_sha256) "
                "VALUES (?,?,?,?)", (number, content_sha256, _now(), pdf_sha256)
            )
        except sqlite3.IntegrityError:
            raise RegisterError(
                f"certificate register {self.path}: {number} was already issued"
            ) from None

    def _select(self) -> str:
        pdf = "i.pdf_sha256" if self._has_pdf() else "NULL"
        return ("SELECT n.number, n.session, n.fit_revision, i.content_sha256, i.issued_at, "
                f"{pdf} FROM issued i JOIN numbers n ON n.number = i.number ")

    def issued(self, number: str, session: str | None = None) -> Issued | None:
        """What was issued under a number, or None (a file never gives out a number
        twice, so `session` is not needed to tell which)."""
        try:
            row = self._db.execute(self._select() + "WHERE i.number=?", (number,)).fetchone()
        except sqlite3.DatabaseError as exc:
            raise RegisterError(f"certificate register {self.path}: {exc}") from None
        return None if row is None else Issued(row[0], row[1], int(row[2]), row[3], row[4],
                                               row[5])

    def reserved(self, number: str, session: str | None = None) -> bool:
        """True when the register handed out `number` (issued or void)."""
        try:
            row = self._db.execute("SELECT 1 FROM numbers WHERE number=?", (number,)).fetchone()
        except sqlite3.DatabaseError as exc:
            raise RegisterError(f"certificate register {self.path}: {exc}") from None
        return row is not None

    def issued_for(self, session: str) -> list[Issued]:
        """Every certificate issued for a session, oldest first."""
        rows = self._db.execute(
            self._select() + "WHERE n.session=? ORDER BY n.lab, n.seq", (session,)
        ).fetchall()
        return [Issued(r[0], r[1], int(r[2]), r[3], r[4], r[5]) for r in rows]

    def entries(self) -> list[Entry]:
        """Every number the file handed out, in order, with its issue record (what
        `magbench db copy` brings into the lab register)."""
        pdf = "i.pdf_sha256" if self._has_pdf() else "NULL"
        try:
            rows = self._db.execute(
                "SELECT n.lab, n.seq, n.number, n.session, n.fit_revision, n.reserved_at, "
                f"i.content_sha256, i.issued_at, {pdf} FROM numbers n "
                "LEFT JOIN issued i ON i.number = n.number ORDER BY n.lab, n.seq").fetchall()
        except sqlite3.DatabaseError as exc:
            raise RegisterError(f"certificate register {self.path}: {exc}") from None
        return [Entry(r[0], int(r[1]), r[2], r[3], int(r[4]), r[5],
                      None if r[6] is None else Issued(r[2], r[3], int(r[4]), r[6], r[7], r[8]))
                for r in rows]


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


if TYPE_CHECKING:  # mypy checks that the file register is a complete `Register`
    _conforms: Register = CertificateRegister("certificates.sqlite")
