"""Which backend holds a store: a `postgresql://` URL is a PostgreSQL database, anything
else an SQLite file; no store named means MAGBENCH_DB, else the user's default file."""

from __future__ import annotations

import os
from pathlib import Path

from procedures.store.interface import Store
from procedures.store.sqlite import SessionStore, default_db_path

#: the environment variable naming the store when no --db is given
DB_ENV = "MAGBENCH_DB"

URL_SCHEMES = ("postgresql://", "postgres://")


def is_url(db: object) -> bool:
    """Whether `db` names a PostgreSQL store (a postgresql:// URL)."""
    return isinstance(db, str) and db.startswith(URL_SCHEMES)


def resolve_db(db: str | Path | None = None) -> str | Path:
    """The store `db` names: a URL as given, a file as a Path; None is MAGBENCH_DB or the
    default file."""
    if db is None or db == "":
        db = os.environ.get(DB_ENV) or default_db_path()
    return db if is_url(db) else Path(db)


def db_arg(text: str) -> str | Path:
    """argparse type of --db: a PostgreSQL URL stays text, anything else is a path."""
    return text if is_url(text) else Path(text)


def open_store(db: str | Path | None = None, create: bool = True,
               read_only: bool = False) -> Store:
    """The store `db` names (see `resolve_db`), opened on its backend. `read_only` (the
    commands that only read) opens an SQLite file without write access and never migrates
    it (`SessionStore`); a PostgreSQL store is opened as with `create=False` (as yet)."""
    where = resolve_db(db)
    if isinstance(where, str):
        from procedures.store.postgres import PostgresStore  # psycopg only when asked for

        return PostgresStore(where, create=create and not read_only)
    return SessionStore(where, create=create, read_only=read_only)


def read_notice(store: Store) -> str | None:
    """The line a read command prints (stderr) when the store it reads is an older schema
    read through an upgraded copy (`SessionStore.notice`); None otherwise."""
    return store.notice if isinstance(store, SessionStore) else None
