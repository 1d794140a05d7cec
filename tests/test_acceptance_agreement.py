"""One decision rule end to end: for the same session, `magbench run`'s exit code, the
stored fit summary and the certificate JSON give the same verdict and the same findings.

Sessions are real simulated runs through the CLI in subprocesses (started together, so
the module costs about one run). The sessions differ only in their bench file:
(a) the built-in simulated bench: errors and U far inside the tolerances;
(b) a turntable stated at 0.15 deg per axis, so U (about 0.17 deg) exceeds the 0.1 deg
    zenith and toolface tolerances while the errors (about 0.01 deg) stay inside them:
    guarded -> FAIL "inside the guard band", simple -> PASS, each saying its rule;
(c) tolerances of 0.0005 deg, far below the simulated probe's residual errors: FAIL,
    outside the tolerance.
And a procedure whose fit attitudes cannot separate the parameters: recorded, not fitted,
one line, exit code 2.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from procedures import certify
from procedures.api import resume_session
from procedures.bench import SIM_BENCH_TOML
from procedures.store import SessionStore
from reports.pdf import default_template
from tests.cert_sessions import write_lab
from tests.store_helpers import fast_procedure_text

ROOT = Path(__file__).resolve().parents[1]

# Vertical only (theta 0): gravity never moves in the probe frame and the field only
# turns about one axis, so neither triad's K and o can be separated.
VERTICAL_TOML = """\
[procedure]
name = "vertical-only"
title = "cannot calibrate: every fit attitude vertical"

[settle]
dwell_s = 0.05
window = 5
timeout_s = 5.0

[acquisition]
rate_hz = 100
readings = 10

[[grids]]
alpha = 0
theta = 0
phi = [0, 45, 90, 135, 180, 225, 270, 315]

[[attitudes]]
key = "V1"
alpha = 135
theta = 50
phi = 200
role = "verify"
"""


def _bench(accuracy: float = 0.01, rule: str = "guarded", angle_tol: float | None = None) -> str:
    text = SIM_BENCH_TOML.replace("axis_accuracy_deg = 0.01", f"axis_accuracy_deg = {accuracy}")
    text = text.replace('decision_rule = "guarded"', f'decision_rule = "{rule}"')
    if angle_tol is not None:
        for k in ("azimuth_deg = 0.3", "zenith_deg = 0.1", "toolface_deg = 0.1"):
            text = text.replace(k, f"{k.split(' = ')[0]} = {angle_tol}")
    return text


CASES = {
    "clear_pass": None,  # the built-in simulated bench (--sim without --bench)
    "guard_guarded": _bench(accuracy=0.15, rule="guarded"),
    "guard_simple": _bench(accuracy=0.15, rule="simple"),
    "clear_fail": _bench(angle_tol=0.0005),
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Every case run once through `magbench run --sim` (each its own store)."""
    d = tmp_path_factory.mktemp("accept")
    (d / "fast.toml").write_text(fast_procedure_text(readings=20))
    (d / "vertical.toml").write_text(VERTICAL_TOML)
    procs = {}
    for name, bench in [*CASES.items(), ("not_identifiable", None)]:
        folder = d / name
        folder.mkdir()
        write_lab(folder)
        proc = "vertical.toml" if name == "not_identifiable" else "fast.toml"
        cmd = [sys.executable, "-m", "app.cli", "run", "--procedure", str(d / proc),
               "--unit", f"SN-{name.upper()}", "--sim", "--quiet", "--seed", "3",
               "--db", str(folder / "s.sqlite")]
        if name == "guard_simple":  # a lab's restyled template, named by the bench file
            (folder / "styles").mkdir()
            (folder / "styles" / "ours.typ").write_text(default_template().read_text().replace(
                "= Statement of conformity", "= Statement of conformity (restyled by the lab)"))
            bench = f'{bench}\n[certificate]\ntemplate = "styles/ours.typ"\n'
        if bench is not None:
            (folder / "bench.toml").write_text(bench)
            cmd += ["--bench", str(folder / "bench.toml")]
        procs[name] = (folder, subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE,
                                                stderr=subprocess.PIPE, text=True))
    out = {}
    for name, (folder, p) in procs.items():
        stdout, stderr = p.communicate(timeout=240)
        out[name] = (folder, p.returncode, stdout, stderr)
    return out


def _three_views(run):
    """(exit code, stored summary, certificate JSON) of one case."""
    folder, rc, stdout, stderr = run
    with SessionStore(folder / "s.sqlite", create=False) as store:
        summary = store.fits(1)[-1].summary
        passed = store.fits(1)[-1].passed
    files = certify.issue(folder / "s.sqlite", 1, folder / "cert")
    cert = json.loads(files.json.read_text())
    return rc, summary, passed, cert


def _keys(findings):
    return sorted((int(f["attitude"]), f["quantity"], bool(f["outside_tolerance"]))
                  for f in findings)


def _cert_findings(cert):
    """The certificate's failing (attitude, quantity, outside?) recomputed from its table."""
    v = cert["verification"]
    spec = v["specification"]
    tol = {"azimuth": spec["azimuth_deg"], "zenith": spec["zenith_deg"],
           "toolface": spec["toolface_deg"], "total_field": spec["total_field_nt"],
           "dip": spec["dip_deg"]}
    out = []
    for row in v["attitudes"]:
        for q, t in tol.items():
            e, u = row["after"][q], row["u_k2"][q]
            if e is None:
                continue
            fails = abs(e) > t if v["decision_rule"]["key"] == "simple" else abs(e) + u > t
            if fails:
                out.append((row["id"], q, abs(e) > t))
    return sorted(out)


@pytest.mark.parametrize(("case", "verdict", "rule"), [
    ("clear_pass", "PASS", "guarded"),
    ("guard_guarded", "FAIL", "guarded"),
    ("guard_simple", "PASS", "simple"),
    ("clear_fail", "FAIL", "guarded"),
])
def test_exit_code_stored_fit_and_certificate_agree(runs, case, verdict, rule):
    rc, summary, passed, cert = _three_views(runs[case])
    stdout = runs[case][2]
    assert rc == (0 if verdict == "PASS" else 1), runs[case][3]
    assert passed is (verdict == "PASS") and summary["passed"] is (verdict == "PASS")
    assert summary["verdict"] == cert["verification"]["verdict"] == verdict
    # one rule, stated the same way by the run, the store and the certificate
    assert summary["rule"] == cert["verification"]["decision_rule"]["key"] == rule
    assert summary["decision_rule"] == cert["verification"]["decision_rule"]["name"]
    assert summary["decision_rule_text"] == cert["verification"]["decision_rule"]["text"]
    assert f"decision rule: {summary['decision_rule']}" in stdout
    assert summary["reasons"] == cert["verification"]["reasons"]
    assert _keys(summary["findings"]) == _cert_findings(cert)
    assert (verdict == "PASS") == (not summary["findings"])


def test_certificate_uses_the_sessions_turntable_accuracy_not_the_lab_files(runs):
    _rc, summary, _p, cert = _three_views(runs["guard_guarded"])
    # the lab file says 0.01 deg; the bench file the run used says 0.15 deg
    assert summary["axis_accuracy_deg"] == 0.15
    assert cert["traceability"]["turntable"]["axis_accuracy_deg"] == 0.15
    u = [r["u_k2"]["zenith"] for r in cert["verification"]["attitudes"]]
    assert all(x >= 2 * 0.15 / 3 ** 0.5 - 1e-4 for x in u)


def test_guard_band_fail_says_within_tolerance_but_inside_the_guard_band(runs):
    _folder, _rc, stdout, _err = runs["guard_guarded"]
    _rc, summary, _p, cert = _three_views(runs["guard_guarded"])
    assert summary["findings"] and not any(f["outside_tolerance"] for f in summary["findings"])
    assert all(c["max_abs"] < c["limit"] for c in summary["checks"].values())
    assert "FAIL because" in stdout and "(inside the guard band)" in stdout
    assert "GUARD BAND" in stdout
    assert any("within it but inside the guard band" in r
               for r in cert["verification"]["reasons"])


def test_same_probe_passes_under_the_simple_rule_and_says_so(runs):
    _folder, _rc, stdout, _err = runs["guard_simple"]
    _rc, summary, _p, cert = _three_views(runs["guard_simple"])
    assert "simple acceptance, w = 0" in stdout
    assert "no guard band" in cert["verification"]["decision_rule"]["text"]
    # U is still stated on the certificate, and it exceeds the zenith tolerance
    assert max(r["u_k2"]["zenith"] for r in cert["verification"]["attitudes"]) > 0.1


def test_the_bench_files_certificate_template_styles_the_pdf(runs):
    folder = runs["guard_simple"][0]
    files = certify.issue(folder / "s.sqlite", 1, folder / "styled")
    text = subprocess.run(["pdftotext", str(files.pdf), "-"], capture_output=True, text=True,
                          check=True).stdout
    assert "restyled by the lab" in text
    plain = certify.issue(runs["guard_guarded"][0] / "s.sqlite", 1,
                          runs["guard_guarded"][0] / "plain")
    assert "restyled by the lab" not in subprocess.run(
        ["pdftotext", str(plain.pdf), "-"], capture_output=True, text=True, check=True).stdout


def test_clear_fail_names_the_worst_finding_outside_the_tolerance(runs):
    _folder, _rc, stdout, _err = runs["clear_fail"]
    summary = _three_views(runs["clear_fail"])[1]
    assert any(f["outside_tolerance"] for f in summary["findings"])
    assert "(outside the tolerance)" in summary["worst_finding"]
    assert f"FAIL because {summary['worst_finding']}" in stdout


def test_unidentifiable_design_is_recorded_not_fitted_one_line_exit_2(runs):
    folder, rc, stdout, stderr = runs["not_identifiable"]
    assert rc == 2, stderr
    assert "Traceback" not in stderr and "Traceback" not in stdout
    lines = (stdout + stderr).strip().splitlines()
    assert len(lines) == 1, lines
    assert "recorded but not fitted" in lines[0] and "magbench reanalyze 1" in lines[0]
    assert "cannot" in lines[0] or "identif" in lines[0]  # the fit's own reason
    with SessionStore(folder / "s.sqlite", create=False) as store:
        assert store.status(1) == "acquired" and not store.fits(1)
        assert store.next_plan_index(1) is None  # every attitude's readings are kept
        acquired = store.acquisition(1)
        assert len(acquired) == 9 and all(len(rows) == 10 for _p, _a, rows in acquired)
        kinds = [e[1] for e in store.events(1)]
        assert "fit_failed" in kinds
        # a production script resuming it gets an outcome, not an exception
        out = resume_session(1, db=store)
    assert out.exit_code == 2 and out.status == "acquired"
    assert out.error is not None and "recorded but not fitted" in out.error
