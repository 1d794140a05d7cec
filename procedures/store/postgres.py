"""The PostgreSQL session store: a lab's shared database, the same semantics as SQLite's.

The same schema versions (in PostgreSQL's dialect, `pg_schema`), append-only tables
enforced by triggers in the database, readings committed in small transactions as the
recorder drains them, and one recorder per session across every host through a
PostgreSQL advisory lock held on its own connection (the server releases it when that
connection dies, so a killed recorder frees its session like a killed file lock).

Every fault is one StoreError line naming the store by its URL without the password:
an unreachable server, wrong credentials, a missing database, a database of a newer
schema, a role that may read but not write.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import threading
import time
import uuid
from collections.abc import Iterable, Iterator, Sequence
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import psycopg
from psycopg import errors as pgerrors
from psycopg.conninfo import conninfo_to_dict

from procedures.errors import StoreError, UnknownSessionError
from procedures.store import derived, digest, pg_roles, reference_checks
from procedures.store.interface import Store
from procedures.store.pg_schema import APPEND_ONLY_SQLSTATE, PG_MIGRATIONS
from procedures.store.rows import (
    AttemptDone,
    AttemptRecord,
    FitRevision,
    PlanEntry,
    PlateauRow,
    RawData,
    ReadingRow,
    ReferenceRow,
    ReferenceStatusRow,
    SessionFile,
    SessionInfo,
    SessionSummary,
    StoredReading,
)

# The first key of every magbench advisory lock ('magb'); the second is the session id
# (or 0 for schema migrations), so locks of other applications never collide with ours.
_LOCK_CLASS = 0x6D616762
_MIGRATION_LOCK = 0
_FIT_LOCK_CLASS = 0x6D616766  # 'magf': the fit revisions of the session (second key)

# add_readings' one statement: the readings of a batch from binary arrays, in order.
_INSERT_READINGS = (
    "INSERT INTO readings (attempt_id, phase, host_time, seq, t_ms, mx, my, mz, ax, ay, az, "
    "temp_c) SELECT %s, u.phase, u.host_time, u.seq, u.t_ms, u.mx, u.my, u.mz, u.ax, u.ay, "
    "u.az, u.temp_c FROM unnest(%b::text[], %b::float8[], %b::bigint[], %b::bigint[], "
    "%b::float8[], %b::float8[], %b::float8[], %b::float8[], %b::float8[], %b::float8[], "
    "%b::float8[]) WITH ORDINALITY AS u(phase, host_time, seq, t_ms, mx, my, mz, ax, ay, az, "
    "temp_c, ord) ORDER BY u.ord RETURNING id")

# add_reference_samples' one statement: a batch of frames from binary arrays, in order
# (the identity default numbers them in arrival order, which reading them back keeps).
_INSERT_REFERENCE = (
    "INSERT INTO reference_samples (session_id, host_time, seq, utc_ms, fx, fy, fz, temp_c) "
    "SELECT %s, u.host_time, u.seq, u.utc_ms, u.fx, u.fy, u.fz, u.temp_c "
    "FROM unnest(%b::float8[], %b::bigint[], %b::bigint[], %b::float8[], %b::float8[], "
    "%b::float8[], %b::float8[]) WITH ORDINALITY AS u(host_time, seq, utc_ms, fx, fy, fz, "
    "temp_c, ord) ORDER BY u.ord")
_INSERT_STATUS = (
    f"INSERT INTO reference_status (session_id, {reference_checks.STATUS_COLUMNS}) "
    f"VALUES (%s, {', '.join(['%s'] * len(reference_checks.STATUS_FIELDS))})")

_CONNECT_TIMEOUT_S = 10
_LOCK_WAIT_S = 2.0  # how long a dead holder's lock may take to be released by the server

# The id the raw digest holds for an attempt or a reading: the one it was recorded with
# (origin_id, kept by `db copy` from a bench's store), else its id here (pg_schema, v4).
# Rows are still read in their order here, which a copy made that of the source.
_READING_ID = "COALESCE(origin_id, id)"
_READING_ID_R = "COALESCE(r.origin_id, r.id)"
_ATTEMPT_ID_A = "COALESCE(a.origin_id, a.id)"


def _reference_arrays(rows: Sequence[ReferenceRow]) -> list[list[Any]]:
    """Frames as the column arrays `_INSERT_REFERENCE` unnests (host_time .. temp_c)."""
    cols: list[list[Any]] = [[] for _ in range(7)]
    for r in rows:
        for col, v in zip(cols, (float(r.host_time), int(r.seq), int(r.utc_ms),
                                 *map(float, r.field_nt), float(r.temp_c)), strict=True):
            col.append(v)
    return cols


def _now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0].strip() if text else type(exc).__name__


def shown_url(url: str) -> str:
    """The URL without its password (for messages, logs and `identity`)."""
    try:
        p = conninfo_to_dict(url)
    except psycopg.Error:
        return url.split("@")[-1] if "@" in url else url
    user = f"{p['user']}@" if p.get("user") else ""
    host = str(p.get("host") or "")
    port = f":{p['port']}" if p.get("port") else ""
    return f"postgresql://{user}{host}{port}/{p.get('dbname', '')}"


def create_privilege(url: str, connect_timeout: float = _CONNECT_TIMEOUT_S
                     ) -> pg_roles.CreatePrivilege:
    """Whether the role `url` connects as may make the magbench tables in its database (the
    pre-flight's question for an empty database, which the first run migrates), asked of
    the server without opening it as a store: nothing is created or written."""
    try:
        with psycopg.connect(url, autocommit=True,
                             connect_timeout=max(1, int(connect_timeout))) as db:
            return pg_roles.create_privilege(db)
    except psycopg.Error as exc:
        raise StoreError(f"session store {shown_url(url)}: {_first_line(exc)}") from None


class PostgresStore:
    """A session store in a PostgreSQL database; safe to share between threads."""

    def __init__(self, url: str, create: bool = True,
                 connect_timeout: float = _CONNECT_TIMEOUT_S) -> None:
        """Connect to `url` and bring its schema up to date (with `create`, on an empty
        database too; without, only an existing magbench store is opened)."""
        self._url = url
        self.url = shown_url(url)
        self._timeout = connect_timeout
        self._lock = threading.RLock()
        self._db = self._connect()
        try:
            self._migrate(create)
        except BaseException:
            self._db.close()
            raise

    @property
    def identity(self) -> str:
        """The database's URL without the password: the same from every bench."""
        return self.url

    # -- plumbing ---------------------------------------------------------------------
    def _connect(self) -> psycopg.Connection[Any]:
        try:
            return psycopg.connect(self._url, autocommit=True,
                                   connect_timeout=max(1, int(self._timeout)))
        except psycopg.Error as exc:
            raise self._fault(exc, connecting=True) from None

    def _fault(self, exc: BaseException, connecting: bool = False) -> StoreError:
        """One line saying what is wrong with the store, from psycopg's exception."""
        where = f"session store {self.url}"
        msg = _first_line(exc)
        if isinstance(exc, pgerrors.InsufficientPrivilege):
            return StoreError(f"{where}: the role may not write here ({msg}); record with a "
                              "bench role that may insert")
        if getattr(exc, "sqlstate", None) == APPEND_ONLY_SQLSTATE:
            return StoreError(f"{where}: {msg}")
        if connecting or isinstance(exc, psycopg.OperationalError):
            low = str(exc).lower()
            if "password authentication failed" in low or "no password supplied" in low:
                return StoreError(f"{where}: wrong user name or password (the server refused "
                                  "the credentials)")
            if "does not exist" in low and "database" in low:
                return StoreError(f"{where}: the database does not exist on the server")
            if isinstance(exc, psycopg.ProgrammingError):  # a malformed URL
                return StoreError(f"{where}: not a valid PostgreSQL URL ({msg})")
            return StoreError(f"{where}: cannot reach the database server ({msg})")
        return StoreError(f"{where}: {msg}")

    @contextlib.contextmanager
    def _errors(self) -> Iterator[None]:
        try:
            yield
        except StoreError:
            raise
        except psycopg.Error as exc:
            raise self._fault(exc) from exc

    @contextlib.contextmanager
    def _tx(self) -> Iterator[psycopg.Connection[Any]]:
        """One write transaction (committed on leaving, rolled back on an exception)."""
        with self._lock, self._errors(), self._db.transaction():
            yield self._db

    def _write1(self, sql: str, params: Sequence[Any]) -> list[tuple[Any, ...]]:
        """One write statement, prepared, as its own transaction (the connection is in
        autocommit): all-or-nothing like `_tx`, in one round trip instead of three;
        returns its RETURNING rows."""
        with self._lock, self._errors():
            return list(self._db.execute(sql, params, prepare=True).fetchall())

    def _query(self, sql: str, params: Sequence[Any] = ()) -> list[tuple[Any, ...]]:
        with self._lock, self._errors():
            return list(self._db.execute(sql, params).fetchall())

    def _json(self, text: Any) -> Any:
        try:
            return json.loads(text)
        except (TypeError, ValueError) as exc:
            raise StoreError(f"session store {self.url} holds a stored JSON field that "
                             f"cannot be read: {exc}") from None

    def _tables(self) -> set[str]:
        return {r[0] for r in self._db.execute(
            "SELECT table_name FROM information_schema.tables "
            "WHERE table_schema = current_schema()")}

    def _version(self) -> int:
        row = self._db.execute("SELECT COALESCE(MAX(version), 0) FROM schema_migrations")
        return int(row.fetchone()[0])  # type: ignore[index]

    def _migrate(self, create: bool) -> None:
        latest = PG_MIGRATIONS[-1][0]
        with self._errors():
            tables = self._tables()
            if not tables and not create:
                raise StoreError(f"session store {self.url} is an empty database, not a "
                                 "magbench session store (nothing was changed)")
            if tables and "schema_migrations" not in tables:
                raise StoreError(f"session store {self.url} is a database but not a magbench "
                                 "session store (nothing was changed)")
            current = self._version() if tables else 0
            if current > latest:
                raise StoreError(f"session store {self.url} has schema version {current}; "
                                 f"this magbench knows up to {latest}: upgrade magbench")
            if current == latest:
                return
            with self._refused_migration(current, latest), self._db.transaction():
                # Two benches opening a new database at once: one migrates, the other waits.
                self._db.execute("SELECT pg_advisory_xact_lock(%s, %s)",
                                 (_LOCK_CLASS, _MIGRATION_LOCK))
                self._db.execute(
                    "CREATE TABLE IF NOT EXISTS schema_migrations (version INTEGER PRIMARY "
                    "KEY, description TEXT NOT NULL, applied_at TEXT NOT NULL)")
                current = self._version()
                for version, description, statements in PG_MIGRATIONS:
                    if version <= current:
                        continue
                    for stmt in statements:
                        self._db.execute(stmt)
                    self._db.execute("INSERT INTO schema_migrations VALUES (%s, %s, %s)",
                                     (version, description, _now_iso()))

    @contextlib.contextmanager
    def _refused_migration(self, current: int, latest: int) -> Iterator[None]:
        """A bench or viewer role meeting a schema an older magbench left: it may not
        migrate, and the line says who must (the transaction rolls back: nothing changed)."""
        try:
            yield
        except pgerrors.InsufficientPrivilege as exc:
            found = f"schema version {current}" if current else "no magbench tables yet"
            raise StoreError(
                f"session store {self.url} has {found} and this magbench needs {latest}, "
                f"which this role may not migrate ({_first_line(exc)}): the database's owner "
                "must (run `magbench db roles` or any magbench command as the owner; nothing "
                "was changed)") from None

    def schema_version(self) -> int:
        """The schema version of the database."""
        with self._lock, self._errors():
            return self._version()

    def run_privileges(self) -> pg_roles.RunPrivileges:
        """The connected role and the tables of a run it may not insert into (the
        pre-flight's question, `procedures.store.pg_roles`)."""
        with self._lock, self._errors():
            return pg_roles.run_privileges(self._db)

    def close(self) -> None:
        """Close the connection (everything committed is on the server)."""
        with self._lock:
            self._db.close()

    def __enter__(self) -> PostgresStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def grant_roles(self, bench: str | None = None,
                    viewer: str | None = None) -> list[pg_roles.RoleGrant]:
        """Make (if missing) and grant a bench role (select and insert, never update or
        delete) and a viewer role (select), in one transaction (`procedures.store.pg_roles`)."""
        where = f"session store {self.url}"
        try:
            with self._lock, self._db.transaction():
                return pg_roles.grant_roles(self._db, where, bench, viewer)
        except pgerrors.InsufficientPrivilege as exc:
            raise StoreError(f"{where}: this role may not make roles or grant on the magbench "
                             f"tables ({_first_line(exc)}); run it as the database's owner "
                             "with CREATEROLE, or a superuser (nothing was changed)") from None
        except psycopg.Error as exc:
            raise self._fault(exc) from exc

    @contextlib.contextmanager
    def lock_session(self, session_id: int) -> Iterator[None]:
        """One recorder per session across every host: an advisory lock on a connection
        of its own, released by the server when the holder ends or dies."""
        conn = self._connect()
        try:
            # A recorder killed a moment ago holds its lock until the server sees its
            # connection close: retry briefly before calling the session taken.
            deadline = time.monotonic() + _LOCK_WAIT_S
            while True:
                with self._errors():
                    (got,) = conn.execute("SELECT pg_try_advisory_lock(%s, %s)",
                                          (_LOCK_CLASS, session_id)).fetchone() or (False,)
                if got or time.monotonic() >= deadline:
                    break
                time.sleep(0.05)
            if not got:
                raise StoreError(f"session {session_id} is being recorded by another magbench "
                                 f"process (advisory lock in {self.url})")
            yield
        finally:
            conn.close()  # ends the session, and with it the lock

    # -- writing ----------------------------------------------------------------------
    def create_session(
        self,
        *,
        operator: str,
        unit_serial: str,
        probe_model: str,
        probe_serial: str,
        probe_firmware: str,
        bench_id: str,
        bench: dict[str, Any],
        procedure_name: str,
        procedure_text: str,
        plan: Sequence[tuple[str, str, float, float, float]],
        simulated: bool = False,
        sim: dict[str, Any] | None = None,
        software_version: str = "",
        files: Sequence[SessionFile] = (),
        plateaus: Sequence[PlateauRow] = (),
        plan_plateaus: Sequence[int | None] = (),
    ) -> int:
        """Record a new session with its plan, files and temperature plateaus (with the
        plateau index of each plan entry, None at room temperature), in one transaction."""
        if plan_plateaus and len(plan_plateaus) != len(plan):
            raise ValueError("plan_plateaus must give one plateau index per plan entry")
        sha = hashlib.sha256(procedure_text.encode("utf-8")).hexdigest()
        info = SessionInfo(
            id=0, uid=uuid.uuid4().hex, created_at=_now_iso(), operator=operator,
            unit_serial=unit_serial, probe_model=probe_model, probe_serial=probe_serial,
            probe_firmware=probe_firmware, bench_id=bench_id, bench=bench,
            procedure_name=procedure_name, procedure_text=procedure_text,
            procedure_sha256=sha, simulated=simulated, sim=sim,
            software_version=software_version)
        entries = [PlanEntry(i, k, r, float(a), float(t), float(p),
                             plan_plateaus[i] if plan_plateaus else None)
                   for i, (k, r, a, t, p) in enumerate(plan)]
        with self._tx() as db:
            return self._insert_session(db, info, entries, files, plateaus)

    def _insert_session(self, db: psycopg.Connection[Any], s: SessionInfo,
                        plan: Sequence[PlanEntry], files: Sequence[SessionFile],
                        plateaus: Sequence[PlateauRow] = ()) -> int:
        row = db.execute(
            "INSERT INTO sessions (uid, created_at, operator, unit_serial, probe_model, "
            "probe_serial, probe_firmware, bench_id, bench_json, procedure_name, "
            "procedure_text, procedure_sha256, simulated, sim_json, software_version) "
            "VALUES (%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s) RETURNING id",
            (s.uid, s.created_at, s.operator, s.unit_serial, s.probe_model, s.probe_serial,
             s.probe_firmware, s.bench_id, json.dumps(s.bench, sort_keys=True),
             s.procedure_name, s.procedure_text, s.procedure_sha256, int(s.simulated),
             None if s.sim is None else json.dumps(s.sim, sort_keys=True),
             s.software_version),
        ).fetchone()
        sid = int(row[0])  # type: ignore[index]
        with db.cursor() as cur:
            if plan:
                cur.executemany(
                    "INSERT INTO plan VALUES (%s,%s,%s,%s,%s,%s,%s)",
                    [(sid, p.idx, p.key, p.role, float(p.alpha_deg), float(p.theta_deg),
                      float(p.phi_deg)) for p in plan])
            if files:
                cur.executemany(
                    "INSERT INTO session_files VALUES (%s,%s,%s,%s,%s,%s)",
                    [(sid, i, f.kind, f.source, f.sha256, f.text)
                     for i, f in enumerate(files)])
            if plateaus:
                cur.executemany(
                    "INSERT INTO plateaus VALUES (%s,%s,%s,%s,%s,%s)",
                    [(sid, q.idx, q.key, q.role, float(q.setpoint_c),
                      json.dumps(q.soak, sort_keys=True)) for q in plateaus])
            at = [(sid, p.idx, p.plateau) for p in plan if p.plateau is not None]
            if at:
                cur.executemany("INSERT INTO plan_plateau VALUES (%s,%s,%s)", at)
        return sid

    def add_event(self, session_id: int, kind: str, data: dict[str, Any] | None = None,
                  attempt_id: int | None = None) -> int:
        """Append an event (start, stop, pause, resume, fault, ...) to a session."""
        row = self._write1(  # one statement, its own transaction: one round trip
            "INSERT INTO events (session_id, host_time, kind, attempt_id, data_json) "
            "VALUES (%s,%s,%s,%s,%s) RETURNING id",
            (session_id, time.time(), kind, attempt_id, json.dumps(data or {}, sort_keys=True)))
        return int(row[0][0])

    def start_attempt(self, session_id: int, plan_idx: int) -> int:
        """Open a new attempt at a planned attitude; returns its id."""
        # One statement on the autocommit connection is its own transaction: one round
        # trip, not BEGIN, INSERT, COMMIT (each waits for a CPU on a loaded machine).
        row = self._write1(
            "INSERT INTO attempts (session_id, plan_idx, started_at) VALUES (%s,%s,%s) "
            "RETURNING id", (session_id, plan_idx, time.time()))
        return int(row[0][0])

    def add_readings(self, attempt_id: int,
                     rows: Iterable[tuple[str, ReadingRow]]) -> list[int]:
        """Store (phase, reading) pairs of one attempt in one transaction; returns their ids."""
        rows = list(rows)
        if not rows:
            return []
        cols: list[list[Any]] = [[] for _ in range(11)]
        for phase, r in rows:
            for col, v in zip(cols, (phase, float(r.host_time), int(r.seq), int(r.t_ms),
                                     *map(float, r.mag), *map(float, r.acc),
                                     float(r.temp_c)), strict=True):
                col.append(v)
        # One round trip whatever the batch size: a single INSERT (its own transaction,
        # so the batch is all-or-nothing) from arrays sent in binary (exact float8, no
        # text to quote or scan), the ids from the identity default, handed out in the
        # rows' order (ORDER BY ordinality): sorted, they are the rows' ids in order.
        return sorted(int(x[0]) for x in self._write1(_INSERT_READINGS, (attempt_id, *cols)))

    def add_reference_samples(self, session_id: int, rows: Sequence[ReferenceRow]) -> None:
        """Store a batch of raw reference frames in one transaction and one round trip, in
        the order given (refused whole, with StoreError, if a number is not finite or out
        of range)."""
        rows = list(rows)
        reference_checks.check_samples(f"session store {self.url}", rows)
        if not rows:
            return
        with self._lock, self._errors():  # one statement: its own transaction
            self._db.execute(_INSERT_REFERENCE, (session_id, *_reference_arrays(rows)),
                             prepare=True)

    def add_reference_status(self, session_id: int, row: ReferenceStatusRow) -> None:
        """Store one status row of the reference line (clock offset, counters)."""
        reference_checks.check_status(f"session store {self.url}", row)
        with self._lock, self._errors():  # one statement: its own transaction
            self._db.execute(_INSERT_STATUS, (session_id, *reference_checks.status_columns(row)),
                             prepare=True)

    def finish_attempt(self, attempt_id: int, actual: tuple[float, float, float],
                       settle: dict[str, Any], first_reading_id: int,
                       last_reading_id: int) -> None:
        """Mark an attempt complete: its acquisition readings are ids first..last."""
        with self._lock, self._errors():  # one statement: its own transaction
            self._insert_done(self._db, attempt_id, time.time(), actual, settle,
                              first_reading_id, last_reading_id)

    @staticmethod
    def _insert_done(db: psycopg.Connection[Any], attempt_id: int, done_at: float,
                     actual: tuple[float, float, float], settle: dict[str, Any],
                     first_reading_id: int, last_reading_id: int) -> None:
        db.execute(
            "INSERT INTO attempt_done SELECT %s, %s, %s, %s, %s, %s, %s, %s, COUNT(*) "
            f"FROM readings WHERE attempt_id=%s AND phase='acquire' AND {_READING_ID} "
            "BETWEEN %s AND %s",
            (attempt_id, done_at, *map(float, actual), json.dumps(settle, sort_keys=True),
             first_reading_id, last_reading_id, attempt_id, first_reading_id,
             last_reading_id))

    def add_fit(self, session_id: int, options: dict[str, Any], result_json: str,
                verification_json: str | None, passed: bool | None,
                summary: dict[str, Any]) -> int:
        """Store a fit as the session's next revision; returns the revision number."""
        with self._tx() as db:
            return self._insert_fit(db, session_id, FitRevision(
                0, _now_iso(), options, result_json, verification_json, passed, summary))

    @staticmethod
    def _insert_fit(db: psycopg.Connection[Any], session_id: int, f: FitRevision) -> int:
        # Serialise revisions of one session: two benches refitting at once get 1 and 2.
        # An advisory lock, not SELECT ... FOR UPDATE: that needs UPDATE privilege, which a
        # bench role (pg_roles) never has.
        db.execute("SELECT pg_advisory_xact_lock(%s, %s)", (_FIT_LOCK_CLASS, session_id))
        row = db.execute(
            "INSERT INTO fits (session_id, revision, created_at, options_json, result_json, "
            "verification_json, passed, summary_json) SELECT %s, "
            "COALESCE(MAX(revision), 0) + 1, %s, %s, %s, %s, %s, %s FROM fits "
            "WHERE session_id=%s RETURNING revision",
            (session_id, f.created_at, json.dumps(f.options, sort_keys=True), f.result_json,
             f.verification_json, None if f.passed is None else int(f.passed),
             json.dumps(f.summary, sort_keys=True), session_id)).fetchone()
        return int(row[0])  # type: ignore[index]

    def copy_session(self, source: Store, session_id: int) -> int:
        """Copy one session from another store, row by row through the Store interface,
        in one transaction; returns its id here.

        The uid and times are kept; attempts and readings take new ids here and keep the
        ids they were recorded with as their origin ids, which the raw digest holds: the
        digest is the same and the session's certificates still verify, whichever bench's
        sessions the database already holds. The completion time of an attempt is not part
        of the interface: the copy records the time of the attempt's last reading.
        """
        return self.copy_sessions(source, [session_id])[0]

    def copy_sessions(self, source: Store, session_ids: Sequence[int]) -> list[int]:
        """Copy several sessions as `copy_session` does, all in one transaction: each
        copy's raw digest is compared with the source's before the commit, and any
        refusal (a uid already here, a digest that differs, the server gone) writes none
        of them. Returns their ids here, in the order given."""
        new: list[int] = []
        with self._tx() as db:
            for session_id in session_ids:
                raw = source.raw_data(session_id)
                where = (f"session store {self.url}: cannot copy session "
                         f"{raw.session.uid[:12]}")
                # asked first, not left to the unique index: a violation inside psycopg's
                # pipelined executemany also logs a second line to stderr
                if db.execute("SELECT 1 FROM sessions WHERE uid = %s",
                              (raw.session.uid,)).fetchone():
                    raise StoreError(f"{where}: it is already here")
                sid = self._insert_copy(db, source, session_id, raw)
                # read back in the same transaction: a copy that differs is never committed
                if self.raw_digest(sid) != digest.raw_digest(raw):
                    raise StoreError(f"session store {self.url}: the copy of session "
                                     f"{raw.session.uid[:12]} has another raw-data digest "
                                     "than the source's; nothing was copied")
                new.append(sid)
        return new

    @staticmethod
    def _new_ids(db: psycopg.Connection[Any], table: str, n: int) -> list[int]:
        """`n` fresh ids of `table`, ascending (so rows keep their order here)."""
        if n == 0:
            return []
        return sorted(int(x[0]) for x in db.execute(
            f"SELECT nextval(pg_get_serial_sequence('{table}', 'id')) "
            "FROM generate_series(1, %s)", (n,)))

    def _insert_copy(self, db: psycopg.Connection[Any], source: Store, session_id: int,
                     raw: RawData) -> int:
        sid = self._insert_session(db, raw.session, raw.plan, source.session_files(session_id),
                                   raw.plateaus)
        # The source's own attempt ids (what its events and done records name) in the same
        # order as the raw data's (the ids recorded with, which a PostgreSQL source may
        # hold as origin ids): both are in the source's id order.
        native = [a for a, _, _ in source.attempts(session_id)]
        if len(native) != len(raw.attempts):
            raise StoreError(f"session store {self.url}: cannot copy session "
                             f"{raw.session.uid[:12]}: its attempts changed while copying")
        attempt_ids = self._new_ids(db, "attempts", len(raw.attempts))
        here = dict(zip(native, attempt_ids, strict=True))
        by_origin = {a.attempt_id: new for a, new in zip(raw.attempts, attempt_ids,
                                                         strict=True)}
        reading_ids = self._new_ids(db, "readings", len(raw.readings))
        last_time: dict[int, float] = {}
        for r in raw.readings:
            last_time[r.attempt_id] = r.reading.host_time
        with db.cursor() as cur:
            if raw.attempts:
                cur.executemany(
                    "INSERT INTO attempts (id, session_id, plan_idx, started_at, origin_id) "
                    "VALUES (%s,%s,%s,%s,%s)",
                    [(new, sid, a.plan_idx, a.started_at, a.attempt_id)
                     for a, new in zip(raw.attempts, attempt_ids, strict=True)])
            if raw.readings:
                cur.executemany(
                    "INSERT INTO readings (id, attempt_id, phase, host_time, seq, t_ms, mx, my, "
                    "mz, ax, ay, az, temp_c, origin_id) "
                    "VALUES (%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s)",
                    [(new, by_origin[r.attempt_id], r.phase, r.reading.host_time,
                      r.reading.seq, r.reading.t_ms, *r.reading.mag, *r.reading.acc,
                      r.reading.temp_c, r.id)
                     for r, new in zip(raw.readings, reading_ids, strict=True)])
        # first/last_reading_id are in the ids the readings were recorded with (as here)
        for d in sorted(source.done(session_id).values(), key=lambda d: d.attempt_id):
            a = raw.attempts[native.index(d.attempt_id)]
            self._insert_done(db, here[d.attempt_id], last_time.get(a.attempt_id, a.started_at),
                              d.actual, d.settle, d.first_reading_id, d.last_reading_id)
        for t, kind, attempt_id, data in source.events(session_id):
            db.execute("INSERT INTO events (session_id, host_time, kind, attempt_id, data_json) "
                       "VALUES (%s,%s,%s,%s,%s)",
                       (sid, t, kind, None if attempt_id is None else here[attempt_id],
                        json.dumps(data, sort_keys=True)))
        for f in source.fits(session_id):
            self._insert_fit(db, sid, f)
        # the reference's frames (in arrival order, as the digest reads them) and status
        if raw.reference:
            db.execute(_INSERT_REFERENCE, (sid, *_reference_arrays(raw.reference)))
        status = source.reference_status(session_id)
        if status:
            with db.cursor() as cur:
                cur.executemany(_INSERT_STATUS, [
                    (sid, *reference_checks.status_columns(x)) for x in status])
        return sid

    # -- reading ----------------------------------------------------------------------
    def resolve(self, ref: str | int) -> int:
        """A session's id from its id or uid (or a unique uid prefix of at least 6)."""
        text = str(ref).strip()
        rows: list[Any] = []
        if text.isdigit() and int(text) < 2**63:
            rows = self._query("SELECT id FROM sessions WHERE id=%s", (int(text),))
        if not rows and len(text) >= 6:
            rows = self._query("SELECT id FROM sessions WHERE substr(uid, 1, %s) = %s",
                               (len(text), text))
            if len(rows) > 1:
                raise UnknownSessionError(
                    f"session {text!r} is ambiguous in {self.url}: {len(rows)} uids start "
                    "with it; give more of the uid")
        if len(rows) != 1:
            raise UnknownSessionError(f"no session {text!r} in {self.url}")
        return int(rows[0][0])

    def session(self, session_id: int) -> SessionInfo:
        """The metadata of one session."""
        rows = self._query(
            "SELECT id, uid, created_at, operator, unit_serial, probe_model, probe_serial, "
            "probe_firmware, bench_id, bench_json, procedure_name, procedure_text, "
            "procedure_sha256, simulated, sim_json, software_version FROM sessions "
            "WHERE id=%s", (session_id,))
        if not rows:
            raise UnknownSessionError(f"no session {session_id} in {self.url}")
        r = rows[0]
        return SessionInfo(
            id=int(r[0]), uid=r[1], created_at=r[2], operator=r[3], unit_serial=r[4],
            probe_model=r[5], probe_serial=r[6], probe_firmware=r[7], bench_id=r[8],
            bench=self._json(r[9]), procedure_name=r[10], procedure_text=r[11],
            procedure_sha256=r[12], simulated=bool(r[13]),
            sim=None if r[14] is None else self._json(r[14]), software_version=r[15])

    def session_ids(self) -> list[int]:
        """Every session id, oldest first."""
        return [int(r[0]) for r in self._query("SELECT id FROM sessions ORDER BY id")]

    def session_uids(self) -> dict[str, int]:
        """Every session's id by its uid, in one query (what `db copy` looks up)."""
        return {str(r[1]): int(r[0]) for r in self._query("SELECT id, uid FROM sessions")}

    def session_files(self, session_id: int) -> list[SessionFile]:
        """The files a session was run with, as stored at `run`."""
        return [SessionFile(*r) for r in self._query(
            "SELECT kind, source, sha256, text FROM session_files WHERE session_id=%s "
            "ORDER BY idx", (session_id,))]

    def plan(self, session_id: int) -> list[PlanEntry]:
        """A session's planned attitudes in run order (with the plateau of each)."""
        return [PlanEntry(*r) for r in self._query(
            "SELECT p.idx, p.key, p.role, p.alpha_deg, p.theta_deg, p.phi_deg, q.plateau_idx "
            "FROM plan p LEFT JOIN plan_plateau q "
            "ON q.session_id = p.session_id AND q.plan_idx = p.idx "
            "WHERE p.session_id=%s ORDER BY p.idx", (session_id,))]

    def plateaus(self, session_id: int) -> list[PlateauRow]:
        """A session's temperature plateaus in run order (none at room temperature)."""
        return [PlateauRow(int(r[0]), str(r[1]), str(r[2]), float(r[3]), self._json(r[4]))
                for r in self._query(
                    "SELECT idx, key, role, setpoint_c, soak_json FROM plateaus "
                    "WHERE session_id=%s ORDER BY idx", (session_id,))]

    def done(self, session_id: int) -> dict[int, AttemptDone]:
        """The completing attempt of each finished plan entry, by plan index."""
        out: dict[int, AttemptDone] = {}
        for d in self.completed(session_id):
            out.setdefault(d.plan_idx, d)  # re-acquired only at a ramp: the first finished it
        return out

    def completed(self, session_id: int) -> list[AttemptDone]:
        """Every complete attempt of a session, in the order they were recorded."""
        return [AttemptDone(
            attempt_id=int(r[0]), plan_idx=int(r[1]), actual=(r[2], r[3], r[4]),
            settle=self._json(r[5]), first_reading_id=int(r[6]),
            last_reading_id=int(r[7]), n_readings=int(r[8])) for r in self._query(
            "SELECT d.attempt_id, a.plan_idx, d.actual_alpha_deg, d.actual_theta_deg, "
            "d.actual_phi_deg, d.settle_json, d.first_reading_id, d.last_reading_id, "
            "d.n_readings FROM attempt_done d JOIN attempts a ON a.id = d.attempt_id "
            "WHERE a.session_id=%s ORDER BY d.attempt_id", (session_id,))]

    def attempts(self, session_id: int) -> list[tuple[int, int, bool]]:
        """Every attempt of a session: (attempt id, plan index, complete)."""
        return [(int(r[0]), int(r[1]), bool(r[2])) for r in self._query(
            "SELECT a.id, a.plan_idx, d.attempt_id IS NOT NULL FROM attempts a "
            "LEFT JOIN attempt_done d ON d.attempt_id = a.id WHERE a.session_id=%s "
            "ORDER BY a.id", (session_id,))]

    def next_plan_index(self, session_id: int) -> int | None:
        """The first plan entry not fully recorded, or None when all are."""
        return derived.next_plan_index(self, session_id)

    def acquisition(self, session_id: int
                    ) -> list[tuple[PlanEntry, AttemptDone, list[ReadingRow]]]:
        """The readings the fit uses: each complete attitude's acquisition readings."""
        plan = {p.idx: p for p in self.plan(session_id)}
        done = [(d.plan_idx, d) for d in derived.fit_attempts(self, session_id)]
        # every attitude's readings in one round trip, not one each: a refit of a lab's
        # sessions otherwise spends its time waiting on the server
        by_attempt: dict[int, list[ReadingRow]] = {d.attempt_id: [] for _, d in done}
        for r in self._query(
                "SELECT r.attempt_id, r.host_time, r.seq, r.t_ms, r.mx, r.my, r.mz, r.ax, r.ay, "
                "r.az, r.temp_c FROM unnest(%s::bigint[], %s::bigint[], %s::bigint[]) "
                "AS u(attempt_id, first_id, last_id) JOIN readings r "
                "ON r.attempt_id = u.attempt_id AND r.phase = 'acquire' "
                f"AND {_READING_ID_R} BETWEEN u.first_id AND u.last_id "
                "ORDER BY r.attempt_id, r.id",
                ([d.attempt_id for _, d in done], [d.first_reading_id for _, d in done],
                 [d.last_reading_id for _, d in done])):
            by_attempt[int(r[0])].append(ReadingRow(
                r[1], int(r[2]), int(r[3]), (r[4], r[5], r[6]), (r[7], r[8], r[9]), r[10]))
        return [(plan[idx], d, by_attempt[d.attempt_id]) for idx, d in done]

    def count_readings(self, session_id: int) -> int:
        """How many raw readings a session holds, of every phase and attempt."""
        return int(self._query(
            "SELECT COUNT(*) FROM readings r JOIN attempts a ON a.id = r.attempt_id "
            "WHERE a.session_id=%s", (session_id,))[0][0])

    def readings_fingerprint(self, session_id: int) -> dict[int, str]:
        """Each stored reading's id mapped to a hash of its content (for crash checks)."""
        # The same text as SQLite's: ints as Python ints, so a copy fingerprints the same.
        return {
            int(row[0]): hashlib.sha256(repr(tuple(
                int(v) if isinstance(v, int) else v for v in row)).encode()).hexdigest()[:16]
            for row in self._query(
                f"SELECT {_READING_ID_R}, {_ATTEMPT_ID_A}, r.phase, r.host_time, r.seq, "
                "r.t_ms, r.mx, r.my, r.mz, r.ax, r.ay, r.az, r.temp_c "
                "FROM readings r JOIN attempts a ON a.id = r.attempt_id "
                "WHERE a.session_id=%s ORDER BY r.id", (session_id,))
        }

    def reference_samples(self, session_id: int) -> list[ReferenceRow]:
        """A session's reference frames in arrival order (none without a reference)."""
        return [reference_checks.frame_from_columns(r) for r in self._query(
            f"SELECT {reference_checks.FRAME_COLUMNS} FROM reference_samples "
            "WHERE session_id=%s ORDER BY id", (session_id,))]

    def reference_status(self, session_id: int) -> list[ReferenceStatusRow]:
        """A session's reference status rows in the order they were stored."""
        return [reference_checks.status_from_columns(r) for r in self._query(
            f"SELECT {reference_checks.STATUS_COLUMNS} FROM reference_status "
            "WHERE session_id=%s ORDER BY id", (session_id,))]

    def events(self, session_id: int) -> list[tuple[float, str, int | None, dict[str, Any]]]:
        """A session's events in order: (host time, kind, attempt id, data)."""
        return [(r[0], r[1], None if r[2] is None else int(r[2]), self._json(r[3]))
                for r in self._query(
                    "SELECT host_time, kind, attempt_id, data_json FROM events "
                    "WHERE session_id=%s ORDER BY id", (session_id,))]

    def fits(self, session_id: int) -> list[FitRevision]:
        """Every fit revision of a session, oldest first."""
        return [
            FitRevision(revision=int(r[0]), created_at=r[1], options=self._json(r[2]),
                        result_json=r[3], verification_json=r[4],
                        passed=None if r[5] is None else bool(r[5]),
                        summary=self._json(r[6]))
            for r in self._query(
                "SELECT revision, created_at, options_json, result_json, verification_json, "
                "passed, summary_json FROM fits WHERE session_id=%s ORDER BY revision",
                (session_id,))
        ]

    def status(self, session_id: int) -> str:
        """A session's state, read from its events and records (see `derived.status`)."""
        return derived.status(self, session_id)

    def summary(self, session_id: int) -> SessionSummary:
        """A one-line view of a session for listings."""
        return derived.summary(self, session_id)

    # -- digest -----------------------------------------------------------------------
    def raw_data(self, session_id: int) -> RawData:
        """The rows the raw digest covers: identity, plan, every attempt, every reading."""
        info = self.session(session_id)
        attempts = [
            AttemptRecord(
                attempt_id=int(r[0]), plan_idx=int(r[1]), started_at=float(r[2]),
                actual=None if r[3] is None else (float(r[3]), float(r[4]), float(r[5])),
                first_reading_id=None if r[6] is None else int(r[6]),
                last_reading_id=None if r[7] is None else int(r[7]),
                n_readings=None if r[8] is None else int(r[8]))
            for r in self._query(
                f"SELECT {_ATTEMPT_ID_A}, a.plan_idx, a.started_at, d.actual_alpha_deg, "
                "d.actual_theta_deg, d.actual_phi_deg, d.first_reading_id, d.last_reading_id, "
                "d.n_readings "
                "FROM attempts a LEFT JOIN attempt_done d ON d.attempt_id = a.id "
                "WHERE a.session_id=%s ORDER BY a.id", (session_id,))
        ]
        readings = [
            StoredReading(int(r[0]), int(r[1]), str(r[2]), ReadingRow(
                float(r[3]), int(r[4]), int(r[5]), (float(r[6]), float(r[7]), float(r[8])),
                (float(r[9]), float(r[10]), float(r[11])), float(r[12])))
            for r in self._query(
                f"SELECT {_READING_ID_R}, {_ATTEMPT_ID_A}, r.phase, r.host_time, r.seq, "
                "r.t_ms, r.mx, r.my, r.mz, r.ax, r.ay, r.az, r.temp_c "
                "FROM readings r JOIN attempts a ON a.id = r.attempt_id "
                "WHERE a.session_id=%s ORDER BY r.id", (session_id,))
        ]
        return RawData(info, self.plan(session_id), attempts, readings,
                       self.plateaus(session_id), self.reference_samples(session_id))

    def raw_lines(self, session_id: int) -> Iterator[str]:
        """The canonical serialisation of a session's raw data (procedures.store.digest)."""
        return digest.canonical_lines(self.raw_data(session_id))

    def raw_digest(self, session_id: int) -> str:
        """SHA-256 (hex) of the canonical serialisation of a session's raw data."""
        return digest.raw_digest(self.raw_data(session_id))


if TYPE_CHECKING:  # mypy checks that the PostgreSQL store is a complete `Store`
    _conforms: Store = PostgresStore("postgresql://")
