"""The session store: one append-only record of every session (see docs/procedures.md).

`Store` (interface) is what the rest of magbench asks of a store; `SessionStore` (sqlite)
is the SQLite backend; `digest` holds the canonical raw-data serialisation certificates
rely on; `migrations` the schema; `rows` the typed rows every backend returns.
"""

from __future__ import annotations

from procedures.store.digest import DIGEST_FORMAT
from procedures.store.interface import Store
from procedures.store.migrations import MIGRATIONS, SCHEMA_VERSION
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
from procedures.store.sqlite import SessionStore, default_db_path

__all__ = [
    "DIGEST_FORMAT",
    "MIGRATIONS",
    "SCHEMA_VERSION",
    "AttemptDone",
    "AttemptRecord",
    "FitRevision",
    "PlanEntry",
    "PlateauRow",
    "RawData",
    "ReadingRow",
    "ReferenceRow",
    "ReferenceStatusRow",
    "SessionFile",
    "SessionInfo",
    "SessionStore",
    "SessionSummary",
    "Store",
    "StoredReading",
    "default_db_path",
]
