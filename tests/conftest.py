"""Fixtures shared by the tests: a real PostgreSQL for the store tests (see pg_cluster).

`pg_server` starts one throwaway cluster for the whole run (or uses MAGBENCH_TEST_PG_URL
if it is set) and exports its URL as MAGBENCH_TEST_PG_URL; `pg_url` gives each test a new,
empty database on it; `store` yields an SQLite and a PostgreSQL store in turn. Where the
server cannot be started the tests that need it fail under CI (CI=true) and skip, saying
why, elsewhere.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

from procedures.store import Store
from tests import pg_cluster

_ENV = "MAGBENCH_TEST_PG_URL"

# Timing is never pass/fail: hypothesis's 200 ms deadline per example failed a pure numpy
# test that took 387 ms on a loaded machine (105 ms when retried).
settings.register_profile("magbench", deadline=None)
settings.load_profile("magbench")


@pytest.fixture(scope="session")
def pg_server() -> Iterator[str]:
    """The URL of a PostgreSQL superuser on a server that lives for the test run."""
    given = os.environ.get(_ENV)
    if given:
        yield given
        return
    # mkdtemp, not tmp_path_factory: the server's user must reach the folder (0700 root's).
    d = Path(tempfile.mkdtemp(prefix="magbench-pg-"))
    try:
        url = pg_cluster.start(d)
    except pg_cluster.ClusterUnavailable as exc:
        shutil.rmtree(d, ignore_errors=True)
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"PostgreSQL is required under CI and could not start: {exc}")
        pytest.skip(f"PostgreSQL not available here: {exc}")
    os.environ[_ENV] = url  # subprocesses (CLI tests) inherit it
    try:
        yield url
    finally:
        os.environ.pop(_ENV, None)
        pg_cluster.stop(d)
        shutil.rmtree(d, ignore_errors=True)


def _with_db(url: str, dbname: str) -> str:
    base, _, _ = url.rpartition("/")
    return f"{base}/{dbname}"


@pytest.fixture
def pg_url(pg_server: str) -> str:
    """A new, empty database on the test server, for one test."""
    import psycopg

    name = f"t_{uuid.uuid4().hex[:16]}"
    with psycopg.connect(pg_server, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    return _with_db(pg_server, name)


@pytest.fixture(params=["sqlite", "postgres"])
def store_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """Where a new store lives: an SQLite file, then a PostgreSQL database."""
    if request.param == "sqlite":
        return str(tmp_path / "s.sqlite")
    return str(request.getfixturevalue("pg_url"))


@pytest.fixture
def store(store_url: str) -> Iterator[Store]:
    """A new, empty store on each backend in turn."""
    from procedures.store.select import open_store

    s = open_store(store_url)
    try:
        yield s
    finally:
        s.close()

