"""`magbench certificate` and `magbench verify` through the CLI, on a real session store."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from cert_sessions import record_session, write_lab

from app.cli import main
from reports import digest
from reports.register import CertificateRegister


@pytest.fixture()
def bench(tmp_path, capsys):
    write_lab(tmp_path)
    db = tmp_path / "s.sqlite"
    sid = record_session(db, per_attitude=4, n_verify=6)
    assert main(["certificate", str(sid), "--db", str(db), "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    number = out.split()[1].rstrip(":")
    return tmp_path, db, tmp_path / "out" / f"{number}.json", number


def run(capsys, *argv):
    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_an_untouched_certificate_is_intact(bench, capsys):
    _, db, cert, number = bench
    code, out, _ = run(capsys, "verify", str(cert), "--db", str(db))
    assert code == 0
    assert out.splitlines()[0] == f"{number}: intact"
    assert "raw-data digest matches" in out and "content digest matches" in out


def test_a_changed_coefficient_in_the_json_is_reported_with_its_field(bench, capsys):
    _, db, cert, number = bench
    c = json.loads(cert.read_text())
    old = c["results"]["magnetometer"]["matrix"][1][2]
    c["results"]["magnetometer"]["matrix"][1][2] = round(old + 1e-4, 9)
    cert.write_text(json.dumps(c, indent=2))
    code, out, _ = run(capsys, "verify", str(cert), "--db", str(db))
    assert code == 1
    assert out.splitlines()[0] == f"{number}: ALTERED"
    assert "content altered" in out
    line = next(x for x in out.splitlines() if "results.magnetometer.matrix[1][2]" in x)
    assert json.dumps(round(old + 1e-4, 9)) in line and json.dumps(old) in line


def test_a_resealed_forgery_is_caught_by_the_register_and_the_store(bench, capsys):
    _, db, cert, _ = bench
    c = json.loads(cert.read_text())
    c["results"]["accelerometer"]["offset_vector"][0] += 0.001
    cert.write_text(json.dumps(digest.seal(c), indent=2))  # digest recomputed by the forger
    code, out, _ = run(capsys, "verify", str(cert), "--db", str(db))
    assert code == 1
    assert "content digest matches" in out  # the forger's own digest is consistent...
    assert "the register" in out and "recorded content digest" in out  # ...but not issued
    assert "results.accelerometer.offset_vector[0]" in out


def _tamper(db, sql, trigger):
    con = sqlite3.connect(db)
    con.execute(f"DROP TRIGGER {trigger}")
    con.execute(sql)
    con.commit()
    con.close()


def test_a_changed_reading_in_the_database_is_named(bench, capsys):
    _, db, cert, _ = bench
    con = sqlite3.connect(db)
    rid, = con.execute("SELECT id FROM readings ORDER BY id DESC LIMIT 1 OFFSET 2").fetchone()
    con.close()
    _tamper(db, f"UPDATE readings SET mz = mz + 25 WHERE id = {rid}", "readings_no_update")
    code, out, _ = run(capsys, "verify", str(cert), "--db", str(db))
    assert code == 1
    assert "raw data altered" in out
    line = next(x for x in out.splitlines() if f"reading {rid} " in x)
    assert "verify-" in line and "changed" in line


def test_a_deleted_reading_is_named(bench, capsys):
    _, db, cert, _ = bench
    _tamper(db, "DELETE FROM readings WHERE id = 3", "readings_no_delete")
    code, out, _ = run(capsys, "verify", str(cert), "--db", str(db))
    assert code == 1
    assert "reading 3 is gone" in out


def test_a_changed_fit_in_the_database_is_reported_as_differing_coefficients(bench, capsys):
    _, db, cert, _ = bench
    con = sqlite3.connect(db)
    text, = con.execute("SELECT result_json FROM fits WHERE revision = 1").fetchone()
    con.close()
    res = json.loads(text)
    res["magnetometer"]["offset"][2] += 5.0
    _tamper(db, "UPDATE fits SET result_json = '" + json.dumps(res) + "' WHERE revision = 1",
            "fits_no_update")
    code, out, _ = run(capsys, "verify", str(cert), "--db", str(db))
    assert code == 1
    assert "raw-data digest matches" in out
    assert "results.magnetometer.offset_vector[2]" in out


@pytest.mark.parametrize("text, expect", [
    ("{not json", "line 1, column 2: not valid JSON"),
    ('{"schema_version": 1}', "field '(top level)'"),
])
def test_a_broken_certificate_file_is_a_one_line_error(bench, capsys, text, expect):
    tmp, db, _, _ = bench
    bad = tmp / "bad.json"
    bad.write_text(text)
    code, out, err = run(capsys, "verify", str(bad), "--db", str(db))
    assert code == 2
    assert err.startswith(f"magbench: error: {bad}") and expect in err
    assert len(err.strip().splitlines()) == 1


def test_a_wrong_field_type_names_the_field(bench, capsys):
    _, db, cert, _ = bench
    c = json.loads(cert.read_text())
    c["results"]["magnetometer"]["matrix"][0][0] = "1.0"
    cert.write_text(json.dumps(c))
    code, _, err = run(capsys, "verify", str(cert), "--db", str(db))
    assert code == 2
    assert "field 'results.magnetometer.matrix[0][0]'" in err


def test_certificate_without_a_lab_file_or_with_a_bad_revision_is_a_clear_error(
    bench, capsys, tmp_path_factory
):
    tmp, db, _, _ = bench
    code, _, err = run(capsys, "certificate", "1", "--db", str(db), "--revision", "9",
                       "--out", str(tmp / "o"))
    assert code == 2 and "--revision 9: session 1 has fit revisions 1" in err
    (tmp / "lab.toml").unlink()
    code, _, err = run(capsys, "certificate", "1", "--db", str(db), "--out", str(tmp / "o"))
    assert code == 2 and "no lab file: pass --lab FILE" in err


def test_a_bad_lab_file_names_its_line(bench, capsys):
    tmp, db, _, _ = bench
    lab = tmp / "lab.toml"
    lab.write_text(lab.read_text().replace("axis_accuracy_deg = 0.01",
                                           'axis_accuracy_deg = "tiny"'))
    code, _, err = run(capsys, "certificate", "1", "--db", str(db), "--out", str(tmp / "o"))
    assert code == 2
    line = next(i for i, x in enumerate(lab.read_text().splitlines(), 1) if "tiny" in x)
    assert f"lab.toml:{line}: turntable.axis_accuracy_deg: expected a number" in err


def test_numbers_continue_after_a_failed_issue_and_are_never_reused(bench, capsys):
    tmp, db, _, number = bench
    bad_tpl = tmp / "bad.typ"
    bad_tpl.write_text("#let x = (\n")
    code, _, err = run(capsys, "certificate", "1", "--db", str(db), "--out", str(tmp / "o"),
                       "--template", str(bad_tpl))
    assert code == 2 and "bad.typ: template does not compile: line" in err
    code, out, _ = run(capsys, "certificate", "1", "--db", str(db), "--out", str(tmp / "o"))
    assert code == 0
    seq = int(number.split("-")[1])
    # The failed attempt voided seq + 1; the next certificate gets seq + 2.
    assert out.split()[1].rstrip(":") == f"TCL-{seq + 2:06d}"


def test_a_missing_store_is_named(bench, capsys):
    tmp, _, cert, _ = bench
    for argv in (["verify", str(cert)], ["certificate", "1", "--out", str(tmp / "o")]):
        code, _, err = run(capsys, *argv, "--db", str(tmp / "nope.sqlite"))
        assert code == 2 and err.strip() == f"magbench: error: --db {tmp / 'nope.sqlite'}: " \
            "no session store there"


def test_a_session_without_a_fit_names_the_command_that_fits_it(tmp_path, capsys):
    write_lab(tmp_path)
    db = tmp_path / "s.sqlite"
    sid = record_session(db, per_attitude=2, n_verify=0, fits=0)
    code, _, err = run(capsys, "certificate", str(sid), "--db", str(db),
                       "--out", str(tmp_path / "o"))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"run `magbench reanalyze {sid}` first" in err


# --- verify is honest: what it could not check is said, and never reported intact -------
REPO = Path(__file__).resolve().parents[1]


def cli(*argv: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *map(str, argv)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def reseal(cert: Path, edit) -> None:
    c = json.loads(cert.read_text(encoding="utf-8"))
    edit(c)
    cert.write_text(json.dumps(digest.seal(c), indent=2, ensure_ascii=False), encoding="utf-8")


def test_without_the_register_a_resealed_customer_edit_is_not_reported_intact(bench):
    tmp, db, cert, number = bench
    (tmp / "certificates.sqlite").rename(tmp / "elsewhere.sqlite")
    reseal(cert, lambda c: c["customer"].update(name="Someone Else Ltd"))
    r = cli("verify", cert, "--db", db)
    assert r.returncode == 3, r.stdout
    assert r.stdout.splitlines()[0] == f"{number}: NOT FULLY CHECKED"
    assert "intact" not in r.stdout
    assert "not checked: no certificate register at" in r.stdout


def test_a_certificate_missing_from_the_register_is_not_reported_intact(bench):
    tmp, db, cert, number = bench
    other = tmp / "other-lab.sqlite"
    CertificateRegister(other).close()
    reseal(cert, lambda c: c["people"].update(authoriser="A. Forger"))
    r = cli("verify", cert, "--db", db, "--register", other)
    assert r.returncode == 3, r.stdout
    assert f"not checked: {number} is not in the register {other}" in r.stdout
    assert "intact" not in r.stdout


def test_a_void_number_is_altered(bench, capsys):
    tmp, db, cert, number = bench
    bad_tpl = tmp / "bad.typ"
    bad_tpl.write_text("#let x = (\n")
    code, _, _ = run(capsys, "certificate", "1", "--db", str(db), "--out", str(tmp / "o"),
                     "--template", str(bad_tpl))
    assert code == 2
    void = f"TCL-{int(number.split('-')[1]) + 1:06d}"
    reseal(cert, lambda c: c["certificate"].update(number=void))
    r = cli("verify", cert, "--db", db)
    assert r.returncode == 1
    assert f"{void} was reserved but never issued" in r.stdout


def test_a_changed_pdf_is_caught(bench):
    _, db, cert, number = bench
    pdf = cert.with_suffix(".pdf")
    assert cli("verify", cert, "--db", db).returncode == 0  # the PDF is checked
    pdf.write_bytes(pdf.read_bytes().replace(b"/Producer", b"/Producex", 1) + b"%\n")
    r = cli("verify", cert, "--db", db)
    assert r.returncode == 1, r.stdout
    assert r.stdout.splitlines()[0] == f"{number}: ALTERED"
    assert f"{pdf}: PDF altered" in r.stdout


def test_a_pdf_digest_changed_in_the_json_is_caught_by_the_register(bench):
    _, db, cert, _ = bench
    c = json.loads(cert.read_text())
    c["digests"]["pdf_sha256"] = "0" * 64
    cert.write_text(json.dumps(c, indent=2))
    r = cli("verify", cert, "--db", db)
    assert r.returncode == 1
    assert "digests.pdf_sha256: the certificate states 000" in r.stdout


def test_a_missing_pdf_is_not_checked_and_a_named_missing_pdf_is_an_error(bench):
    tmp, db, cert, _ = bench
    cert.with_suffix(".pdf").rename(tmp / "moved.pdf")
    r = cli("verify", cert, "--db", db)
    assert r.returncode == 3 and "not checked: no PDF at" in r.stdout
    assert cli("verify", cert, "--db", db, "--pdf", tmp / "moved.pdf").returncode == 0
    r = cli("verify", cert, "--db", db, "--pdf", tmp / "nope.pdf")
    assert r.returncode == 2 and r.stderr.strip() == \
        f"magbench: error: --pdf {tmp / 'nope.pdf'}: no such file"


@pytest.mark.parametrize("damage", ["latin-1", "truncated", "empty", "binary"])
def test_an_unreadable_certificate_file_is_one_line(bench, damage):
    tmp, db, cert, _ = bench
    text = cert.read_bytes()
    bad = tmp / f"{damage}.json"
    bad.write_bytes({
        "latin-1": text.replace(b'"Example Drilling Ltd"', '"Bohrtechnik Müller"'.encode(
            "latin-1")),
        "truncated": text[: len(text) // 2],
        "empty": b"",
        "binary": bytes(range(256)),
    }[damage])
    r = cli("verify", bad, "--db", db)
    assert r.returncode == 2, r.stdout
    assert r.stderr.startswith(f"magbench: error: {bad}") and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


OLD_REGISTER = """
CREATE TABLE numbers (lab TEXT NOT NULL, seq INTEGER NOT NULL, number TEXT NOT NULL UNIQUE,
    session TEXT NOT NULL, fit_revision INTEGER NOT NULL, reserved_at TEXT NOT NULL,
    PRIMARY KEY (lab, seq));
CREATE TABLE issued (number TEXT PRIMARY KEY REFERENCES numbers(number),
    content_sha256 TEXT NOT NULL, issued_at TEXT NOT NULL);
"""


def test_a_certificate_issued_before_pdf_digests_still_verifies(bench):
    """As main's code issued them: no digests.pdf_sha256, a register of version 0."""
    tmp, db, cert, number = bench
    c = json.loads(cert.read_text())
    del c["digests"]["pdf_sha256"]  # outside the content digest: the seal still holds
    cert.write_text(json.dumps(c, indent=2))
    reg = tmp / "certificates.sqlite"
    con = sqlite3.connect(reg)
    numbers = con.execute("SELECT * FROM numbers").fetchall()
    issued = con.execute("SELECT number, content_sha256, issued_at FROM issued").fetchall()
    con.close()
    reg.unlink()
    con = sqlite3.connect(reg)
    con.executescript(OLD_REGISTER)
    con.executemany("INSERT INTO numbers VALUES (?,?,?,?,?,?)", numbers)
    con.executemany("INSERT INTO issued VALUES (?,?,?)", issued)
    con.commit()
    con.close()
    r = cli("verify", cert, "--db", db)
    assert r.returncode == 0, r.stdout
    assert r.stdout.splitlines()[0] == f"{number}: intact"
    assert "the PDF was not checked" in r.stdout
    con = sqlite3.connect(reg)
    assert con.execute("PRAGMA user_version").fetchone() == (0,)  # verify only reads
    con.close()
    # The next certificate migrates the register; the old one still verifies.
    assert cli("certificate", 1, "--db", db, "--out", tmp / "new").returncode == 0
    assert cli("verify", cert, "--db", db).returncode == 0
    con = sqlite3.connect(reg)
    assert con.execute("PRAGMA user_version").fetchone() == (1,)
    con.close()
