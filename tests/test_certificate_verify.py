"""`magbench certificate` and `magbench verify` through the CLI, on a real session store."""

from __future__ import annotations

import json
import sqlite3

import pytest
from cert_sessions import record_session, write_lab

from app.cli import main
from reports import digest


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
