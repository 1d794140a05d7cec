"""The lab database server killed mid-run (`pg_ctl stop -m immediate`, a power cut of the
server): the table stops, what was committed is kept, the run ends with the store fault in
one line and how to resume; once the server is back `magbench resume` completes the session,
each attitude recorded once and the readings committed before the cut unchanged.

The cluster is the test's own (the shared one serves the other tests) and durable (fsync and
synchronous commits on), so a commit the recorder saw is a commit the crash keeps.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import psycopg
import pytest
from sim_process import Sim, bench_file, events, magbench_sim, start, table

from procedures.store.postgres import PostgresStore
from tests import pg_cluster
from tests.store_helpers import fast_procedure_text

UNIT = "SIM0001"  # the serial `magbench sim`'s probe reports


@pytest.fixture
def own_cluster(pg_server: str) -> Iterator[tuple[Path, str]]:
    """A durable cluster of this test's own (pg_server: skip where there is no server)."""
    d = Path(tempfile.mkdtemp(prefix="magbench-pg-outage-"))
    try:
        url = pg_cluster.start(d, durable=True)
        with psycopg.connect(url, autocommit=True) as conn:
            conn.execute("CREATE DATABASE outage")
        yield d, url.rsplit("/", 1)[0] + "/outage"
    finally:
        pg_cluster.stop(d)
        shutil.rmtree(d, ignore_errors=True)


@pytest.fixture
def sim() -> Iterator[Sim]:
    with magbench_sim() as s:
        yield s


def _readings(url: str) -> int:
    try:
        with psycopg.connect(url, connect_timeout=5) as conn:
            row = conn.execute("SELECT count(*) FROM readings").fetchone()
    except psycopg.Error:  # the schema is not there yet
        return 0
    return int(row[0]) if row else 0


@pytest.mark.slow
def test_the_database_server_killed_mid_run_stops_the_table_and_the_run_resumes(
        tmp_path, own_cluster, sim):
    d, url = own_cluster
    (tmp_path / "slow.toml").write_text(fast_procedure_text(readings=300))  # 3 s per attitude
    bench = bench_file(tmp_path, sim.port, sim.probe)
    log = tmp_path / "ev.jsonl"
    run = start(["run", "--procedure", str(tmp_path / "slow.toml"), "--unit", UNIT,
                 "--bench", str(bench), "--db", url, "--events", str(log), "--quiet"])
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # two attitudes recorded, the third acquiring
            assert run.poll() is None, run.communicate()
            ev = [e for e in events(log) if e["kind"] != "reading"]
            if (sum(e["kind"] == "recorded" for e in ev) >= 2 and ev[-1]["kind"] == "acquire"
                    and _readings(url) > 0):
                break
            time.sleep(0.02)
        else:
            pytest.fail("the run never reached its third acquisition")
        time.sleep(0.5)  # mid-acquisition: readings are being committed
        with PostgresStore(url, create=False) as store:
            committed = store.readings_fingerprint(1)
        pg_cluster.crash(d)
        out, err = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert "Traceback" not in err, err
    assert run.returncode == 2, (out, err)
    text = out + err
    assert "session store postgresql://" in text and "magbench-test" not in text, text
    assert "resume with: magbench resume 1" in text, text
    with table(sim) as t:  # the table was stopped, not left running its move
        a = t.status()
        time.sleep(0.3)
        b = t.status()
    assert not a.moving and not b.moving
    announced = {int(e["id"]) for e in events(log) if e["kind"] == "reading"}

    pg_cluster.restart(d)
    with PostgresStore(url, create=False) as store:
        after_crash = store.readings_fingerprint(1)
        assert store.next_plan_index(1) is not None
    assert all(after_crash.get(i) == h for i, h in committed.items())  # nothing lost
    assert announced <= set(after_crash)  # every reading the run said it stored is there

    resumed = start(["resume", "1", "--db", url, "--quiet"])  # the bench stored at run
    out, err = resumed.communicate(timeout=240)
    assert resumed.returncode in (0, 1), (out, err)
    with PostgresStore(url, create=False) as store:
        plan = store.plan(1)
        complete = [idx for _, idx, done in store.attempts(1) if done]
        assert sorted(complete) == [p.idx for p in plan]  # every attitude recorded once
        final = store.readings_fingerprint(1)
        assert store.status(1) == "complete" and store.fits(1)
    assert all(final.get(i) == h for i, h in after_crash.items())  # committed unchanged
