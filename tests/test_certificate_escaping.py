"""A serial that holds line breaks, separators, comment ends, quotes and a trigraph
(written through the store API directly, as a probe's reply or an old store could hold it)
still yields firmware files with exactly one record each and a C header that compiles and
gives the serial back byte for byte."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
from cert_sessions import record_session, write_lab

from procedures.certify import check, issue

HOSTILE = 'SN-1\nmag_M 9 9 9 9 9 9 9 9 9\r\nmag_o 1 2 3|x */ #define X "q" ??/ ü\\'


@pytest.fixture(scope="module")
def issued(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    write_lab(d)
    sid = record_session(d / "s.sqlite", per_attitude=2, n_verify=6, serial=HOSTILE,
                         key_prefix=HOSTILE)
    return d, issue(d / "s.sqlite", sid, d / "out")


def parse_coefficients(text: str) -> list[tuple[str, str]]:
    """The coefficient file as a firmware tool reads it: `key value` lines, # comments."""
    return [tuple(line.split(" ", 1)) for line in text.splitlines()  # type: ignore[misc]
            if line and not line.startswith("#")]


def test_the_coefficient_file_has_one_line_per_key_and_the_serial_reads_back(issued):
    _, files = issued
    records = parse_coefficients(files.coefficients.read_text(encoding="utf-8"))
    keys = [k for k, _ in records]
    assert sorted(keys) == sorted(set(keys)), keys  # nothing injected, nothing repeated
    assert keys.count("mag_M") == 1 and keys.count("mag_o") == 1
    value = dict(records)["serial"]
    assert json.loads(value) == HOSTILE  # a quoted value is a JSON string literal
    cert = json.loads(files.json.read_text(encoding="utf-8"))
    mag = cert["results"]["magnetometer"]
    assert dict(records)["mag_M"].split() == [json.dumps(x) for r in mag["matrix"] for x in r]


def test_the_c_header_compiles_strictly_and_gives_the_serial_back(issued, tmp_path):
    _, files = issued
    header = files.header.read_text(encoding="utf-8")
    for decl in ("MAG_M[3][3] =", "MAG_O[3] =", "ACC_M[3][3] =", "CAL_SERIAL[] ="):
        assert header.count(decl) == 1, decl
    assert not any(line.startswith(("mag_", "#define X")) for line in header.splitlines())
    prog = tmp_path / "serial.c"
    prog.write_text('#include <stdio.h>\n#include "' + str(files.header) + '"\n'
                    "int main(void) { fputs(CAL_SERIAL, stdout); return 0; }\n")
    exe = tmp_path / "serial"
    # -std=c99 turns trigraphs on, -Wcomment catches a "/*" inside a comment
    build = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
                            str(prog), "-o", str(exe)], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    out = subprocess.run([str(exe)], capture_output=True, check=True).stdout
    assert out == HOSTILE.encode("utf-8")


def test_the_json_holds_the_serial_and_the_certificate_verifies(issued):
    d, files = issued
    cert = json.loads(files.json.read_text(encoding="utf-8"))
    assert cert["item"]["serial"] == HOSTILE
    rep = check(files.json, d / "s.sqlite")
    assert rep.altered == [] and rep.unchecked == [] and rep.exit_code == 0


def test_the_exported_csv_has_one_record_per_reading_whatever_the_attitude_keys(issued):
    d, _ = issued
    out = d / "export.csv"
    r = subprocess.run([sys.executable, "-m", "app.cli", "export", "1", "--db", d / "s.sqlite",
                        "--csv", out], cwd=Path(__file__).resolve().parents[1],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with out.open(newline="", encoding="utf-8") as f:
        header, *rows = list(csv.reader(f))
    assert len(rows) == (36 + 6) * 2 and {len(row) for row in rows} == {len(header)}
    keys = [row[header.index("key")] for row in rows]
    assert keys[0] == HOSTILE + "fit-0" and keys[-1] == HOSTILE + "verify-5"
