"""No command writes over its own input, the session store, the register or a
certificate, however the path is spelled (a symlink, a hard link, a relative path); each
refusal is one line and exit code 2, and the file is byte-identical afterwards. Outputs are
written atomically."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from cert_sessions import record_session, write_lab

from procedures import outputs
from procedures.bench import sim_bench
from procedures.errors import ProceduresInputError

REPO = Path(__file__).resolve().parents[1]


def cli(*argv: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *map(str, argv)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def refused(r: subprocess.CompletedProcess[str], name: object) -> None:
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stderr.startswith("magbench: error: ") and str(name) in r.stderr
    assert "Traceback" not in r.stderr


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A recorded, fitted session with one certificate issued (so the register exists),
    and its fit readings exported."""
    d = tmp_path_factory.mktemp("outputs")
    write_lab(d)
    db = d / "s.sqlite"
    record_session(db, per_attitude=2, n_verify=6)
    r = cli("certificate", 1, "--db", db, "--out", d / "cert")
    assert r.returncode == 0, r.stderr
    r = cli("export", 1, "--db", db, "--csv", d / "fit.csv", "--role", "fit")
    assert r.returncode == 0, r.stderr
    return d, db


def snapshot(*paths: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in paths}


def test_export_over_its_own_store_is_refused(store):
    d, db = store
    before = snapshot(db)
    refused(cli("export", 1, "--csv", db, "--db", db), db)
    assert snapshot(db) == before


@pytest.mark.parametrize("how", ["symlink", "hardlink", "relative", "dotted"])
def test_export_over_the_store_by_another_name_is_refused(store, how):
    d, db = store
    before = snapshot(db)
    if how == "symlink":
        target = d / f"link-{how}.csv"
        target.unlink(missing_ok=True)
        target.symlink_to(db)
    elif how == "hardlink":
        target = d / "hard.csv"
        target.unlink(missing_ok=True)
        os.link(db, target)
    elif how == "relative":
        target = Path(os.path.relpath(db, REPO))
    else:
        target = d / "cert" / ".." / "." / db.name
    r = cli("export", 1, "--csv", target, "--db", db)
    refused(r, target)
    assert snapshot(db) == before


def test_export_over_the_register_is_refused(store):
    d, db = store
    reg = d / "certificates.sqlite"
    before = snapshot(reg)
    refused(cli("export", 1, "--truth", reg, "--db", db), reg)
    assert snapshot(reg) == before


def test_export_of_csv_and_truth_to_one_file_is_refused_before_either_is_written(store):
    d, db = store
    out = d / "both.csv"
    refused(cli("export", 1, "--csv", out, "--truth", out, "--db", db), out)
    assert not out.exists()


def test_certificate_with_the_store_as_register_is_refused(store):
    d, db = store
    before = snapshot(db)
    refused(cli("certificate", 1, "--db", db, "--register", db, "--out", d / "c2"), db)
    assert snapshot(db) == before


def _fit(csv: Path, out: Path) -> subprocess.CompletedProcess[str]:
    f = sim_bench().field
    return cli("fit", csv, "--field-nt", f.total_nt, "--dip-deg", f.dip_deg, "--out", out)


@pytest.mark.parametrize("how", ["same", "symlink", "relative"])
def test_fit_over_its_readings_is_refused(store, how):
    d, _ = store
    csv = d / "fit.csv"
    before = snapshot(csv)
    if how == "same":
        out = csv
    elif how == "symlink":
        out = d / "result-link.json"
        out.unlink(missing_ok=True)
        out.symlink_to(csv)
    else:
        out = Path(os.path.relpath(csv, REPO))
    refused(_fit(csv, out), out)
    assert snapshot(csv) == before


def test_fit_writes_its_result_next_to_the_readings(store):
    d, _ = store
    r = _fit(d / "fit.csv", d / "result.json")
    assert r.returncode == 0, r.stderr
    assert (d / "result.json").read_text().lstrip().startswith("{")
    assert not [p for p in d.iterdir() if p.name.endswith(".tmp")]  # no temporary left


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    out = tmp_path / "result.json"
    out.write_text("old\n")

    def disk_full(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(outputs.os, "fsync", disk_full)
    with pytest.raises(ProceduresInputError, match="result.json: cannot write"):
        outputs.write_atomic(out, "new\n")
    assert out.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_an_exclusive_write_never_replaces_a_file(tmp_path):
    out = tmp_path / "TCL-000001.json"
    out.write_text("issued\n")
    with pytest.raises(outputs.OutputRefused, match="already exists"):
        outputs.write_atomic(out, "again\n", exclusive=True)
    assert out.read_text() == "issued\n"


def test_export_over_an_issued_certificate_is_refused(store):
    d, db = store
    cert = next((d / "cert").glob("*.json"))
    before = snapshot(cert)
    refused(cli("export", 1, "--csv", cert, "--db", db), cert)
    assert snapshot(cert) == before
