"""A ramp verified on its own held-out band (`[ramp] holdout_c`, issue 13), end to end on
the simulated bench: `magbench run` of a short ramp with no soaked held-out plateau; the
readings whose temperature channel reads inside the band are left out of the fit and
decide the session, at the sensors' temperature the fitted lag gives; the certificate
states the same decision."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np

from procedures.analysis import readings_and_plateaus, session_acquisition
from procedures.certify import issue
from procedures.procedure import RAMP_KEY, parse_procedure
from procedures.store import SessionStore
from tests.cert_sessions import write_lab
from tests.test_crash_thermal import cli

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
BAND = (34.0, 42.0)


def band_procedure() -> str:
    """tests/data/ramp-short.toml without its soaked plateau and held-out attitude, its
    ramp verified on a band instead."""
    text = (ROOT / "tests" / "data" / "ramp-short.toml").read_text()
    text = text[:text.index("[[plateau]]")]
    i = text.index('[[attitudes]]\nkey = "V1"')
    j = text.index("[ramp]")
    text = text[:i] + text[j:] + f"holdout_c = [{BAND[0]:g}, {BAND[1]:g}]\n"
    # wide enough (24-60 deg C) for a temperature dependence, so the lag is estimated
    text = text.replace('name = "ramp-short"', 'name = "ramp-band"').replace(
        "to_c = 40", "to_c = 60")
    parse_procedure(text, "<ramp-band>")
    return text


def test_a_ramp_is_decided_on_its_held_out_band_and_certified_so(tmp_path):
    proc = tmp_path / "ramp-band.toml"
    proc.write_text(band_procedure())
    db = tmp_path / "ramp.sqlite"
    out = subprocess.run(cli("run", "--procedure", str(proc), "--unit", "SN-BAND1", "--sim",
                             "--db", str(db), "--quiet"),
                         cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    assert out.returncode in (0, 1), (out.stdout, out.stderr)  # finished and decided
    assert "Traceback" not in out.stderr
    store = SessionStore(db)
    ramp_idx = next(q.idx for q in store.plateaus(1) if q.key == RAMP_KEY)
    fit_r, fit_p = readings_and_plateaus(store, 1, "fit")
    ver_r, ver_p = readings_and_plateaus(store, 1, "verify")
    # every recorded ramp reading is in exactly one share, split on its channel reading
    recorded = sum(len(rows) for e, _, rows in store.acquisition(1))
    assert len(fit_r) + len(ver_r) == recorded
    assert np.all((ver_r.temp_c >= BAND[0]) & (ver_r.temp_c <= BAND[1]))
    assert not np.any((fit_r.temp_c >= BAND[0]) & (fit_r.temp_c <= BAND[1]))
    assert set(ver_p.tolist()) == {ramp_idx} and len(ver_r) >= 8, len(ver_r)
    assert fit_r.temp_c.min() < BAND[0] and fit_r.temp_c.max() > BAND[1]
    # the stored decision is the band's: a held-out "plateau" at its middle
    fit = store.fits(1)[-1]
    summary = fit.summary
    verdicts = summary["plateaus"]
    assert [(v["setpoint_c"], v["role"]) for v in verdicts] == [(38.0, "verify")]
    assert verdicts[0]["n_attitudes"] == len(set(ver_r.attitude_id.tolist()))
    assert summary["verified_on"] == "held-out attitudes and temperatures of the ramp"
    assert summary["passed"] == verdicts[0]["passed"]
    # verified at the sensors' temperature: the band's readings climbed while read, so
    # the sensors were ahead of the channel by the fitted lag times the slope
    lag = json.loads(fit.result_json)["temperature"]["channel_lag"]
    assert lag["tau_s"] > 0
    assert verdicts[0]["mean_temp_c"] > float(np.mean(ver_r.temp_c))
    acq = session_acquisition(store, 1)
    assert sum(len(rows) for e, _, rows in acq if e.role == "verify") == len(ver_r)
    store.close()
    # the certificate recomputes the same decision from the same shares
    write_lab(tmp_path)
    files = issue(db, 1, tmp_path / "out")
    cert = json.loads(files.json.read_text())
    word = "PASS" if summary["passed"] else "FAIL"
    assert cert["verification"]["verdict"] == word, cert["verification"]
    assert cert["verification"]["basis"] == ("held-out verification attitudes and "
                                             "temperatures of the ramp")
    (band,) = cert["temperature"]["decisions"]
    assert (band["setpoint_c"], band["role"], band["verdict"]) == (38.0, "verify", word), band
