"""The session store's schema, as migrations applied in order (a file records which ran).

A new schema version appends a migration here and never edits one: a store written by an
older magbench is brought up to date when it is opened.
"""

from __future__ import annotations

import sqlite3

from procedures.store.reference_checks import (
    MAX_CLOCK_S,
    MAX_FIELD_NT,
    MAX_HOST_TIME_S,
    MAX_TEMP_C,
    MIN_TEMP_C,
    STATUS_COUNTERS,
)


def _append_only(tables: tuple[str, ...]) -> str:
    """Triggers that refuse UPDATE and DELETE on each table."""
    return "".join(
        f"""
CREATE TRIGGER {t}_no_update BEFORE UPDATE ON {t}
BEGIN SELECT RAISE(ABORT, 'append-only table {t}: rows are never changed'); END;
CREATE TRIGGER {t}_no_delete BEFORE DELETE ON {t}
BEGIN SELECT RAISE(ABORT, 'append-only table {t}: rows are never deleted'); END;
"""
        for t in tables
    )


_APPEND_ONLY = ("sessions", "plan", "attempts", "attempt_done", "readings", "events", "fits")

_V1 = """
CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    uid TEXT NOT NULL UNIQUE,
    created_at TEXT NOT NULL,
    operator TEXT NOT NULL,
    unit_serial TEXT NOT NULL,
    probe_model TEXT NOT NULL,
    probe_serial TEXT NOT NULL,
    probe_firmware TEXT NOT NULL,
    bench_id TEXT NOT NULL,
    bench_json TEXT NOT NULL,
    procedure_name TEXT NOT NULL,
    procedure_text TEXT NOT NULL,
    procedure_sha256 TEXT NOT NULL,
    simulated INTEGER NOT NULL,
    sim_json TEXT,
    software_version TEXT NOT NULL
);
CREATE TABLE plan (
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    idx INTEGER NOT NULL,
    key TEXT NOT NULL,
    role TEXT NOT NULL CHECK (role IN ('fit', 'verify')),
    alpha_deg REAL NOT NULL,
    theta_deg REAL NOT NULL,
    phi_deg REAL NOT NULL,
    PRIMARY KEY (session_id, idx)
);
CREATE TABLE attempts (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    plan_idx INTEGER NOT NULL,
    started_at REAL NOT NULL,
    FOREIGN KEY (session_id, plan_idx) REFERENCES plan(session_id, idx)
);
CREATE TABLE attempt_done (
    attempt_id INTEGER PRIMARY KEY REFERENCES attempts(id),
    done_at REAL NOT NULL,
    actual_alpha_deg REAL NOT NULL,
    actual_theta_deg REAL NOT NULL,
    actual_phi_deg REAL NOT NULL,
    settle_json TEXT NOT NULL,
    first_reading_id INTEGER NOT NULL,
    last_reading_id INTEGER NOT NULL,
    n_readings INTEGER NOT NULL
);
CREATE TABLE readings (
    id INTEGER PRIMARY KEY,
    attempt_id INTEGER NOT NULL REFERENCES attempts(id),
    phase TEXT NOT NULL,
    host_time REAL NOT NULL,
    seq INTEGER NOT NULL,
    t_ms INTEGER NOT NULL,
    mx REAL NOT NULL, my REAL NOT NULL, mz REAL NOT NULL,
    ax REAL NOT NULL, ay REAL NOT NULL, az REAL NOT NULL,
    temp_c REAL NOT NULL
);
CREATE INDEX readings_attempt ON readings(attempt_id, phase);
CREATE TABLE events (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    host_time REAL NOT NULL,
    kind TEXT NOT NULL,
    attempt_id INTEGER REFERENCES attempts(id),
    data_json TEXT NOT NULL
);
CREATE INDEX events_session ON events(session_id, id);
CREATE TABLE fits (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    revision INTEGER NOT NULL,
    created_at TEXT NOT NULL,
    options_json TEXT NOT NULL,
    result_json TEXT NOT NULL,
    verification_json TEXT,
    passed INTEGER,
    summary_json TEXT NOT NULL,
    UNIQUE (session_id, revision)
);
""" + _append_only(_APPEND_ONLY)

# v2: the files a session was run with (device profiles), so `resume` need not re-read them.
_V2 = """
CREATE TABLE session_files (
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    idx INTEGER NOT NULL,
    kind TEXT NOT NULL,
    source TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    text TEXT NOT NULL,
    PRIMARY KEY (session_id, idx)
);
""" + _append_only(("session_files",))

# v3: temperature plateaus; a plan entry run at a plateau has a row in plan_plateau (an
# entry without one runs at room temperature, as every entry of an older session does).
_V3 = """
CREATE TABLE plateaus (
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    idx INTEGER NOT NULL,
    key TEXT NOT NULL,
    role TEXT NOT NULL CHECK (role IN ('fit', 'verify')),
    setpoint_c REAL NOT NULL,
    soak_json TEXT NOT NULL,
    PRIMARY KEY (session_id, idx)
);
CREATE TABLE plan_plateau (
    session_id INTEGER NOT NULL,
    plan_idx INTEGER NOT NULL,
    plateau_idx INTEGER NOT NULL,
    PRIMARY KEY (session_id, plan_idx),
    FOREIGN KEY (session_id, plan_idx) REFERENCES plan(session_id, idx),
    FOREIGN KEY (session_id, plateau_idx) REFERENCES plateaus(session_id, idx)
);
""" + _append_only(("plateaus", "plan_plateau"))

# v5 (v4 is the lab database's own, pg_schema.PG_ONLY): a reference magnetometer's raw
# frames as they arrived (its own axes and clock; `id` keeps the arrival order) and its
# line's status rows. A non-finite number cannot pass a CHECK: SQLite stores NaN as NULL
# (refused by NOT NULL) and abs(inf) is above every bound. The bounds are
# reference_checks' (what the stores refuse before writing).
def _bounded(col: str, lo: float, hi: float) -> str:
    return f"{col} REAL NOT NULL CHECK ({col} BETWEEN {lo!r} AND {hi!r})"


_COUNTERS = ",\n    ".join(f"{c} INTEGER NOT NULL CHECK ({c} >= 0)" for c in STATUS_COUNTERS)
_V5 = f"""
CREATE TABLE reference_samples (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    {_bounded("host_time", 0.0, MAX_HOST_TIME_S)},
    seq INTEGER NOT NULL CHECK (seq >= 0),
    utc_ms INTEGER NOT NULL CHECK (utc_ms >= 0),
    {_bounded("fx", -MAX_FIELD_NT, MAX_FIELD_NT)},
    {_bounded("fy", -MAX_FIELD_NT, MAX_FIELD_NT)},
    {_bounded("fz", -MAX_FIELD_NT, MAX_FIELD_NT)},
    {_bounded("temp_c", MIN_TEMP_C, MAX_TEMP_C)}
);
CREATE INDEX reference_samples_session ON reference_samples(session_id, id);
CREATE TABLE reference_status (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    {_bounded("at", 0.0, MAX_HOST_TIME_S)},
    offset_s REAL CHECK (offset_s BETWEEN {-MAX_CLOCK_S!r} AND {MAX_CLOCK_S!r}),
    median_latency_s REAL CHECK (median_latency_s BETWEEN 0.0 AND {MAX_CLOCK_S!r}),
    {_COUNTERS}
);
CREATE INDEX reference_status_session ON reference_status(session_id, id);
""" + _append_only(("reference_samples", "reference_status"))

# v6: a session's attempts found through an index: every read of one session starts from
# its attempts (done, acquisition, the raw digest's readings), which without it walked every
# stored attempt, or every stored reading, so a pass over all sessions was quadratic.
_V6 = """
CREATE INDEX attempts_session ON attempts(session_id);
"""

# (version, description, SQL); a new schema version appends here and never edits a row.
MIGRATIONS: list[tuple[int, str, str]] = [
    (1, "initial schema", _V1),
    (2, "files a session was run with (device profiles)", _V2),
    (3, "temperature plateaus of a session's plan", _V3),
    (5, "reference magnetometer frames and line status", _V5),
    (6, "index of attempts by session", _V6),
]
SCHEMA_VERSION = MIGRATIONS[-1][0]



def split_sql(script: str) -> list[str]:
    """Split a migration script into statements (triggers keep their inner ';')."""
    out: list[str] = []
    buf = ""
    for line in script.splitlines(keepends=True):
        buf += line
        if sqlite3.complete_statement(buf):
            if buf.strip():
                out.append(buf.strip())
            buf = ""
    if buf.strip():
        out.append(buf.strip())
    return out
