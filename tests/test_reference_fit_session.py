"""The field a session's fit expects (issue 12): a reference magnetometer's stored frames
remove a storm's variation; float-*; fixed keeps older sessions' fits unchanged."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from reference_sessions import HOST0, record, systematic_azimuth_error

from calibration.fit import fit
from calibration.result import CalibrationResult
from procedures.analysis import DEFAULT_FREE, prepare_fit, readings_for, reference_of
from procedures.bench import Bench
from procedures.errors import ProceduresInputError
from procedures.fit_summary import FitSummary
from procedures.procedure import ModelSpec
from procedures.store.rows import ReferenceRow
from procedures.store.select import open_store

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def storm(tmp_path_factory):
    """A 6.4-minute run in a 200 nT storm ramp with a 30 nT step, with the reference."""
    db = tmp_path_factory.mktemp("storm") / "s.sqlite"
    return db, record(db)


@pytest.fixture(scope="module")
def quiet(tmp_path_factory):
    """The same run in a constant field, recorded without a reference (an older session)."""
    db = tmp_path_factory.mktemp("quiet") / "q.sqlite"
    return db, record(db, variation=None, frames=False)


def _fit(db, sid, **kw):
    store = open_store(db, create=False)
    try:
        return prepare_fit(store, sid, **kw)
    finally:
        store.close()


def _rms_max(p, rec):
    e = systematic_azimuth_error(CalibrationResult.from_json(p.result_json), rec)
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e**2))), float(np.abs(e).max())


def test_the_reference_removes_a_storm_that_the_fixed_field_absorbs(storm):
    db, rec = storm
    ref = _fit(db, rec.session_id)  # the default with frames
    fixed = _fit(db, rec.session_id, field="fixed")
    r_rms, r_max = _rms_max(ref, rec)
    f_rms, f_max = _rms_max(fixed, rec)
    # bench_field_variation's measure: corrections on noise-free held-out readings
    assert r_rms < 0.2 * f_rms and r_max < 0.3 * f_max, (r_rms, f_rms, r_max, f_max)
    assert r_rms < 0.01  # the probe's own noise floor here is about 0.003 deg
    res = CalibrationResult.from_json(ref.result_json)
    assert res.field_model is not None and res.field_model.source == "reference"
    fu = ref.summary.field_used
    assert fu is not None and fu.choice == "reference" and fu.n_uncovered == 0
    assert fu.clock_offset_s == pytest.approx(3.2, abs=0.010)  # found to within 10 ms
    assert ref.options["field"] == "reference"
    stored = FitSummary.from_dict(ref.summary.to_dict())
    assert stored.field_used == fu
    assert any(line.startswith("field: reference") for line in ref.summary.lines())
    # held out late in the storm, verified in the site field the fit expected
    az = ref.summary.verification["after"]["azimuth"]["rms"]
    assert az < 0.05 and ref.passed, az


def test_the_run_fit_revision_used_the_reference(storm):
    db, rec = storm
    store = open_store(db, create=False)
    try:
        (f,) = store.fits(rec.session_id)
    finally:
        store.close()
    assert f.options["field"] == "reference"
    assert f.summary["field"]["choice"] == "reference"
    assert json.loads(f.result_json)["field"]["source"] == "reference"


def test_float_block_floats_the_field_per_block_of_run_time(storm):
    db, rec = storm
    p = _fit(db, rec.session_id, field="float-block", field_block_s=130.0)
    fu = p.summary.field_used
    assert fu is not None and fu.choice == "float-block" and fu.block_s == 130.0
    res = CalibrationResult.from_json(p.result_json)
    assert res.field_model is not None and len(res.field_model.blocks) == 3  # 384 s / 130 s
    assert p.options["field_block_s"] == 130.0


def test_readings_in_a_gap_of_the_reference_get_their_own_field(tmp_path):
    rec = record(tmp_path / "g.sqlite", per_attitude=5, gap_s=(100.0, 180.0), status=False)
    p = _fit(tmp_path / "g.sqlite", rec.session_id)
    fu = p.summary.field_used
    assert fu is not None and fu.choice == "reference"
    assert fu.n_uncovered == 10 * 5  # attitudes 13 to 22 fall in the gap
    res = CalibrationResult.from_json(p.result_json)
    assert res.field_model is not None and len(res.field_model.blocks) == 2
    assert "without reference frames" in fu.line()
    # without status rows the offset is estimated from the frames (3 ms least latency)
    assert fu.clock_offset_s == pytest.approx(3.2, abs=0.010)


def test_without_frames_the_fit_is_the_one_every_older_session_had(quiet):
    db, rec = quiet
    default = _fit(db, rec.session_id)
    fixed = _fit(db, rec.session_id, field="fixed")
    # what the analysis did before the field choice: calibration.fit on the readings
    store = open_store(db, create=False)
    try:
        r = readings_for(store, rec.session_id, "fit")
        bench = Bench.from_dict(store.session(rec.session_id).bench)
    finally:
        store.close()
    before = fit(r, reference_of(bench), free=list(DEFAULT_FREE), robust=None,
                 source=f"session {rec.session_id}", degrees=None,
                 t_ref_c=ModelSpec().t_ref_c)

    def body(text):
        d = json.loads(text)
        d.pop("created_utc")
        return d

    assert body(default.result_json) == body(fixed.result_json) == body(before.to_json())
    assert "field" not in json.loads(default.result_json)  # no field model: as before
    assert "field" not in default.options and "field_block_s" not in default.options
    assert default.summary.field_used is not None
    assert default.summary.field_used.choice == "fixed"
    assert not any(line.startswith("field:") for line in default.summary.lines())


@pytest.mark.parametrize("kw, words", [
    ({"field": "reference"}, "has no reference magnetometer frames"),
    ({"field": "float-plateau"}, "has no temperature plateaus"),
    ({"field": "float-block", "field_block_s": 1.0}, "expected a block length from 10"),
    ({"field": "fixed", "field_block_s": 60.0}, "only with --field float-block"),
    ({"field": "sometimes"}, "expected one of reference, float-plateau"),
])
def test_a_field_the_session_cannot_have_is_one_line(quiet, kw, words):
    db, rec = quiet
    with pytest.raises(ProceduresInputError, match=words):
        _fit(db, rec.session_id, **kw)


def _cli(*args, db):
    return subprocess.run([sys.executable, "-m", "app.cli", *args, "--db", str(db)],
                          cwd=ROOT, env=dict(os.environ), capture_output=True, text=True,
                          timeout=300)


def test_reanalyze_field_on_the_command_line(storm, quiet):
    db, rec = storm
    r = _cli("reanalyze", str(rec.session_id), "--field", "float-block", "--field-block-s",
             "200", db=db)
    assert r.returncode in (0, 1), r.stderr
    assert "field: float-block: total field and dip floated per block of run time (200 s)" \
        in r.stdout
    qdb, qrec = quiet
    for args, words in (
        (("--field", "reference"), "has no reference magnetometer frames"),
        (("--field", "float-block", "--field-block-s", "inf"), "expected a block length"),
        (("--field", "wobbly"), "invalid choice"),
    ):
        r = _cli("reanalyze", str(qrec.session_id), *args, db=qdb)
        assert r.returncode == 2, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert words in lines[-1] and "Traceback" not in r.stderr
        if args[1] != "wobbly":  # argparse's own refusal comes after its usage
            assert len(lines) == 1, lines


def test_a_record_too_short_to_align_is_one_line_and_fixed_still_fits(tmp_path):
    db = tmp_path / "one.sqlite"
    rec = record(db, per_attitude=2, variation=None, frames=False)
    store = open_store(db, create=False)
    try:
        store.add_reference_samples(rec.session_id, [
            ReferenceRow(HOST0 + 1.0, 0, int((HOST0 + 1.0) * 1000), (0.0, 19_000.0, -45_000.0),
                         21.0)])
    finally:
        store.close()
    with pytest.raises(ProceduresInputError, match=r"session \d+: reference: 1 usable frame"):
        _fit(db, rec.session_id)  # reference, the default with frames
    p = _fit(db, rec.session_id, field="fixed")
    assert p.summary.field_used is not None and p.summary.field_used.clock_offset_s is None
