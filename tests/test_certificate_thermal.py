"""Certificates of a temperature calibration (certificate-v2): the temperature section, the
verdict over plateaus, verify of v2 and of a v1 file issued before, and the firmware's C
function compiled with gcc and compared with `magbench correct` on the same readings."""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cert_sessions import record_session, write_lab
from thermal_cert_sessions import SETPOINTS_C, record_thermal_session, truth_of

from calibration.designs import heldout_36
from calibration.error_model import PARAM_NAMES
from calibration.reference import FieldReference
from calibration.result import CalibrationResult
from calibration.synthetic import Noise, SyntheticProbe
from procedures.bench import sim_bench
from procedures.certify import issue
from procedures.store import SessionStore
from reports import digest, firmware, jsonfile

REPO = Path(__file__).resolve().parent.parent
V1 = Path(__file__).parent / "data" / "cert_v1"  # issued by magbench before certificate-v2
# a v1 certificate of a thermal session (held out at 100 deg C), issued before v2 applied
# the temperature model on certificates (it verified with the T_ref constants: FAIL); its
# PDF is left out to keep the repository small
V1_THERMAL = Path(__file__).parent / "data" / "cert_v1_thermal"


def restore(fixture: Path, dest: Path) -> None:
    """Copy a v1 fixture into `dest`, its session store and register rebuilt from the SQL
    text they are kept as (`NAME.sql` -> `NAME.sqlite`: the repository tracks no database
    file; the dump keeps every row exactly, floats included, and the schema version)."""
    for f in fixture.iterdir():
        if f.suffix == ".sql":
            db = sqlite3.connect(dest / f"{f.stem}.sqlite")
            db.executescript(f.read_text(encoding="utf-8"))
            db.close()
        else:
            shutil.copy(f, dest / f.name)


def cli(*args):
    return subprocess.run([sys.executable, "-m", "app.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO)


def stored_result(db: Path, sid: int) -> CalibrationResult:
    with SessionStore(db, create=False) as store:
        return CalibrationResult.from_json(store.fits(sid)[-1].result_json)


@pytest.fixture(scope="module")
def thermal(tmp_path_factory):
    d = tmp_path_factory.mktemp("thermal")
    write_lab(d)
    sid = record_thermal_session(d / "s.sqlite")
    files = issue(d / "s.sqlite", sid, d / "out")
    return d, sid, files, json.loads(files.json.read_text())


def test_a_thermal_certificate_is_v2_with_the_model_the_fit_made(thermal):
    d, sid, _, cert = thermal
    jsonfile.validate(cert)
    assert cert["schema_version"] == 2
    assert cert["$schema"].endswith("certificate-v2.json")
    tm = stored_result(d / "s.sqlite", sid).temperature
    assert tm is not None
    t = cert["temperature"]
    assert t["t_ref_c"] == 25.0
    # the validity range is the double the calibration applies, not a rounding of it
    assert (t["valid_c"]["min"], t["valid_c"]["max"]) == tm.valid_c
    assert t["degree_choice"]["key"] == "given"
    for name, tri in tm.triads.items():
        got = t["triads"][name]
        assert got["degrees"] == {"offset": 2, "sensitivity": 1, "misalignment": 1}
        assert len(got["coefficients"]) == len(tri.terms)
        for c, term, value, sigma in zip(got["coefficients"], tri.terms, tri.coefficients,
                                         tri.sigma, strict=True):
            assert (c["element"], c["power"]) == (term.element, term.power)
            assert c["value"] == pytest.approx(value, rel=1e-6, abs=1e-12)
            assert c["u_k2"] == pytest.approx(2 * sigma, rel=0.05)
        units = {(c["element"], c["power"]): c["unit"] for c in got["coefficients"]}
    assert units[("offset_x", 2)] == "m/s^2/degC^2"
    assert units[("K_xx", 1)] == "1/degC"
    assert [p["mean_c"] for p in t["plateaus"]] == pytest.approx(SETPOINTS_C, abs=0.1)


def test_parameters_at_each_plateau_are_the_model_there_with_their_uncertainty(thermal):
    d, sid, _, cert = thermal
    tm = stored_result(d / "s.sqlite", sid).temperature
    assert tm is not None
    at = cert["temperature"]["parameters_at"]
    assert [a["temp_c"] for a in at] == pytest.approx(SETPOINTS_C, abs=0.1)
    for a in at:
        params, cov = tm.triads["magnetometer"].params_at(a["temp_c"])
        sigma = np.sqrt(np.diag(cov))
        for i, (p, name) in enumerate(zip(a["triads"]["magnetometer"], PARAM_NAMES,
                                         strict=True)):
            v, s = params.vector()[i], sigma[i]
            if name.startswith("misalignment"):
                v, s = math.degrees(v), math.degrees(s)
            assert p["name"] == name
            # the temperature is the rounded one shown: compare within a fraction of U
            assert abs(p["value"] - v) <= 0.1 * 2 * s + 1e-9
            assert p["u_k2"] == pytest.approx(2 * s, rel=0.05)


def test_the_offset_curve_moves_with_temperature_as_the_truth_does(thermal):
    _, _, _, cert = thermal
    curve = cert["temperature"]["triads"]["magnetometer"]["curve"]
    temps = curve["temp_c"]
    off = next(p for p in curve["parameters"] if p["name"] == "offset_x")
    truth = truth_of(3).mag
    true = [truth.at(np.array([t]))[1][0][0] for t in temps]
    # offset drift of 1-5 nT/degC over 125 degC: the curve follows it within its U
    for v, u, tv in zip(off["value"], off["u_k2"], true, strict=True):
        assert abs(v - tv) <= 2 * u + 0.5


def test_a_room_temperature_certificate_has_no_temperature_section(tmp_path):
    write_lab(tmp_path)
    sid = record_session(tmp_path / "s.sqlite", per_attitude=2, n_verify=4)
    files = issue(tmp_path / "s.sqlite", sid, tmp_path / "out")
    cert = json.loads(files.json.read_text())
    assert cert["schema_version"] == 2
    assert cert["temperature"] is None
    assert "CAL_T_MIN_C" not in files.header.read_text()
    assert files.coefficients.read_text().splitlines()[1] == "format 1"


def test_the_verdict_is_pass_only_if_every_plateau_passes(tmp_path):
    write_lab(tmp_path)
    sid = record_thermal_session(tmp_path / "s.sqlite", per_attitude=2,
                                 passed=(True, True, False, True))
    files = issue(tmp_path / "s.sqlite", sid, tmp_path / "out")
    cert = json.loads(files.json.read_text())
    v = cert["verification"]
    assert files.verdict == v["verdict"] == "FAIL"
    # the attitudes alone pass: the plateau made it FAIL, and the reason says which
    assert all(a["pass"] for a in v["attitudes"])
    assert [d["verdict"] for d in cert["temperature"]["decisions"]] == [
        "PASS", "PASS", "FAIL", "PASS"]
    (why,) = v["reasons"]
    assert why.startswith("plateau 100.0 deg C (fit") and "azimuth error 0.61 deg" in why


def pdftotext(pdf: Path) -> str:
    return subprocess.run(["pdftotext", str(pdf), "-"], capture_output=True, text=True,
                          check=True).stdout


SECTIONS = ("Temperature model", "Coefficients of the temperature model",
            "Parameters at each plateau temperature", "Decision per plateau",
            "Per-plateau diagnostics", "Residual against temperature",
            "Parameters against temperature")


def test_the_pdf_shows_the_temperature_model_as_the_json_states_it(thermal):
    _, _, files, cert = thermal
    text = pdftotext(files.pdf)
    words = text.split()
    for name in SECTIONS:
        assert name in text, name
    t = cert["temperature"]
    assert f"{t['valid_c']['min']!r} °C to {t['valid_c']['max']!r} °C" in text
    assert "Tref = 25.0 °C" in text
    for name, tri in t["triads"].items():
        for c in tri["coefficients"]:
            assert repr(c["value"]) in words, (name, c)
            assert repr(c["u_k2"]) in words, (name, c)
    for a in t["parameters_at"]:
        assert f"{a['temp_c']!r} °C ({a['role']})" in text
        for q in a["triads"]["magnetometer"]:
            assert f"{q['value']!r} ± {q['u_k2']!r}" in text, q
    for d in t["decisions"]:
        assert repr(d["setpoint_c"]) in words and repr(d["mean_temp_c"]) in words
    assert words.count("PASS") >= 1 + len(t["decisions"])  # the statement and each plateau
    # a plot per parameter of each triad, titled with its name
    for q in t["triads"]["accelerometer"]["curve"]["parameters"]:
        assert q["name"].replace("_", " ") in text


def test_a_failed_plateau_is_shown_fail_in_the_pdf_and_a_room_temperature_pdf_has_none(
        tmp_path):
    write_lab(tmp_path)
    sid = record_thermal_session(tmp_path / "s.sqlite", per_attitude=2,
                                 passed=(True, False, True, True))
    text = pdftotext(issue(tmp_path / "s.sqlite", sid, tmp_path / "out").pdf)
    # the table, up to the rule stated under it
    decisions = text[text.index("Decision per plateau"):
                     text.index("A certificate over temperature is PASS only")]
    assert decisions.split().count("FAIL") == 1 and decisions.split().count("PASS") == 3
    assert "azimuth error 0.61 deg at attitude 7" in decisions
    assert "Why FAIL" in text and "plateau 60.0 deg C (fit" in text
    sid = record_session(tmp_path / "r.sqlite", per_attitude=2, n_verify=4)
    (tmp_path / "lab.toml").rename(tmp_path / "lab2.toml")
    write_lab(tmp_path)
    room = pdftotext(issue(tmp_path / "r.sqlite", sid, tmp_path / "out2").pdf)
    assert not any(name in room for name in SECTIONS)


def test_held_out_attitudes_and_fit_residuals_are_corrected_at_their_own_temperature(
        tmp_path):
    # held out at 100 deg C, 75 deg C from T_ref: the T_ref coefficients would be degrees off
    write_lab(tmp_path)
    sid = record_thermal_session(tmp_path / "s.sqlite", per_attitude=3, verify_c=100.0)
    cert = json.loads(issue(tmp_path / "s.sqlite", sid, tmp_path / "out").json.read_text())
    v = cert["verification"]
    spec = v["specification"]
    assert v["summary"]["after"]["azimuth"]["max"] < spec["azimuth_deg"] / 2
    assert v["summary"]["after"]["total_field"]["max"] < spec["total_field_nt"] / 2
    assert v["verdict"] == "PASS", v["reasons"]
    # the fit's residual at every attitude of every plateau is noise, not drift
    assert max(r["mag"] for r in cert["fit"]["residuals"]) < 60.0
    assert max(r["acc"] for r in cert["fit"]["residuals"]) < 0.02


def test_a_plateau_without_a_decision_is_not_a_pass(tmp_path):
    write_lab(tmp_path)
    sid = record_thermal_session(tmp_path / "s.sqlite", per_attitude=2,
                                 passed=(True, None, True, True))
    cert = json.loads(issue(tmp_path / "s.sqlite", sid, tmp_path / "out").json.read_text())
    assert cert["verification"]["verdict"] == "FAIL"
    assert cert["temperature"]["decisions"][1]["verdict"] == "NOT VERIFIED"


def test_a_thermal_certificate_verifies_and_an_edited_coefficient_is_named(thermal, tmp_path):
    d, _, files, _ = thermal
    r = cli("verify", files.json, "--db", d / "s.sqlite")
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.splitlines()[0].endswith(": intact")
    forged = tmp_path / files.json.name
    shutil.copy(files.pdf, tmp_path / files.pdf.name)
    c = json.loads(files.json.read_text())
    c["temperature"]["triads"]["magnetometer"]["coefficients"][9]["value"] += 1.0
    forged.write_text(json.dumps(digest.seal(c)), encoding="utf-8")
    r = cli("verify", forged, "--db", d / "s.sqlite")
    assert r.returncode == 1
    assert "temperature.triads.magnetometer.coefficients[9].value: certificate says" in r.stdout


def test_a_v1_certificate_issued_before_v2_still_loads_and_verifies(tmp_path):
    restore(V1, tmp_path)
    cert = jsonfile.load(tmp_path / "TCL-000001.json")
    assert cert["schema_version"] == 1 and "temperature" not in cert
    r = cli("verify", tmp_path / "TCL-000001.json", "--db", tmp_path / "session.sqlite")
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.splitlines()[0] == "TCL-000001: intact"
    # and an edit of it is still caught, against v1's own schema and content
    c = json.loads((tmp_path / "TCL-000001.json").read_text())
    c["results"]["magnetometer"]["offset_vector"][0] += 1.0
    (tmp_path / "TCL-000001.json").write_text(json.dumps(digest.seal(c)), encoding="utf-8")
    r = cli("verify", tmp_path / "TCL-000001.json", "--db", tmp_path / "session.sqlite")
    assert r.returncode == 1
    assert "results.magnetometer.offset_vector[0]: certificate says" in r.stdout


def test_a_v1_certificate_of_a_thermal_session_is_rebuilt_as_it_was_issued(tmp_path):
    restore(V1_THERMAL, tmp_path)
    cert = tmp_path / "TCL-000001.json"
    assert json.loads(cert.read_text())["verification"]["verdict"] == "FAIL"
    r = cli("verify", cert, "--db", tmp_path / "session.sqlite")
    assert r.returncode == 3, r.stdout + r.stderr  # only the PDF is not there to check
    assert "ALTERED" not in r.stdout
    assert "ok: content matches session 1 fit revision 1 recomputed from the store" in r.stdout
    assert "not checked: no PDF at" in r.stdout


def test_an_unknown_schema_version_is_one_line(tmp_path):
    c = json.loads((V1 / "TCL-000001.json").read_text())
    c["schema_version"] = 7
    p = tmp_path / "c.json"
    p.write_text(json.dumps(c))
    restore(V1, tmp_path)
    r = cli("verify", p, "--db", tmp_path / "session.sqlite")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr
    assert "field 'schema_version': 7 is not a certificate schema version" in r.stderr


# ------------------------------------------------------------------------------ firmware
PROGRAM = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include CAL_HEADER

/* Reads a readings CSV (docs/readings-csv.md) on stdin, writes per row the corrected
 * magnetometer and accelerometer vectors and the out-of-range flag. */
int main(void)
{
    char line[4096];
    const char *want[7] = {"mx", "my", "mz", "ax", "ay", "az", "temp_c"};
    int col[7], n = 0, i;
    if (!fgets(line, sizeof line, stdin)) return 1;
    line[strcspn(line, "\r\n")] = 0;
    for (i = 0; i < 7; i++) col[i] = -1;
    for (char *tok = strtok(line, ","); tok; tok = strtok(NULL, ","), n++)
        for (i = 0; i < 7; i++) if (strcmp(tok, want[i]) == 0) col[i] = n;
    for (i = 0; i < 7; i++) if (col[i] < 0) return 2;
    while (fgets(line, sizeof line, stdin)) {
        double f[64], mag[3], acc[3], vm[3], va[3];
        int k = 0, fm, fa;
        if (line[0] == '#' || line[0] == '\n') continue;
        for (char *p = line; k < 64; k++) {
            f[k] = strtod(p, &p);
            if (*p != ',') { k++; break; }
            p++;
        }
        for (i = 0; i < 3; i++) { mag[i] = f[col[i]]; acc[i] = f[col[3 + i]]; }
        fm = cal_correct_mag(f[col[6]], mag, vm);
        fa = cal_correct_acc(f[col[6]], acc, va);
        printf("%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%d,%d\n",
               vm[0], vm[1], vm[2], va[0], va[1], va[2], fm, fa);
    }
    return 0;
}
"""


def readings_csv(temps: list[float], seed: int = 3, acc_thermal: bool = True) -> str:
    """Raw readings of the certified probe (its truth) at `temps`, every number by repr."""
    bench = sim_bench()
    ref = FieldReference(bench.field.total_nt, bench.field.dip_deg, bench.field.gravity_ms2)
    probe = SyntheticProbe(truth_of(seed, acc_thermal), Noise(mag_nt=10.0, acc_ms2=0.002),
                           rng=np.random.default_rng(99), reference=ref, alpha0_deg=3.0)
    lines = ["alpha_deg,theta_deg,phi_deg,mx,my,mz,ax,ay,az,temp_c"]
    design = heldout_36()[:6]
    for t in temps:
        for a, th, p in design:
            mag, acc, _ = probe.sample(float(a), float(th), float(p), temp_c=t)
            lines.append(",".join(repr(float(x)) for x in (a, th, p, *mag, *acc, t)))
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def thermal_auto(tmp_path_factory):
    """Degrees chosen by BIC, for a probe whose accelerometer does not move with
    temperature: its triad comes out constant inside a thermal model."""
    d = tmp_path_factory.mktemp("thermal-auto")
    write_lab(d)
    sid = record_thermal_session(d / "s.sqlite", seed=5, degrees="auto", acc_thermal=False)
    files = issue(d / "s.sqlite", sid, d / "out")
    return d, sid, files, json.loads(files.json.read_text())


def test_automatic_degrees_are_stated_with_the_bic_they_were_chosen_by(thermal_auto):
    _, _, files, cert = thermal_auto
    t = cert["temperature"]
    assert t["degree_choice"]["key"] == "bic"
    for tri in t["triads"].values():
        bics = {json.dumps(r["degrees"], sort_keys=True): r["bic"] for r in tri["selection"]}
        assert bics[json.dumps(tri["degrees"], sort_keys=True)] == min(bics.values())
    assert t["triads"]["accelerometer"]["degrees"] == {
        "offset": 0, "sensitivity": 0, "misalignment": 0}
    assert "#define ACC_THERMAL 0" in files.header.read_text()
    assert "#define MAG_THERMAL 1" in files.header.read_text()


@pytest.mark.parametrize("session", ["thermal", "thermal_auto"])
def test_the_c_function_corrects_as_magbench_correct_does_and_flags_the_same_rows(
        session, request, tmp_path):
    d, sid, files, cert = request.getfixturevalue(session)
    acc_thermal = session == "thermal"
    lo, hi = cert["temperature"]["valid_c"]["min"], cert["temperature"]["valid_c"]["max"]
    # outside below and above, inside (between and at plateaus), and both limits exactly
    # with the doubles just outside them
    temps = [10.0, math.nextafter(lo, -math.inf), lo, 42.5, 87.0, 150.0, hi,
             math.nextafter(hi, math.inf), 171.0]
    csv_path = tmp_path / "readings.csv"
    csv_path.write_text(readings_csv(temps, 3 if acc_thermal else 5, acc_thermal),
                        encoding="utf-8")
    result = tmp_path / "result.json"
    with SessionStore(d / "s.sqlite", create=False) as store:
        result.write_text(store.fits(sid)[-1].result_json, encoding="utf-8")
    corrected = tmp_path / "corrected.csv"
    r = cli("correct", result, csv_path, "--out", corrected)
    assert r.returncode == 0, r.stderr
    want = list(csv.DictReader(io.StringIO(corrected.read_text())))

    src = tmp_path / "prog.c"
    src.write_text(PROGRAM, encoding="utf-8")
    exe = tmp_path / "prog"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2",
                    f'-DCAL_HEADER="{files.header}"', str(src), "-o", str(exe), "-lm"],
                   check=True, capture_output=True, text=True)
    out = subprocess.run([str(exe)], input=csv_path.read_text(), capture_output=True,
                         text=True, check=True).stdout.splitlines()
    assert len(out) == len(want) == 6 * len(temps)
    flags = []
    for got_line, w in zip(out, want, strict=True):
        got = got_line.split(",")
        vm, va = np.array(got[:3], float), np.array(got[3:6], float)
        wm = np.array([w["mx_nt"], w["my_nt"], w["mz_nt"]], float)
        wa = np.array([w["ax_ms2"], w["ay_ms2"], w["az_ms2"]], float)
        # the header's coefficients are the certificate's 7 significant digits (float)
        assert np.max(np.abs(vm - wm)) < 0.05, (vm, wm)
        assert np.max(np.abs(va - wa)) < 2e-5, (va, wa)
        assert got[6] == got[7] == w["out_of_range"]
        flags.append(int(got[6]))
    per_temp = [flags[6 * k] for k in range(len(temps))]
    assert per_temp == [1, 1, 0, 0, 0, 0, 0, 1, 1]
    assert firmware.CAL_OUT_OF_RANGE == 1


def test_the_coefficient_file_holds_the_polynomials_as_the_json(thermal):
    _, _, files, cert = thermal
    lines = dict(line.split(" ", 1) for line in files.coefficients.read_text().splitlines()
                 if line and not line.startswith("#"))
    assert lines["format"] == "2"
    t = cert["temperature"]
    assert lines["valid_c"].split() == [repr(t["valid_c"]["min"]), repr(t["valid_c"]["max"])]
    mag = t["triads"]["magnetometer"]
    width = int(lines["mag_poly_powers"])
    table = np.array(lines["mag_poly"].split(), float).reshape(12, width)
    for c in mag["coefficients"]:
        assert table[firmware.ELEMENTS.index(c["element"]), c["power"]] == c["value"]


def test_a_v1_certificate_is_still_never_written_over(tmp_path):
    restore(V1, tmp_path)
    cert = tmp_path / "TCL-000001.json"
    before = cert.read_bytes()
    r = cli("export", 1, "--csv", cert, "--db", tmp_path / "session.sqlite")
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.startswith("magbench: error: ") and str(cert) in r.stderr
    assert cert.read_bytes() == before
