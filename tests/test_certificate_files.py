"""Certificates issued from a real session store: PDF read back, firmware compiled, FAIL."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from cert_sessions import record_session, write_lab

from procedures.certify import issue
from reports import digest, jsonfile

# poppler-utils and gcc come from scripts/system-deps.sh; without them these tests fail
# (FileNotFoundError names the tool) rather than skip: they are the issue's must-shows.


@pytest.fixture(scope="module")
def issued(tmp_path_factory):
    d = tmp_path_factory.mktemp("cert")
    write_lab(d)
    sid = record_session(d / "s.sqlite", fits=2, n_verify=36)
    files = issue(d / "s.sqlite", sid, d / "out")
    return d, files, json.loads(files.json.read_text())


@pytest.fixture(scope="module")
def failed(tmp_path_factory):
    d = tmp_path_factory.mktemp("fail")
    write_lab(d)
    # A probe whose magnetometer is far noisier than its model is allowed to be.
    sid = record_session(d / "s.sqlite", seed=7, mag_noise_nt=400.0, serial="SN-NOISY")
    files = issue(d / "s.sqlite", sid, d / "out")
    return d, files, json.loads(files.json.read_text())


def pdftotext(pdf: Path) -> str:
    return subprocess.run(["pdftotext", str(pdf), "-"], capture_output=True, text=True,
                          check=True).stdout


def coefficients(cert):
    """Every result number a certificate states, with where it sits."""
    for triad, t in cert["results"].items():
        for i, row in enumerate(t["matrix"]):
            for j, x in enumerate(row):
                yield f"{triad}.M[{i}][{j}]", x
        for i, x in enumerate(t["offset_vector"]):
            yield f"{triad}.o[{i}]", x
        for group in ("misalignment_deg", "sensitivity", "offset"):
            for k, m in enumerate(t[group]):
                yield f"{triad}.{group}[{k}].value", m["value"]
                yield f"{triad}.{group}[{k}].u_k2", m["u_k2"]


def test_pdf_renders_to_png_on_one_to_three_a4_pages(issued, tmp_path):
    _, files, _ = issued
    subprocess.run(["pdftoppm", "-r", "40", "-png", str(files.pdf), str(tmp_path / "p")],
                   check=True, capture_output=True)
    pngs = sorted(tmp_path.glob("p-*.png"))
    assert 1 <= len(pngs) <= 3
    for png in pngs:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    info = subprocess.run(["pdfinfo", str(files.pdf)], capture_output=True, text=True).stdout
    assert re.search(r"Page size:\s+595\.\d+ x 841\.\d+ pts \(A4\)", info)


def test_pdf_text_holds_number_serial_and_every_coefficient_exactly_as_the_json(issued):
    _, files, cert = issued
    text = pdftotext(files.pdf)
    tokens = set(text.split())
    assert cert["certificate"]["number"] in tokens
    assert cert["item"]["serial"] in tokens
    missing = [(where, json.dumps(x)) for where, x in coefficients(cert)
               if json.dumps(x) not in tokens]
    assert not missing, missing
    assert len(list(coefficients(cert))) == 2 * (12 + 2 * 12)


def test_every_page_shows_the_certificate_number_and_content_digest(issued):
    _, files, cert = issued
    pages = pdftotext(files.pdf).split("\f")
    pages = [p for p in pages if p.strip()]
    for page in pages:
        assert cert["certificate"]["number"] in page
        assert cert["digests"]["content"] in page


def test_json_validates_and_its_digest_covers_its_content(issued):
    _, files, cert = issued
    jsonfile.validate(cert)
    assert digest.content_digest(cert) == cert["digests"]["content"]
    changed = json.loads(json.dumps(cert))
    changed["item"]["serial"] = "SN-999999"
    assert digest.content_digest(changed) != cert["digests"]["content"]


def test_a_good_probe_passes_and_its_errors_shrink_after_correction(issued):
    _, files, cert = issued
    v = cert["verification"]
    assert files.verdict == v["verdict"] == "PASS" and v["reasons"] == []
    for q in ("azimuth", "zenith", "toolface"):
        assert v["summary"]["after"][q]["max"] < v["summary"]["before"][q]["max"]
        assert v["summary"]["after"][q]["max"] <= v["specification"][f"{q}_deg"]
    assert "PASS" in pdftotext(files.pdf).split()


def test_an_out_of_tolerance_probe_gets_fail_and_why(failed):
    _, files, cert = failed
    v = cert["verification"]
    assert files.verdict == v["verdict"] == "FAIL"
    assert v["reasons"] and v["reasons"][0].startswith("azimuth error after correction fails")
    worst = max(abs(a["after"]["azimuth"]) + a["u_k2"]["azimuth"] for a in v["attitudes"])
    assert worst > v["specification"]["azimuth_deg"]
    assert any(not a["pass"] for a in v["attitudes"])
    text = " ".join(pdftotext(files.pdf).split())
    assert "FAIL" in text
    assert "Why FAIL:" in text
    assert " ".join(v["reasons"][0].split()) in text
    assert "guarded acceptance" in text
    info = subprocess.run(["pdfinfo", str(files.pdf)], capture_output=True, text=True).stdout
    assert 1 <= int(re.search(r"Pages:\s+(\d+)", info).group(1)) <= 3


def test_replaces_lists_the_earlier_certificate_of_the_same_session(issued):
    d, files, cert = issued
    again = issue(d / "s.sqlite", cert["certificate"]["session"], d / "again")
    second = json.loads(again.json.read_text())
    assert again.number != files.number
    assert files.number in second["certificate"]["replaces"]


def test_c_header_compiles_and_prints_back_the_json_coefficients(issued, tmp_path):
    _, files, cert = issued
    prog = tmp_path / "show.c"
    prog.write_text(
        '#include <stdio.h>\n#include "' + str(files.header) + '"\n'
        "int main(void) {\n"
        '  printf("%s\\n%s\\n%s\\n", CAL_SERIAL, CAL_CERTIFICATE, CAL_CONTENT_SHA256);\n'
        "  for (int i = 0; i < 3; i++) for (int j = 0; j < 3; j++)\n"
        '    printf("%.9g %.9g\\n", MAG_M[i][j], ACC_M[i][j]);\n'
        '  for (int i = 0; i < 3; i++) printf("%.9g %.9g\\n", MAG_O[i], ACC_O[i]);\n'
        "  return 0;\n}\n"
    )
    exe = tmp_path / "show"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", str(prog),
                    "-o", str(exe)], check=True, capture_output=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[:3] == [cert["item"]["serial"], cert["certificate"]["number"],
                       cert["digests"]["content"]]
    printed = np.array([[float(x) for x in line.split()] for line in out[3:15]])
    mag, acc = cert["results"]["magnetometer"], cert["results"]["accelerometer"]
    want_m = np.array([[mag["matrix"][i][j], acc["matrix"][i][j]]
                       for i in range(3) for j in range(3)], dtype=np.float32)
    want_o = np.array([[mag["offset_vector"][i], acc["offset_vector"][i]] for i in range(3)],
                      dtype=np.float32)
    # The C compiler rounds each decimal to the nearest float32, as numpy does.
    assert np.array_equal(printed[:9].astype(np.float32), want_m)
    assert np.array_equal(printed[9:].astype(np.float32), want_o)


def test_coefficient_file_lines_match_the_json(issued):
    _, files, cert = issued
    lines = dict(line.split(" ", 1) for line in files.coefficients.read_text().splitlines()
                 if line and not line.startswith("#"))
    assert lines["certificate"] == cert["certificate"]["number"]
    assert lines["serial"] == cert["item"]["serial"]
    assert lines["content_sha256"] == cert["digests"]["content"]
    for key, prefix in (("magnetometer", "mag"), ("accelerometer", "acc")):
        t = cert["results"][key]
        assert lines[f"{prefix}_M"].split() == [json.dumps(x) for r in t["matrix"] for x in r]
        assert lines[f"{prefix}_o"].split() == [json.dumps(x) for x in t["offset_vector"]]


def test_a_lab_restyles_the_certificate_with_its_own_template(issued, tmp_path):
    from reports import pdf

    _, _, cert = issued
    own = tmp_path / "our-certificate.typ"
    own.write_text(pdf.default_template().read_text().replace(
        "[Calibration Certificate]", "[Kalibrierschein / Calibration Certificate]"))
    text = " ".join(pdftotext_bytes(pdf.render(cert, own), tmp_path).split())
    assert "Kalibrierschein / Calibration Certificate" in text
    assert cert["certificate"]["number"] in text


def pdftotext_bytes(data: bytes, folder: Path) -> str:
    p = folder / "x.pdf"
    p.write_bytes(data)
    return pdftotext(p)


def test_every_font_is_embedded_so_the_pdf_renders_the_same_anywhere(issued):
    _, files, _ = issued
    out = subprocess.run(["pdffonts", str(files.pdf)], capture_output=True, text=True,
                         check=True).stdout.splitlines()[2:]
    assert out, "no fonts listed"
    for line in out:
        cols = line.split()
        assert cols[-5] == "yes", line  # the 'emb' column
