"""The analysis of a session fitted while the chamber ramped (issue 13): the channel lag
estimated from the readings, the held-out azimuth it buys, and where a user reads it
(`magbench reanalyze`, the certificate's JSON and PDF). A plateau session fits as before."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cert_sessions import write_lab
from pypdf import PdfReader
from rampfit_sessions import record_plateau_session, record_ramp_session

from calibration.fit import fit
from calibration.result import CalibrationResult
from procedures.analysis import DEFAULT_FREE, analyse, readings_for, reference_of
from procedures.bench import Bench
from procedures.certify import issue
from procedures.store import SessionStore
from reports import jsonfile

ROOT = Path(__file__).resolve().parents[1]
TRUE_LAG_S = 150.0


def magbench(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def ramp(tmp_path_factory):
    """The same ramp readings recorded twice: the procedure estimating the lag, and one
    ignoring it; both fitted by `magbench reanalyze --all`, as a user refits a store."""
    d = tmp_path_factory.mktemp("ramp")
    db = d / "s.sqlite"
    est = record_ramp_session(db, lag='"estimate"', channel_lag_s=TRUE_LAG_S)
    ign = record_ramp_session(db, lag='"ignore"', channel_lag_s=TRUE_LAG_S)
    out = magbench("reanalyze", "--all", "--db", str(db))
    assert out.returncode in (0, 1), out.stdout + out.stderr
    with SessionStore(db) as store:
        fits = {name: store.fits(s.session_id)[-1] for name, s in
                (("estimate", est), ("ignore", ign))}
    return d, db, est, ign, fits, out.stdout


def _lag(fit_row) -> dict:
    return json.loads(fit_row.result_json)["temperature"]["channel_lag"]


def _held_out_az_rms(fit_row) -> float:
    return float(fit_row.summary["verification"]["after"]["azimuth"]["rms"])


def test_the_lag_is_estimated_from_the_ramp(ramp):
    _, _, est, _, fits, _ = ramp
    lag = _lag(fits["estimate"])
    u_k2 = 2.0 * lag["u1_s"]
    print(f"channel lag true {TRUE_LAG_S:g} s, fitted {lag['tau_s']:.1f} s, "
          f"U (k=2) {u_k2:.1f} s; ramp {est.n_fit} readings, {est.span_c}")
    # within 10 % of the truth (what the bench's lag test accepts), and not a guess: the
    # readings tell it to a few seconds
    assert abs(lag["tau_s"] - TRUE_LAG_S) <= 0.1 * TRUE_LAG_S, lag
    assert 0.0 < u_k2 < 0.1 * TRUE_LAG_S, lag
    assert fits["estimate"].options["channel_lag"] == "estimate"
    assert fits["ignore"].options["channel_lag"] == 0.0
    assert _lag(fits["ignore"])["tau_s"] == 0.0


def test_held_out_azimuth_is_better_with_the_lag_fitted_than_ignored(ramp):
    _, _, _, _, fits, _ = ramp
    fitted, ignored = _held_out_az_rms(fits["estimate"]), _held_out_az_rms(fits["ignore"])
    print(f"held-out azimuth RMS: lag fitted {fitted:.4f} deg, ignored {ignored:.4f} deg")
    # the soaked held-out plateaus at 85 and 130 deg C: the model fitted at the channel's
    # (wrong) temperatures is off by several noise floors
    assert fitted < 0.5 * ignored, (fitted, ignored)
    assert fits["estimate"].passed is True


def test_reanalyze_states_the_lag_and_its_uncertainty(ramp):
    _, _, est, ign, fits, stdout = ramp
    lag = _lag(fits["estimate"])
    blocks = stdout.split("session ")
    mine = next(b for b in blocks if b.startswith(f"{est.session_id},"))
    m = re.search(r"temperature channel lag: ([\d.]+) s, U \(k=2\) ([\d.]+) s \(estimated\)",
                  mine)
    assert m, mine
    assert float(m.group(1)) == pytest.approx(lag["tau_s"], abs=0.05)
    assert float(m.group(2)) == pytest.approx(2 * lag["u1_s"], abs=0.05)
    other = next(b for b in blocks if b.startswith(f"{ign.session_id},"))
    assert "temperature channel lag: 0.0 s (given, not estimated)" in other


def test_the_certificate_states_the_lag(ramp):
    d, db, est, _, fits, _ = ramp
    write_lab(d)
    files = issue(db, est.session_id, d / "out")
    cert = json.loads(files.json.read_text())
    jsonfile.validate(cert)
    lag = cert["temperature"]["channel_lag"]
    fitted = _lag(fits["estimate"])
    assert lag["estimated"] is True
    assert lag["tau_s"] == pytest.approx(fitted["tau_s"], abs=0.05)
    assert lag["u_k2_s"] == pytest.approx(2 * fitted["u1_s"], rel=0.05)
    text = " ".join(page.extract_text() for page in PdfReader(files.pdf).pages)
    text = re.sub(r"\s+", " ", text)
    assert "Temperature channel lag" in text, text[:2000]
    assert f"{lag['tau_s']:g} s" in text
    assert f"U = {lag['u_k2_s']:g} s (k=2)" in text
    # the fit's residuals are stated at the sensors' temperature the fit used: as small
    # as the noise, not the lag's (several deg C while ramping)
    res = np.array([r["mag"] for r in cert["fit"]["residuals"]])
    print(f"certificate fit residuals: median {np.median(res):.1f} nT, max {res.max():.1f} nT")
    assert np.median(res) < 30.0, np.median(res)


def test_a_plateau_session_fits_as_it_did(tmp_path):
    db = tmp_path / "p.sqlite"
    sid = record_plateau_session(db)
    with SessionStore(db) as store:
        report = analyse(store, sid)
        readings = readings_for(store, sid, "fit")
        bench = Bench.from_dict(store.session(sid).bench)
    got = CalibrationResult.from_json(report.result_json)
    # the fit as before the lag: calibration.fit over the soaked plateaus' readings
    want = fit(readings, reference_of(bench), free=list(DEFAULT_FREE), robust=None,
               source=f"session {sid}", degrees="auto", t_ref_c=25.0)
    assert got.temperature is not None and want.temperature is not None
    assert got.temperature.channel_lag is None
    assert "channel_lag" not in report.summary.extra["temperature_model"]
    for name, tri in got.temperature.triads.items():
        np.testing.assert_allclose(tri.coefficients, want.temperature.triads[name].coefficients,
                                   rtol=1e-9, atol=1e-12)
    assert not any("channel lag" in line for line in report.summary.lines())
