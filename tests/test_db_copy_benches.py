"""A second bench onto the lab database: two benches' SQLite stores (real recorded
sessions, certificates issued from each bench's own register) copied into one PostgreSQL
database through `magbench db copy`. Each bench numbered its attempts and readings from 1,
so the second copy used to be refused; the copies keep their digests, every certificate
verifies against the lab database (whose register received each bench's file), and a
second copy adds nothing."""

from __future__ import annotations

import json
from pathlib import Path

import psycopg
from cert_sessions import record_session, write_lab

from procedures.certify import issue
from procedures.store import SessionStore
from procedures.store.postgres import PostgresStore
from tests.test_db_copy import TABLES, row_counts, summary
from tests.test_store_cli_faults import magbench

SEEDS = {"a": (11, 12), "b": (21, 22)}


def make_bench(folder: Path, seeds: tuple[int, ...]) -> tuple[Path, list[Path]]:
    """A bench's folder: its store of recorded sessions, its lab file, its register and
    one certificate per session."""
    folder.mkdir()
    write_lab(folder)
    db = folder / "bench.sqlite"
    certs = []
    for seed in seeds:
        sid = record_session(db, seed=seed, per_attitude=2, n_verify=6, serial=f"SN-{seed}")
        certs.append(issue(db, sid, folder / "certs").json)
    return db, certs


def digests(db: Path) -> dict[str, str]:
    with SessionStore(db, create=False) as s:
        return {s.session(i).uid: s.raw_digest(i) for i in s.session_ids()}


def test_two_benches_copied_into_one_lab_database_keep_digests_and_certificates(
        tmp_path, pg_url):
    benches = {name: make_bench(tmp_path / name, seeds) for name, seeds in SEEDS.items()}
    # the two benches numbered their rows, and their certificates, from 1 alike
    assert [c.name for c in benches["a"][1]] == [c.name for c in benches["b"][1]]
    for name in benches:
        r = magbench("db", "copy", str(benches[name][0]), "--to", pg_url, timeout=300)
        assert r.returncode == 0, r.stderr
        assert summary(r.stdout) == (2, 0)

    with PostgresStore(pg_url, create=False) as lab:
        here = lab.session_uids()
        assert len(here) == 4
        for db, _ in benches.values():
            for uid, d in digests(db).items():
                assert lab.raw_digest(here[uid]) == d
    # every certificate verifies against the lab database alone: its register holds both
    # benches' numbers (the same TCL-000001 twice, told apart by the session)
    for name, (_db, certs) in benches.items():
        for cert in certs:
            r = magbench("verify", str(cert), "--db", pg_url, timeout=300)
            assert r.returncode == 0, (name, r.stdout, r.stderr)
            assert r.stdout.splitlines()[0].endswith(": intact")
            assert "raw-data digest matches" in r.stdout
            assert "issued with this digest" in r.stdout

    before = row_counts(pg_url), register_counts(pg_url)
    assert before[1] == {"certificate_imported": 4, "certificate_imported_issued": 4}
    for db, _ in benches.values():
        again = magbench("db", "copy", str(db), "--to", pg_url, timeout=300)
        assert again.returncode == 0, again.stderr
        assert summary(again.stdout) == (0, 2)
        assert "0 numbers and 0 issue records added to the lab register, 2 already" in (
            again.stdout)
    assert (row_counts(pg_url), register_counts(pg_url)) == before
    assert before[0]["sessions"] == 4 and set(before[0]) == set(TABLES)

    # a new certificate of a copied session, issued on the lab database, takes a number
    # none of the benches gave out, and replaces the one its bench issued
    lab = write_lab(tmp_path)
    first = benches["a"][1][0]
    uid = json.loads(first.read_text())["certificate"]["session"]
    r = magbench("certificate", uid, "--db", pg_url, "--lab", str(lab), "--out",
                 str(tmp_path / "lab-certs"), timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("certificate TCL-000003:")
    new = json.loads((tmp_path / "lab-certs" / "TCL-000003.json").read_text())
    assert new["certificate"]["replaces"] == [first.stem]
    ok = magbench("verify", str(tmp_path / "lab-certs" / "TCL-000003.json"), "--db", pg_url)
    assert ok.returncode == 0, ok.stdout


def register_counts(url: str) -> dict[str, int]:
    with psycopg.connect(url, autocommit=True) as conn:
        return {t: conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]
                for t in ("certificate_imported", "certificate_imported_issued")}


def test_a_copied_session_keeps_its_ids_where_its_certificate_names_them(tmp_path, pg_url):
    # The lab database already holds a session recorded there (its ids 1..): the bench's
    # readings take other ids here, and keep theirs as the ids the digest and the
    # certificate's per-reading digests name.
    db, _ = make_bench(tmp_path / "a", (11,))
    with PostgresStore(pg_url) as lab:
        record_session(pg_url, seed=5, per_attitude=2, n_verify=6)
        assert len(lab.session_ids()) == 1
    assert magbench("db", "copy", str(db), "--to", pg_url, timeout=300).returncode == 0
    with SessionStore(db, create=False) as src, PostgresStore(pg_url, create=False) as lab:
        uid = src.session(1).uid
        new = lab.session_uids()[uid]
        assert list(lab.raw_lines(new)) == list(src.raw_lines(1))
        assert lab.readings_fingerprint(new) == src.readings_fingerprint(1)
        # the same readings for the fit, by the same recorded-with reading ids
        assert [(p, d.first_reading_id, d.last_reading_id, d.n_readings, rows)
                for p, d, rows in lab.acquisition(new)] == [
            (p, d.first_reading_id, d.last_reading_id, d.n_readings, rows)
            for p, d, rows in src.acquisition(1)]
        assert lab.status(new) == src.status(1)
    with psycopg.connect(pg_url, autocommit=True) as conn:
        (clash,) = conn.execute(
            "SELECT COUNT(*) FROM readings r JOIN attempts a ON a.id = r.attempt_id "
            "WHERE a.session_id = %s AND r.origin_id <> r.id", (new,)).fetchone()
    assert clash > 0  # renumbered here, yet digested with the bench's ids
