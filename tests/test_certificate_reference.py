"""Certificates of a run with a reference magnetometer (certificate-v2's optional
field_variation section, a field old readers may ignore): traceability names
the reference and the field model, conditions the field variation and the clock offset,
the disturbed readings listed, the held-out verification without them beside; a run
without a reference is certified exactly as before."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cert_sessions import write_lab
from pypdf import PdfReader
from reference_sessions import HOST0, REF_EVENT, Variation, record

from procedures.certify import issue
from procedures.store.select import open_store
from reports import digest, jsonfile

REPO = Path(__file__).resolve().parent.parent


def cli(*args):
    return subprocess.run([sys.executable, "-m", "app.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, timeout=300)


def pdf_text(path: Path) -> str:
    # one space for any run of whitespace: typst breaks lines where it likes
    return " ".join(" ".join(p.extract_text() for p in PdfReader(path).pages).split())


@pytest.fixture(scope="module")
def storm(tmp_path_factory):
    d = tmp_path_factory.mktemp("storm")
    write_lab(d)
    rec = record(d / "s.sqlite", per_attitude=5)
    files = issue(d / "s.sqlite", rec.session_id, d / "out")
    return d, rec, files, json.loads(files.json.read_text())


@pytest.fixture(scope="module")
def quiet(tmp_path_factory):
    d = tmp_path_factory.mktemp("quiet")
    write_lab(d)
    rec = record(d / "s.sqlite", per_attitude=5, variation=None, frames=False)
    files = issue(d / "s.sqlite", rec.session_id, d / "out")
    return d, rec, files, json.loads(files.json.read_text())


def _reading_times(db: Path, sid: int) -> np.ndarray:
    store = open_store(db, create=False)
    try:
        return np.array([r.host_time for _p, _d, rs in store.acquisition(sid) for r in rs])
    finally:
        store.close()


def test_a_run_with_a_reference_is_certified_with_its_traceability(storm):
    _, _, _, cert = storm
    jsonfile.validate(cert)
    assert cert["schema_version"] == 2 and cert["$schema"].endswith("certificate-v2.json")
    fv = cert["field_variation"]
    rm = fv["reference_magnetometer"]
    assert (rm["model"], rm["serial"], rm["firmware"]) == (
        REF_EVENT["model"], REF_EVENT["serial"], REF_EVENT["firmware"])
    assert rm["axes"] == REF_EVENT["axes"] and rm["profile"] == "refmag"
    assert fv["field_model"]["choice"] == "reference"
    assert "reference magnetometer" in fv["field_model"]["text"]
    assert abs(fv["clock"]["offset_s"] - 3.2) <= 0.010


def test_held_out_readings_are_verified_in_the_site_field_the_fit_expected(storm, quiet):
    # the held-out attitudes come late in a 200 nT storm: compared with the constant site
    # field as taken, their azimuth errors held the storm's turn of the field (0.44 deg RMS,
    # FAIL), not the calibration's
    storm_az = storm[3]["verification"]["summary"]["after"]["azimuth"]
    quiet_az = quiet[3]["verification"]["summary"]["after"]["azimuth"]
    assert storm_az["rms"] < 3 * quiet_az["rms"] + 0.02, (storm_az, quiet_az)
    assert storm[3]["verification"]["verdict"] == quiet[3]["verification"]["verdict"] == "PASS"


def test_the_conditions_state_the_variation_the_reference_saw(storm):
    d, rec, _, cert = storm
    fv = cert["field_variation"]
    t = _reading_times(d / "s.sqlite", rec.session_id) - HOST0
    truth = Variation()(np.arange(t.min(), t.max(), 0.05))
    want = np.ptp(truth, axis=0)
    got = [fv["range_nt"][k] for k in ("north", "east", "down")]
    np.testing.assert_allclose(got, want, atol=2.0)  # the frames' 0.1 nT noise, 0.5 s apart
    # the 30 nT step mid-way through the one-second window's four frames, 0.5 s apart:
    # a least-squares slope of 30 / 1.25 = 24 nT/s (calibration.disturbance.window_rate)
    assert fv["max_rate_nt_per_s"] == pytest.approx(24.0, rel=0.05)
    assert fv["rate_limit_nt_per_s"] == 2.0


def test_the_disturbed_readings_are_listed_and_the_verification_redone_without_them(storm):
    _, _, _, cert = storm
    dist = cert["field_variation"]["disturbed"]
    # the step's start and end each fall among one held-out attitude's five readings, 0.1 s
    # apart: those between the two frames around it (0.5 s apart) are flagged
    sizes = [s["n_readings"] for s in dist["spans"]]
    assert len(sizes) == 2 and all(4 <= n <= 5 for n in sizes), sizes
    assert dist["n_readings"] == sum(sizes) == dist["n_verification_readings"]
    assert dist["spans"][0]["start"] < dist["spans"][1]["start"]
    u = cert["field_variation"]["undisturbed_verification"]
    n_att = len(cert["verification"]["attitudes"])
    assert u is not None and n_att - 2 <= u["n_attitudes"] <= n_att
    assert u["verdict"] in ("PASS", "FAIL")
    assert f"recomputed without the {sum(sizes)} verification reading(s)" in \
        cert["field_variation"]["undisturbed_note"]


def test_the_pdf_shows_the_reference_the_variation_and_the_disturbances(storm):
    _, _, files, cert = storm
    text = pdf_text(files.pdf)
    fv = cert["field_variation"]
    for words in ("Reference magnetometer", "FGM-3D, s/n RM-4711, firmware 1.7.2",
                  "Field model", "Field variation", "Clock offset",
                  f"{fv['clock']['offset_s']!r} s",
                  f"east {fv['range_nt']['east']!r} nT",
                  "Field disturbances", "Verification without the disturbed readings"):
        assert words in text, words


def test_the_certificate_verifies_and_an_edited_range_is_named(storm, tmp_path):
    d, _, files, _ = storm
    r = cli("verify", files.json, "--db", d / "s.sqlite")
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.splitlines()[0].endswith(": intact")
    forged = tmp_path / files.json.name
    shutil.copy(files.pdf, tmp_path / files.pdf.name)
    c = json.loads(files.json.read_text())
    c["field_variation"]["range_nt"]["east"] += 5.0
    forged.write_text(json.dumps(digest.seal(c)), encoding="utf-8")
    r = cli("verify", forged, "--db", d / "s.sqlite")
    assert r.returncode == 1
    assert "field_variation.range_nt.east: certificate says" in r.stdout


def test_a_run_without_a_reference_is_certified_as_before(quiet):
    d, _, files, cert = quiet
    assert cert["schema_version"] == 2 and "field_variation" not in cert
    jsonfile.validate(cert)
    text = pdf_text(files.pdf)
    assert "Reference magnetometer" not in text and "Field disturbances" not in text
    r = cli("verify", files.json, "--db", d / "s.sqlite")
    assert r.returncode == 0, r.stdout + r.stderr
