"""The SQLite session store: one file, WAL, versioned schema, append-only.

Every table is append-only (triggers refuse UPDATE and DELETE), so nothing recorded is
ever changed: an attitude is complete when a row in `attempt_done` says so, a session's
state is read from its event stream, and a refit is a new row in `fits`.

Readings are committed in small transactions as they arrive (one per batch the recorder
drains from the probe), so a kill -9 keeps every reading already received; the attitude
in progress has no `attempt_done` row and is re-acquired on resume, its partial readings
kept but excluded from the fit.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import sqlite3
import tempfile
import threading
import time
import uuid
from collections.abc import Iterable, Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import platformdirs

from procedures.errors import StoreError, UnknownSessionError
from procedures.store import derived, digest, reference_checks
from procedures.store.interface import Store
from procedures.store.migrations import MIGRATIONS, split_sql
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


def default_db_path() -> Path:
    """The store used when a command gets no --db: one file in the user's data directory."""
    return Path(platformdirs.user_data_dir("magbench")) / "sessions.sqlite"


def _check_existing(path: Path) -> None:
    """Refuse, untouched, a path that is not an existing non-empty file."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise StoreError(f"session store {path} does not exist") from None
    except OSError as exc:
        raise StoreError(f"session store {path}: {exc.strerror}") from None
    if not path.is_file():
        raise StoreError(f"session store {path} is not a file")
    if st.st_size == 0:
        raise StoreError(f"session store {path} is an empty (0-byte) file, not a magbench "
                         "session store (nothing was changed)")


def _now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


class SessionStore:
    """An SQLite session store in one file (WAL); safe to share between threads."""

    def __init__(self, path: str | Path, timeout: float = 5.0, create: bool = True,
                 read_only: bool = False) -> None:
        """Open (or, with `create`, make) the store at `path`.

        With `create=False` a missing or empty file is refused and never initialised: only
        an existing magbench store is opened (and an older schema migrated in place, for
        the commands that write: resume, reanalyze). With `read_only` (the commands that
        only read; it implies `create=False`) the file is opened without write access and
        never migrated: an older schema is read through an upgraded private copy (see
        `notice`), and every write method raises StoreError.
        """
        self.path = Path(path)
        self.timeout = timeout
        self.read_only = read_only
        #: one line for the user when the store is read through an upgraded copy
        self.notice: str | None = None
        self._copy_dir: tempfile.TemporaryDirectory[str] | None = None
        self._file_schema = 0
        self._lock = threading.RLock()
        if not create or read_only:
            _check_existing(self.path)
        else:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(
                    f"session store {self.path}: cannot create its folder: {exc}") from exc
        if read_only:
            self._open_read_only()
            return
        with self._errors():
            # mode=rw: a read command must not create the file if it vanished meanwhile.
            uri = f"{Path(os.path.abspath(self.path)).as_uri()}?mode={'rwc' if create else 'rw'}"
            self._db = sqlite3.connect(
                uri, uri=True, timeout=timeout, check_same_thread=False, isolation_level=None
            )
            self._db.execute("PRAGMA foreign_keys = ON")
            self._migrate(create)
            mode = self._db.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            if str(mode).lower() != "wal":
                raise StoreError(f"session store {self.path}: cannot switch to WAL (got {mode})")
            # WAL + NORMAL: a committed transaction survives a killed process.
            self._db.execute("PRAGMA synchronous = NORMAL")

    def _open_read_only(self) -> None:
        """Open the file with mode=ro; an older schema is copied (backup API, one read
        transaction, so a consistent snapshot while another process writes) into a private
        temporary directory and migrated there. The journal mode is left as it is: reading
        a WAL file needs its -wal and -shm files, which SQLite creates next to it if they
        are missing (the store file itself is not written)."""
        with self._errors():
            uri = f"{Path(os.path.abspath(self.path)).as_uri()}?mode=ro"
            self._db = sqlite3.connect(
                uri, uri=True, timeout=self.timeout, check_same_thread=False,
                isolation_level=None)
            try:
                self._file_schema = current = self._schema_of_file(create=False)
                latest = MIGRATIONS[-1][0]
                if current < latest:
                    self._upgraded_copy()
                    self.notice = (
                        f"session store {self.path} is schema v{current} (this magbench: "
                        f"v{latest}); read through an upgraded copy, the file is unchanged; "
                        "a run or resume upgrades it")
                self._db.execute("PRAGMA foreign_keys = ON")
                self._db.execute("PRAGMA query_only = ON")  # behind _writable: nothing written
            except BaseException:
                self.close()
                raise

    def _upgraded_copy(self) -> None:
        """Replace the read-only connection with one to a migrated private copy."""
        self._copy_dir = tempfile.TemporaryDirectory(prefix="magbench-read-")
        copy = sqlite3.connect(Path(self._copy_dir.name) / "upgraded.sqlite",
                               check_same_thread=False, isolation_level=None)
        try:
            self._db.backup(copy)
        finally:
            self._db.close()
            self._db = copy
        self._db.execute("PRAGMA synchronous = OFF")  # a throwaway copy
        self._db.execute("PRAGMA foreign_keys = ON")  # as the in-place migration runs
        self._migrate(create=False)

    @property
    def identity(self) -> str:
        """The store's file, resolved (symlinks, relative paths): the same however typed."""
        return os.path.realpath(self.path)

    @contextlib.contextmanager
    def lock_session(self, session_id: int) -> Iterator[None]:
        """One process records a session at a time (released by the OS if it is killed).

        The lock file is named after the resolved path of the store, so a second process
        reaching the same file through a symlink or a relative path finds the same lock.
        """
        self._writable()
        lock = Path(f"{self.identity}.session-{session_id}.lock")
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise StoreError(f"session {session_id}: cannot create the lock file {lock}: "
                             f"{exc.strerror}") from exc
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise StoreError(f"session {session_id} is being recorded by another magbench "
                                 f"process (lock {lock})") from None
            yield
        finally:
            os.close(fd)

    # -- plumbing ---------------------------------------------------------------------
    @contextlib.contextmanager
    def _errors(self) -> Iterator[None]:
        """Turn SQLite's exceptions into one clear StoreError naming the file."""
        try:
            yield
        except StoreError:
            raise
        except sqlite3.OperationalError as exc:
            msg = str(exc)
            if "locked" in msg or "busy" in msg:
                raise StoreError(
                    f"session store {self.path} is locked by another process "
                    f"(waited {self.timeout:g} s); close the other magbench and retry"
                ) from exc
            if "unable to open" in msg:
                raise StoreError(f"session store {self.path}: cannot open the file") from exc
            raise StoreError(f"session store {self.path}: {msg}") from exc
        except sqlite3.DatabaseError as exc:
            raise StoreError(
                f"session store {self.path} is corrupted or not a magbench database ({exc})"
            ) from exc

    def _writable(self) -> None:
        """Refuse a write on a store opened read-only (a write to its private upgraded
        copy would be lost at close, without a word)."""
        if self.read_only:
            raise StoreError(f"session store {self.path} is opened read-only: nothing can be "
                             "recorded through it")

    @contextlib.contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        """One write transaction, taken with the write lock up front (BEGIN IMMEDIATE)."""
        self._writable()
        with self._lock, self._errors():
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def _query(self, sql: str, params: Sequence[Any] = ()) -> list[tuple[Any, ...]]:
        with self._lock, self._errors():
            return list(self._db.execute(sql, params).fetchall())

    def _json(self, text: Any) -> Any:
        """A stored JSON column; unreadable JSON means a damaged file, said as such."""
        try:
            return json.loads(text)
        except (TypeError, ValueError) as exc:
            raise StoreError(f"session store {self.path} is corrupted or not a magbench "
                             f"database (a stored JSON field cannot be read: {exc})") from None

    def _schema_of_file(self, create: bool) -> int:
        """The open file's schema version (0: a new empty file, with `create`); refuses,
        reading only, a file that is not a magbench store or is newer than this magbench."""
        db = self._db
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not tables and not create:
            raise StoreError(f"session store {self.path} is an empty SQLite file, not a "
                             "magbench session store (nothing was changed)")
        if tables and "schema_migrations" not in tables:
            raise StoreError(
                f"session store {self.path} is an SQLite file but not a magbench session store"
            )
        if "schema_migrations" not in tables:
            current = 0
        else:
            row = db.execute("SELECT COALESCE(MAX(version), 0) FROM schema_migrations")
            current = int(row.fetchone()[0])
        latest = MIGRATIONS[-1][0]
        if current > latest:
            raise StoreError(
                f"session store {self.path} has schema version {current}; this magbench "
                f"knows up to {latest}: upgrade magbench"
            )
        return current

    def _migrate(self, create: bool) -> None:
        db = self._db
        current = self._schema_of_file(create)
        latest = MIGRATIONS[-1][0]
        if current == latest:
            return
        db.execute("BEGIN IMMEDIATE")
        try:
            db.execute(
                "CREATE TABLE IF NOT EXISTS schema_migrations (version INTEGER PRIMARY KEY, "
                "description TEXT NOT NULL, applied_at TEXT NOT NULL)"
            )
            for version, description, sql in MIGRATIONS:
                if version <= current:
                    continue
                for stmt in split_sql(sql):
                    db.execute(stmt)
                db.execute(
                    "INSERT INTO schema_migrations VALUES (?, ?, ?)",
                    (version, description, _now_iso()),
                )
            db.execute(f"PRAGMA user_version = {latest}")
        except BaseException:
            db.execute("ROLLBACK")
            raise
        db.execute("COMMIT")

    def schema_version(self) -> int:
        """The schema version of the open file (a read-only store read through an upgraded
        copy: the file's own, older, version)."""
        if self._copy_dir is not None:
            return self._file_schema
        return int(self._query("SELECT MAX(version) FROM schema_migrations")[0][0])

    def close(self) -> None:
        """Close the connection (committed data is already on disk)."""
        with self._lock:
            self._db.close()
            if self._copy_dir is not None:
                self._copy_dir.cleanup()

    def __enter__(self) -> SessionStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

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
        """Record a new session with its plan (key, role, alpha, theta, phi in degrees),
        the files it is run with (device profiles) and its temperature plateaus (with the
        plateau index of each plan entry, None at room temperature), in one transaction."""
        if plan_plateaus and len(plan_plateaus) != len(plan):
            raise ValueError("plan_plateaus must give one plateau index per plan entry")
        sha = hashlib.sha256(procedure_text.encode("utf-8")).hexdigest()
        with self._tx() as db:
            cur = db.execute(
                "INSERT INTO sessions (uid, created_at, operator, unit_serial, probe_model, "
                "probe_serial, probe_firmware, bench_id, bench_json, procedure_name, "
                "procedure_text, procedure_sha256, simulated, sim_json, software_version) "
                "VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (
                    uuid.uuid4().hex,
                    _now_iso(),
                    operator,
                    unit_serial,
                    probe_model,
                    probe_serial,
                    probe_firmware,
                    bench_id,
                    json.dumps(bench, sort_keys=True),
                    procedure_name,
                    procedure_text,
                    sha,
                    int(simulated),
                    None if sim is None else json.dumps(sim, sort_keys=True),
                    software_version,
                ),
            )
            sid = int(cur.lastrowid or 0)
            db.executemany(
                "INSERT INTO plan VALUES (?,?,?,?,?,?,?)",
                [(sid, i, k, r, float(a), float(t), float(p)) for i, (k, r, a, t, p) in
                 enumerate(plan)],
            )
            db.executemany(
                "INSERT INTO session_files VALUES (?,?,?,?,?,?)",
                [(sid, i, f.kind, f.source, f.sha256, f.text) for i, f in enumerate(files)],
            )
            db.executemany(
                "INSERT INTO plateaus VALUES (?,?,?,?,?,?)",
                [(sid, q.idx, q.key, q.role, float(q.setpoint_c),
                  json.dumps(q.soak, sort_keys=True)) for q in plateaus],
            )
            db.executemany(
                "INSERT INTO plan_plateau VALUES (?,?,?)",
                [(sid, i, q) for i, q in enumerate(plan_plateaus) if q is not None],
            )
        return sid

    def add_event(
        self, session_id: int, kind: str, data: dict[str, Any] | None = None,
        attempt_id: int | None = None,
    ) -> int:
        """Append an event (start, stop, pause, resume, fault, ...) to a session."""
        with self._tx() as db:
            cur = db.execute(
                "INSERT INTO events (session_id, host_time, kind, attempt_id, data_json) "
                "VALUES (?,?,?,?,?)",
                (session_id, time.time(), kind, attempt_id, json.dumps(data or {}, sort_keys=True)),
            )
            return int(cur.lastrowid or 0)

    def start_attempt(self, session_id: int, plan_idx: int) -> int:
        """Open a new attempt at a planned attitude; returns its id."""
        with self._tx() as db:
            cur = db.execute(
                "INSERT INTO attempts (session_id, plan_idx, started_at) VALUES (?,?,?)",
                (session_id, plan_idx, time.time()),
            )
            return int(cur.lastrowid or 0)

    def add_readings(
        self, attempt_id: int, rows: Iterable[tuple[str, ReadingRow]]
    ) -> list[int]:
        """Store (phase, reading) pairs of one attempt in one transaction; returns their ids."""
        ids: list[int] = []
        with self._tx() as db:
            for phase, r in rows:
                cur = db.execute(
                    "INSERT INTO readings (attempt_id, phase, host_time, seq, t_ms, "
                    "mx, my, mz, ax, ay, az, temp_c) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                    (attempt_id, phase, float(r.host_time), int(r.seq), int(r.t_ms),
                     *map(float, r.mag), *map(float, r.acc), float(r.temp_c)),
                )
                ids.append(int(cur.lastrowid or 0))
        return ids

    def add_reference_samples(self, session_id: int, rows: Sequence[ReferenceRow]) -> None:
        """Store a batch of raw reference frames in one transaction, in the order given
        (refused whole, with StoreError, if a number is not finite or out of range)."""
        rows = list(rows)
        reference_checks.check_samples(f"session store {self.path}", rows)
        if not rows:
            return
        with self._tx() as db:
            db.executemany(
                f"INSERT INTO reference_samples (session_id, {reference_checks.FRAME_COLUMNS}) "
                "VALUES (?,?,?,?,?,?,?,?)",
                [(session_id, float(r.host_time), int(r.seq), int(r.utc_ms),
                  *map(float, r.field_nt), float(r.temp_c)) for r in rows])

    def add_reference_status(self, session_id: int, row: ReferenceStatusRow) -> None:
        """Store one status row of the reference line (clock offset, counters)."""
        reference_checks.check_status(f"session store {self.path}", row)
        with self._tx() as db:
            db.execute(
                f"INSERT INTO reference_status (session_id, {reference_checks.STATUS_COLUMNS}) "
                f"VALUES (?{',?' * len(reference_checks.STATUS_FIELDS)})",
                (session_id, *reference_checks.status_columns(row)))

    def finish_attempt(
        self,
        attempt_id: int,
        actual: tuple[float, float, float],
        settle: dict[str, Any],
        first_reading_id: int,
        last_reading_id: int,
    ) -> None:
        """Mark an attempt complete: its acquisition readings are ids first..last."""
        with self._tx() as db:
            (n,) = db.execute(
                "SELECT COUNT(*) FROM readings WHERE attempt_id=? AND phase='acquire' "
                "AND id BETWEEN ? AND ?",
                (attempt_id, first_reading_id, last_reading_id),
            ).fetchone()
            db.execute(
                "INSERT INTO attempt_done VALUES (?,?,?,?,?,?,?,?,?)",
                (attempt_id, time.time(), *map(float, actual), json.dumps(settle, sort_keys=True),
                 first_reading_id, last_reading_id, int(n)),
            )

    def add_fit(
        self,
        session_id: int,
        options: dict[str, Any],
        result_json: str,
        verification_json: str | None,
        passed: bool | None,
        summary: dict[str, Any],
    ) -> int:
        """Store a fit as the session's next revision; returns the revision number."""
        with self._tx() as db:
            (rev,) = db.execute(
                "SELECT COALESCE(MAX(revision), 0) + 1 FROM fits WHERE session_id=?",
                (session_id,),
            ).fetchone()
            db.execute(
                "INSERT INTO fits (session_id, revision, created_at, options_json, result_json, "
                "verification_json, passed, summary_json) VALUES (?,?,?,?,?,?,?,?)",
                (session_id, rev, _now_iso(), json.dumps(options, sort_keys=True), result_json,
                 verification_json, None if passed is None else int(passed),
                 json.dumps(summary, sort_keys=True)),
            )
        return int(rev)

    # -- reading ----------------------------------------------------------------------
    def resolve(self, ref: str | int) -> int:
        """A session's id from its id or uid (or a unique uid prefix of at least 6)."""
        text = str(ref).strip()
        rows: list[Any] = []
        if text.isdigit():
            rows = self._query("SELECT id FROM sessions WHERE id=?", (int(text),))
        # A uid is hex, so a prefix may be all digits: fall back to it when no id matches.
        if not rows and len(text) >= 6:
            # substr, not LIKE: '%' and '_' in what the user typed are not wildcards.
            rows = self._query("SELECT id FROM sessions WHERE substr(uid, 1, ?) = ?",
                               (len(text), text))
            if len(rows) > 1:
                raise UnknownSessionError(
                    f"session {text!r} is ambiguous in {self.path}: {len(rows)} uids start "
                    "with it; give more of the uid")
        if len(rows) != 1:
            raise UnknownSessionError(f"no session {text!r} in {self.path}")
        return int(rows[0][0])

    def session(self, session_id: int) -> SessionInfo:
        """The metadata of one session."""
        rows = self._query(
            "SELECT id, uid, created_at, operator, unit_serial, probe_model, probe_serial, "
            "probe_firmware, bench_id, bench_json, procedure_name, procedure_text, "
            "procedure_sha256, simulated, sim_json, software_version FROM sessions WHERE id=?",
            (session_id,),
        )
        if not rows:
            raise UnknownSessionError(f"no session {session_id} in {self.path}")
        r = rows[0]
        return SessionInfo(
            id=r[0], uid=r[1], created_at=r[2], operator=r[3], unit_serial=r[4],
            probe_model=r[5], probe_serial=r[6], probe_firmware=r[7], bench_id=r[8],
            bench=self._json(r[9]), procedure_name=r[10], procedure_text=r[11],
            procedure_sha256=r[12], simulated=bool(r[13]),
            sim=None if r[14] is None else self._json(r[14]), software_version=r[15],
        )

    def session_ids(self) -> list[int]:
        """Every session id, oldest first."""
        return [int(r[0]) for r in self._query("SELECT id FROM sessions ORDER BY id")]

    def plan(self, session_id: int) -> list[PlanEntry]:
        """A session's planned attitudes in run order (with the plateau of each)."""
        return [
            PlanEntry(*r)
            for r in self._query(
                "SELECT p.idx, p.key, p.role, p.alpha_deg, p.theta_deg, p.phi_deg, "
                "q.plateau_idx FROM plan p LEFT JOIN plan_plateau q "
                "ON q.session_id = p.session_id AND q.plan_idx = p.idx "
                "WHERE p.session_id=? ORDER BY p.idx",
                (session_id,),
            )
        ]

    def plateaus(self, session_id: int) -> list[PlateauRow]:
        """A session's temperature plateaus in run order (none at room temperature)."""
        return [
            PlateauRow(int(r[0]), str(r[1]), str(r[2]), float(r[3]), self._json(r[4]))
            for r in self._query(
                "SELECT idx, key, role, setpoint_c, soak_json FROM plateaus "
                "WHERE session_id=? ORDER BY idx",
                (session_id,),
            )
        ]

    def done(self, session_id: int) -> dict[int, AttemptDone]:
        """The completing attempt of each finished plan entry, by plan index."""
        out: dict[int, AttemptDone] = {}
        for d in self.completed(session_id):
            # The engine re-acquires a finished entry only at a ramp (each visit another
            # temperature); the entry's first complete attempt is the one that finished it.
            out.setdefault(d.plan_idx, d)
        return out

    def completed(self, session_id: int) -> list[AttemptDone]:
        """Every complete attempt of a session, in the order they were recorded."""
        return [AttemptDone(
            attempt_id=r[0], plan_idx=r[1], actual=(r[2], r[3], r[4]),
            settle=self._json(r[5]), first_reading_id=r[6], last_reading_id=r[7],
            n_readings=r[8],
        ) for r in self._query(
            "SELECT d.attempt_id, a.plan_idx, d.actual_alpha_deg, d.actual_theta_deg, "
            "d.actual_phi_deg, d.settle_json, d.first_reading_id, d.last_reading_id, "
            "d.n_readings FROM attempt_done d JOIN attempts a ON a.id = d.attempt_id "
            "WHERE a.session_id=? ORDER BY d.attempt_id",
            (session_id,),
        )]

    def attempts(self, session_id: int) -> list[tuple[int, int, bool]]:
        """Every attempt of a session: (attempt id, plan index, complete)."""
        return [
            (int(r[0]), int(r[1]), bool(r[2]))
            for r in self._query(
                "SELECT a.id, a.plan_idx, d.attempt_id IS NOT NULL FROM attempts a "
                "LEFT JOIN attempt_done d ON d.attempt_id = a.id WHERE a.session_id=? "
                "ORDER BY a.id",
                (session_id,),
            )
        ]

    def next_plan_index(self, session_id: int) -> int | None:
        """The first plan entry not fully recorded, or None when all are."""
        return derived.next_plan_index(self, session_id)

    def acquisition(self, session_id: int) -> list[tuple[PlanEntry, AttemptDone, list[ReadingRow]]]:
        """The readings the fit uses: each complete attitude's acquisition readings (every
        visit at a ramp: `derived.fit_attempts`)."""
        plan = {p.idx: p for p in self.plan(session_id)}
        out = []
        for d in derived.fit_attempts(self, session_id):
            idx = d.plan_idx
            rows = self._query(
                "SELECT host_time, seq, t_ms, mx, my, mz, ax, ay, az, temp_c FROM readings "
                "WHERE attempt_id=? AND phase='acquire' AND id BETWEEN ? AND ? ORDER BY id",
                (d.attempt_id, d.first_reading_id, d.last_reading_id),
            )
            readings = [
                ReadingRow(r[0], r[1], r[2], (r[3], r[4], r[5]), (r[6], r[7], r[8]), r[9])
                for r in rows
            ]
            out.append((plan[idx], d, readings))
        return out

    def count_readings(self, session_id: int) -> int:
        """How many raw readings a session holds, of every phase and attempt."""
        return int(self._query(
            "SELECT COUNT(*) FROM readings r JOIN attempts a ON a.id = r.attempt_id "
            "WHERE a.session_id=?",
            (session_id,),
        )[0][0])

    def readings_fingerprint(self, session_id: int) -> dict[int, str]:
        """Each stored reading's id mapped to a hash of its content (for crash checks)."""
        out: dict[int, str] = {}
        for row in self._query(
            "SELECT r.id, r.attempt_id, r.phase, r.host_time, r.seq, r.t_ms, "
            "r.mx, r.my, r.mz, r.ax, r.ay, r.az, r.temp_c "
            "FROM readings r JOIN attempts a ON a.id = r.attempt_id "
            "WHERE a.session_id=? ORDER BY r.id",
            (session_id,),
        ):
            out[int(row[0])] = hashlib.sha256(repr(tuple(row)).encode()).hexdigest()[:16]
        return out

    def reference_samples(self, session_id: int) -> list[ReferenceRow]:
        """A session's reference frames in arrival order (none without a reference)."""
        return [reference_checks.frame_from_columns(r) for r in self._query(
            f"SELECT {reference_checks.FRAME_COLUMNS} FROM reference_samples "
            "WHERE session_id=? ORDER BY id", (session_id,))]

    def reference_status(self, session_id: int) -> list[ReferenceStatusRow]:
        """A session's reference status rows in the order they were stored."""
        return [
            reference_checks.status_from_columns(r) for r in self._query(
                f"SELECT {reference_checks.STATUS_COLUMNS} FROM reference_status "
                "WHERE session_id=? ORDER BY id", (session_id,))
        ]

    def events(self, session_id: int) -> list[tuple[float, str, int | None, dict[str, Any]]]:
        """A session's events in order: (host time, kind, attempt id, data)."""
        return [
            (r[0], r[1], r[2], self._json(r[3]))
            for r in self._query(
                "SELECT host_time, kind, attempt_id, data_json FROM events WHERE session_id=? "
                "ORDER BY id",
                (session_id,),
            )
        ]

    def fits(self, session_id: int) -> list[FitRevision]:
        """Every fit revision of a session, oldest first."""
        return [
            FitRevision(
                revision=r[0], created_at=r[1], options=self._json(r[2]), result_json=r[3],
                verification_json=r[4], passed=None if r[5] is None else bool(r[5]),
                summary=self._json(r[6]),
            )
            for r in self._query(
                "SELECT revision, created_at, options_json, result_json, verification_json, "
                "passed, summary_json FROM fits WHERE session_id=? ORDER BY revision",
                (session_id,),
            )
        ]

    def status(self, session_id: int) -> str:
        """A session's state, read from its events and records (see `derived.status`)."""
        return derived.status(self, session_id)

    def summary(self, session_id: int) -> SessionSummary:
        """A one-line view of a session for listings."""
        return derived.summary(self, session_id)

    # -- digest -----------------------------------------------------------------------
    def session_files(self, session_id: int) -> list[SessionFile]:
        """The files a session was run with, as stored at `run` (none before schema 2)."""
        return [
            SessionFile(kind=r[0], source=r[1], sha256=r[2], text=r[3])
            for r in self._query(
                "SELECT kind, source, sha256, text FROM session_files WHERE session_id=? "
                "ORDER BY idx",
                (session_id,),
            )
        ]

    def raw_data(self, session_id: int) -> RawData:
        """The rows the raw digest covers: identity, plan, every attempt, every reading."""
        info = self.session(session_id)
        attempts = [
            AttemptRecord(
                attempt_id=int(r[0]), plan_idx=int(r[1]), started_at=float(r[2]),
                actual=None if r[3] is None else (float(r[3]), float(r[4]), float(r[5])),
                first_reading_id=None if r[6] is None else int(r[6]),
                last_reading_id=None if r[7] is None else int(r[7]),
                n_readings=None if r[8] is None else int(r[8]),
            )
            for r in self._query(
                "SELECT a.id, a.plan_idx, a.started_at, d.actual_alpha_deg, d.actual_theta_deg, "
                "d.actual_phi_deg, d.first_reading_id, d.last_reading_id, d.n_readings "
                "FROM attempts a LEFT JOIN attempt_done d ON d.attempt_id = a.id "
                "WHERE a.session_id=? ORDER BY a.id",
                (session_id,),
            )
        ]
        readings = [
            StoredReading(int(r[0]), int(r[1]), str(r[2]), ReadingRow(
                float(r[3]), int(r[4]), int(r[5]), (float(r[6]), float(r[7]), float(r[8])),
                (float(r[9]), float(r[10]), float(r[11])), float(r[12])))
            for r in self._query(
                "SELECT r.id, r.attempt_id, r.phase, r.host_time, r.seq, r.t_ms, "
                "r.mx, r.my, r.mz, r.ax, r.ay, r.az, r.temp_c "
                "FROM readings r JOIN attempts a ON a.id = r.attempt_id "
                "WHERE a.session_id=? ORDER BY r.id",
                (session_id,),
            )
        ]
        return RawData(info, self.plan(session_id), attempts, readings,
                       self.plateaus(session_id), self.reference_samples(session_id))

    def raw_lines(self, session_id: int) -> Iterator[str]:
        """The canonical serialisation of a session's raw data (procedures.store.digest)."""
        return digest.canonical_lines(self.raw_data(session_id))

    def raw_digest(self, session_id: int) -> str:
        """SHA-256 (hex) of the canonical serialisation of a session's raw data."""
        return digest.raw_digest(self.raw_data(session_id))


if TYPE_CHECKING:  # mypy checks that the SQLite store is a complete `Store`
    _conforms: Store = SessionStore(":memory:")
