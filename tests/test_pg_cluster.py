"""The throwaway PostgreSQL the store tests run against: on loopback only, not as root,
and a fresh database per test."""

from __future__ import annotations

import psycopg


def test_the_test_server_listens_on_loopback_and_not_as_root(pg_server):
    with psycopg.connect(pg_server) as conn:
        listen = conn.execute("SELECT current_setting('listen_addresses')").fetchone()
        pid = conn.execute("SELECT pg_backend_pid()").fetchone()
        assert pid is not None
        # while connected: the backend process ends with its connection
        with open(f"/proc/{pid[0]}/status") as f:
            uid = next(int(line.split()[1]) for line in f if line.startswith("Uid:"))
    assert listen == ("127.0.0.1",)
    assert uid != 0  # the server refuses root; the cluster runs as an unprivileged user


def test_each_test_gets_an_empty_database(pg_url, pg_server):
    with psycopg.connect(pg_url) as conn:
        tables = conn.execute("SELECT count(*) FROM information_schema.tables "
                              "WHERE table_schema = 'public'").fetchone()
        name = conn.execute("SELECT current_database()").fetchone()
    assert tables == (0,)
    assert name is not None and name[0] != pg_server.rsplit("/", 1)[1]
