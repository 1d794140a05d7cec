"""The field choices of issue 12 on a real thermal session (no reference frames): recorded
on the simulators through the CLI, then reanalysed with `--field float-plateau` (one field
block per fit plateau), `--field float-block` (one per block of run time) and `--field
fixed` (what the default gave)."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from procedures.analysis import reading_times, readings_and_plateaus
from procedures.field_choice import CHOICE_TEXTS
from procedures.fit_summary import FitSummary
from procedures.store import SessionStore

ROOT = Path(__file__).resolve().parents[1]
THERMAL_3 = Path(__file__).parent / "data" / "thermal-3.toml"
REVISION = re.compile(r"^session (\d+), fit revision (\d+): ", re.M)

pytestmark = pytest.mark.slow


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT,
                          env=dict(os.environ), capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """One simulated run of the 4-plateau procedure (25, 70, 120 deg C fitted, 95 held out);
    no reference magnetometer, so its run fit took the default: the fixed site field."""
    db = tmp_path_factory.mktemp("plateau") / "lab.sqlite"
    out = cli("run", "--procedure", str(THERMAL_3), "--unit", "SN-FPLAT", "--sim",
              "--soak-time-scale", "100", "--seed", "3", "--db", str(db), "--quiet")
    assert out.returncode in (0, 1), out.stderr
    st = SessionStore(db)
    (sid,) = st.session_ids()
    return db, sid


def reanalyze(db: Path, sid: int, *args: str):
    """Run `magbench reanalyze` and return its output and the fit revision it stored."""
    out = cli("reanalyze", str(sid), *args, "--db", str(db))
    assert out.returncode in (0, 1), out.stderr
    assert "Traceback" not in out.stderr
    m = REVISION.search(out.stdout)
    assert m is not None and int(m.group(1)) == sid, out.stdout
    rev = int(m.group(2))
    (fit,) = [f for f in SessionStore(db).fits(sid) if f.revision == rev]
    return out, fit


def same(a: Any, b: Any, path: str = "") -> None:
    """Two parsed JSON documents agree: same keys and strings, numbers to 1e-9 relative."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), path
        for k in a:
            same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            same(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool):
        assert b == pytest.approx(a, rel=1e-9, abs=1e-12), path
    else:
        assert a == b, path


def result_body(fit) -> dict[str, Any]:
    d = json.loads(fit.result_json)
    d.pop("created_utc")
    return d


def test_float_plateau_fits_one_field_block_per_fit_plateau(session):
    db, sid = session
    out, fit = reanalyze(db, sid, "--field", "float-plateau")
    st = SessionStore(db)
    plateaus = sorted(st.plateaus(sid), key=lambda q: q.idx)
    fit_plateaus = [q.idx for q in plateaus if q.role == "fit"]
    assert len(fit_plateaus) == 3  # 25, 70 and 120 deg C; 95 is held out
    _, fit_p = readings_and_plateaus(st, sid, "fit")
    # the revision records the choice: its options, its summary and the result's field
    assert fit.options["field"] == "float-plateau" and "field_block_s" not in fit.options
    summary = FitSummary.from_dict(fit.summary)
    fu = summary.field_used
    assert fu is not None and fu.choice == "float-plateau" and fu.source == "site"
    assert fit.summary["field"]["choice"] == "float-plateau"
    assert fu.n_blocks == len(fit_plateaus) and fu.block_s is None
    # the dip alone: a total field per plateau is confounded with K(T) (field_choice.py)
    assert list(fu.floated) == ["dip"]
    assert f"field: float-plateau: {CHOICE_TEXTS['float-plateau']}" in out.stdout
    # one block per fit plateau, labelled with the plateau's index, holding its readings
    fm = json.loads(fit.result_json)["field"]
    assert fm["floated"] == list(fu.floated)
    assert [b["label"] for b in fm["blocks"]] == fit_plateaus
    assert [b["n_readings"] for b in fm["blocks"]] == [int(np.count_nonzero(fit_p == k))
                                                       for k in fit_plateaus]
    # the simulated field is constant: every plateau's fitted dip is the site dip, and
    # (when floated) its total field agrees with the site's within its own stated U
    site = json.loads(fit.result_json)["reference"]
    for b in fm["blocks"]:
        assert b["dip"]["value"] == pytest.approx(site["dip_deg"], abs=0.05), b
        if "total_field" in fu.floated:
            assert abs(b["total_field"]["value"] - site["total_nt"]) <= \
                3.0 * b["total_field"]["U_k2"] + 1.0, b
    # the fit succeeded and its verification is stored: held-out rows at every plateau
    assert fit.result_json and fit.verification_json
    rows = json.loads(fit.verification_json)["attitudes"]
    assert sorted({r["plateau"] for r in rows}) == [q.idx for q in plateaus]
    assert [p.setpoint_c for p in summary.plateaus] == [q.setpoint_c for q in plateaus]
    assert summary.passed == fit.passed
    assert all(p.n_attitudes > 0 for p in summary.plateaus)
    # in this constant field the calibration is as good as with the field fixed: it
    # passes (floating the total field too failed by 544 and 741 nT at 95 and 120 deg C)
    assert fit.passed is True, fit.verification_json


def test_fixed_gives_what_the_default_gave(session):
    db, sid = session
    run_fit = SessionStore(db).fits(sid)[0]  # the run's fit: the default without frames
    _, default = reanalyze(db, sid)
    _, fixed = reanalyze(db, sid, "--field", "fixed")
    for f in (run_fit, default, fixed):
        assert "field" not in f.options and "field_block_s" not in f.options
        assert f.summary["field"]["choice"] == "fixed"
        assert f.summary["field"]["n_blocks"] == 0
        assert "field" not in json.loads(f.result_json)  # no field model, as before
    same(result_body(default), result_body(fixed))
    same(result_body(run_fit), result_body(fixed))
    same(json.loads(default.verification_json), json.loads(fixed.verification_json))
    assert fixed.passed == default.passed == run_fit.passed


def test_float_block_has_one_block_per_block_length_of_run_time(session):
    db, sid = session
    st = SessionStore(db)
    t = np.sort(reading_times(st, sid, "fit"))
    duration = float(t[-1] - t[0])
    # longer than the longest pause between fit readings (a soak), so no block is empty
    block_s = float(math.ceil(1.05 * float(np.max(np.diff(t)))))
    assert 10.0 <= block_s < duration / 1.5, (block_s, duration)
    out, fit = reanalyze(db, sid, "--field", "float-block", "--field-block-s", f"{block_s:g}")
    fu = FitSummary.from_dict(fit.summary).field_used
    assert fu is not None and fu.choice == "float-block" and fu.block_s == block_s
    assert fit.options["field"] == "float-block" and fit.options["field_block_s"] == block_s
    # blocks start at the first fit reading, every block_s seconds (field_choice.plan:
    # floor((t - t0) / block_s)): the duration over the block length, rounded up, when
    # the duration is not a whole number of blocks
    expected = math.floor(duration / block_s) + 1
    assert expected == math.ceil(duration / block_s) or duration % block_s == 0
    assert fu.n_blocks == expected, (duration, block_s)
    fm = json.loads(fit.result_json)["field"]
    assert [b["label"] for b in fm["blocks"]] == list(range(expected))
    assert sum(b["n_readings"] for b in fm["blocks"]) == t.size
    assert f"({block_s:g} s)" in out.stdout
    assert fit.verification_json
