"""The kind the reference magnetometer's profile is stored under with a session: one
constant, the one `run` writes and the one a resume or a certificate looks for."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

from drivers.profiles import reference_profile as reference_profile_path
from procedures import api
from procedures.bench import sim_bench
from procedures.reference_setup import ReferenceSetup
from procedures.store.rows import REFERENCE_PROFILE_KIND, SessionFile


def bench_with_reference():
    return dataclasses.replace(sim_bench(), reference=ReferenceSetup(profile="refmag"))


def test_run_stores_the_reference_profile_under_the_kind_it_is_looked_up_by():
    files, notices = api.device_files(bench_with_reference())
    ref = [f for f in files if f.kind == REFERENCE_PROFILE_KIND]
    assert len(ref) == 1 and notices == []
    assert ref[0].text == Path(reference_profile_path("refmag")).read_text()


def test_a_stored_reference_profile_is_used_over_the_file_on_disk():
    text = Path(reference_profile_path("refmag")).read_text().replace(
        "rate_hz = 10", "rate_hz = 25")
    assert "rate_hz = 25" in text
    stored = SessionFile(REFERENCE_PROFILE_KIND, "/nowhere/refmag.toml",
                         hashlib.sha256(text.encode()).hexdigest(), text)
    prof = api.reference_profile(bench_with_reference(), [stored])
    assert prof.rate_hz == 25
    files, notices = api.device_files(bench_with_reference(), [stored])
    assert stored in files
    assert any("/nowhere/refmag.toml is gone from disk" in n for n in notices)
