"""A simulated thermal session end to end through the CLI: the simulated probe's errors
follow the chamber, the stored fit is a temperature model that recovers the unit's thermal
truth, verification and the decision rule go plateau by plateau, a failing plateau fails
the session, and a degree the procedure's plateaus cannot support is refused before
anything moves."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calibration.result import CalibrationResult
from calibration.synthetic import ProbeTruth
from procedures.bench import SIM_BENCH_TOML, SIM_CHAMBER_TOML
from procedures.fit_summary import FitSummary
from procedures.procedure import load_procedure
from procedures.simbench import unit_truth
from procedures.store import SessionStore

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
THERMAL_3 = DATA / "thermal-3.toml"
SOAK_SCALE = "100"
PLATEAU_LINE = re.compile(r"^\s+plateau (\S+) deg C \((fit|verify), probe (\S+) deg C, "
                          r"(\d+) held-out attitudes?\): (PASS|FAIL|NOT VERIFIED)", re.M)

pytestmark = pytest.mark.slow


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=900)


def stored(db: Path):
    st = SessionStore(db)
    sid = st.session_ids()[-1]
    return st, sid, st.session(sid), st.fits(sid)[-1]


@pytest.fixture(scope="module")
def thermal_run(tmp_path_factory):
    """One simulated run of the 4-plateau test procedure (25, 70, 120 fitted, 95 held out)."""
    db = tmp_path_factory.mktemp("thermal") / "lab.sqlite"
    out = cli("run", "--procedure", str(THERMAL_3), "--unit", "SN-THERM", "--sim",
              "--soak-time-scale", SOAK_SCALE, "--seed", "3", "--db", str(db), "--quiet")
    return db, out


def test_the_stored_fit_recovers_the_units_thermal_truth(thermal_run):
    db, out = thermal_run
    assert out.returncode in (0, 1), out.stderr
    st, sid, info, fit = stored(db)
    truth = ProbeTruth.from_dict(info.sim["truth"])
    # the simulated unit is thermal on a bench with a chamber, and the stored truth says so
    assert truth.thermal
    assert truth.to_dict() == unit_truth("SN-THERM", thermal=True).to_dict()
    res = CalibrationResult.from_json(fit.result_json)
    tm = res.temperature
    assert tm is not None and not tm.constant
    for name in ("magnetometer", "accelerometer"):
        assert tm.triads[name].degrees.highest > 0
    assert tm.valid_c[0] == pytest.approx(25.0, abs=1.5)
    assert tm.valid_c[1] == pytest.approx(120.0, abs=1.5)
    assert fit.options["degrees"] == "auto" and fit.options["t_ref_c"] == 25.0
    # every physical parameter of both triads at every plateau temperature, the held-out
    # one included, against the truth there: most within k=2 of the fit's own uncertainty
    z = []
    for name, tri in (("magnetometer", truth.mag), ("accelerometer", truth.acc)):
        for t in (25.0, 70.0, 95.0, 120.0):
            est = res.triad_at(name, t)
            z.append((est.params.vector() - tri.params_at([t])[0]) / est.sigma)
    zz = np.abs(np.concatenate(z))
    assert np.mean(zz <= 2.0) >= 0.85, np.round(zz, 2)
    assert zz.max() < 5.0
    # what the summary keeps of the temperature model (the certificate reads the rest
    # from the result JSON)
    summ = fit.summary["temperature_model"]
    assert summ["t_ref_c"] == 25.0 and summ["choice"] == "bic"
    assert summ["degrees"]["magnetometer"] == tm.triads["magnetometer"].degrees.to_dict()


def test_verification_and_decision_go_plateau_by_plateau(thermal_run):
    db, out = thermal_run
    st, sid, info, fit = stored(db)
    summary = FitSummary.from_dict(fit.summary)
    proc = load_procedure(THERMAL_3)
    assert [p.setpoint_c for p in summary.plateaus] == [q.setpoint_c for q in proc.plateaus]
    assert [p.role for p in summary.plateaus] == ["fit", "fit", "verify", "fit"]
    # V1 and V2 are held out at every plateau
    assert [p.n_attitudes for p in summary.plateaus] == [2, 2, 2, 2]
    for p in summary.plateaus:
        assert p.mean_temp_c == pytest.approx(p.setpoint_c, abs=1.5)
        assert set(p.checks) == {"azimuth", "zenith", "toolface", "total_field", "dip"}
    assert summary.passed == all(p.passed for p in summary.plateaus)
    # the verification keeps one row per (held-out attitude, plateau), at its temperature
    rows = json.loads(fit.verification_json)["attitudes"]
    assert len(rows) == 8
    assert sorted({r["plateau"] for r in rows}) == [0, 1, 2, 3]
    for r in rows:
        setpoint = proc.plateaus[r["plateau"]].setpoint_c
        assert r["temp_c"] == pytest.approx(setpoint, abs=1.5)
        # corrected at its own temperature: a few hundredths of a degree, where the
        # room-temperature constants would be off by tenths at 120 deg C
        assert abs(r["after"]["azimuth"]) < 0.1
    # the CLI prints one line per plateau, in procedure order
    lines = PLATEAU_LINE.findall(out.stdout)
    assert [float(x[0]) for x in lines] == [25.0, 70.0, 95.0, 120.0], out.stdout
    assert [x[4] for x in lines] == [("PASS" if p.passed else "FAIL")
                                     for p in summary.plateaus]
    # reanalyze prints the same per-plateau lines from the stored data
    again = cli("reanalyze", str(sid), "--db", str(db))
    assert again.returncode in (0, 1), again.stderr
    assert [float(x[0]) for x in PLATEAU_LINE.findall(again.stdout)] == [25.0, 70.0, 95.0,
                                                                        120.0]


FAIL_TOML = """\
[procedure]
name = "thermal-fail"
title = "calibrated at 25 deg C only, verified at 25 and 50"

[settle]
dwell_s = 0.05
window = 5
timeout_s = 5.0

[acquisition]
rate_hz = 10
readings = 10

[soak]
band_c = 1.0
max_slope_c_per_min = 0.2
window_s = 60
timeout_s = 14400

[[attitudes]]
key = "A"
alpha = 0
theta = 45
phi = 0
reversal = ["azimuth", "zenith"]

[[attitudes]]
key = "B"
alpha = 60
theta = 90
phi = 120
reversal = ["azimuth", "zenith"]

[[attitudes]]
key = "C"
alpha = 120
theta = 60
phi = 240
reversal = ["azimuth", "zenith"]

[[attitudes]]
key = "V1"
alpha = 200
theta = 30
phi = 60
role = "verify"

[[attitudes]]
key = "V2"
alpha = 300
theta = 120
phi = 300
role = "verify"

[subsets]
check = ["V1", "V2"]

[[plateau]]
key = "T025"
setpoint_c = 25

[[plateau]]
key = "T050"
setpoint_c = 50
role = "verify"
attitudes = "check"
"""


def test_a_failing_plateau_fails_the_session(tmp_path):
    # fitted at 25 deg C only: at 50 deg C the unit's drift (about 100 nT of |T| here) is
    # far outside a 40 nT field-QC tolerance, while at 25 deg C it is a few nT
    proc = tmp_path / "thermal-fail.toml"
    proc.write_text(FAIL_TOML)
    bench_text = (SIM_BENCH_TOML + SIM_CHAMBER_TOML).replace("total_field_nt = 300",
                                                             "total_field_nt = 40")
    assert "total_field_nt = 40" in bench_text
    bench = tmp_path / "tight.toml"
    bench.write_text(bench_text)
    db = tmp_path / "lab.sqlite"
    out = cli("run", "--procedure", str(proc), "--unit", "SN-TFAIL", "--sim", "--bench",
              str(bench), "--soak-time-scale", SOAK_SCALE, "--seed", "1", "--db", str(db),
              "--quiet")
    assert out.returncode == 1, out.stdout + out.stderr
    st, sid, info, fit = stored(db)
    summary = FitSummary.from_dict(fit.summary)
    assert summary.passed is False and fit.passed is False
    cold, warm = summary.plateaus
    assert (cold.setpoint_c, cold.passed) == (25.0, True)
    assert (warm.setpoint_c, warm.passed) == (50.0, False)
    assert warm.checks["total_field"].ok is False
    assert warm.checks["total_field"].max_abs is not None
    assert warm.checks["total_field"].max_abs > 40.0
    assert cold.checks["total_field"].max_abs is not None
    assert cold.checks["total_field"].max_abs < 20.0
    assert warm.worst_finding and "total field" in warm.worst_finding
    printed = PLATEAU_LINE.findall(out.stdout)
    assert [(x[0], x[4]) for x in printed] == [("25", "PASS"), ("50", "FAIL")], out.stdout
    assert "plateau 50 deg C" in out.stdout and "FAIL because total field" in out.stdout


def test_an_unsupported_degree_is_refused_before_anything_moves(tmp_path):
    text = THERMAL_3.read_text() + '\n[model]\ndegrees = "offset=3,sensitivity=1"\n'
    proc = tmp_path / "cubic.toml"
    proc.write_text(text)
    db = tmp_path / "lab.sqlite"
    out = cli("run", "--procedure", str(proc), "--unit", "SN-CUBIC", "--sim",
              "--soak-time-scale", SOAK_SCALE, "--db", str(db), "--quiet")
    assert out.returncode == 2
    err = out.stderr.strip().splitlines()
    assert len(err) == 1, out.stderr
    line_no = text.splitlines().index('degrees = "offset=3,sensitivity=1"') + 1
    assert err[0].startswith(f"magbench: error: {proc}:{line_no}: model.degrees: ")
    assert "offset degree 3" in err[0] and "at 4 or more distinct temperatures" in err[0]
    assert "Traceback" not in out.stderr
    assert not db.exists() or SessionStore(db).session_ids() == []
