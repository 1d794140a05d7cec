"""`run_calibration` on a bench with a reference magnetometer ([reference]): the devices
are the real simulators (turntable over loopback TCP, probe and reference on ptys) at the
addresses a bench file gives, the store a real SQLite file.

The reference's profile is stored with the session, its identity recorded, its frames
stored; a reference whose field disagrees with the bench's is refused before the table
moves; an optional one that does not answer is left out and the run goes on."""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from drivers.profiles import reference_profile
from drivers.sim.refmag_sim import RefmagSimConfig, RefmagSimulator
from procedures import simbench
from procedures.api import run_calibration
from procedures.bench import Bench, sim_bench
from procedures.preflight import PreflightFailed
from procedures.reference_setup import ReferenceSetup
from procedures.store import SessionStore
from procedures.store.select import open_store
from tests.store_helpers import fast_procedure

UNIT = "SN-REF1"


@dataclasses.dataclass
class RefBench:
    bench: Bench
    sim: Any
    ref: RefmagSimulator


@contextlib.contextmanager
def ref_bench(extra_down_nt: float = 0.0, optional: bool = False) -> Iterator[RefBench]:
    """The simulators, and a bench pointing at them with a reference whose field is the
    bench's plus `extra_down_nt` downwards."""
    base = sim_bench()
    dip = math.radians(base.field.dip_deg)
    ned = (base.field.total_nt * math.cos(dip), 0.0,
           base.field.total_nt * math.sin(dip) + extra_down_nt)
    sim = simbench.start(UNIT, base, simbench.SimOptions(speed_scale=20.0), seed=1)
    try:
        with RefmagSimulator(RefmagSimConfig(main_ned_nt=ned)) as ref:
            host, port = sim.modbus_address.rsplit(":", 1)
            bench = dataclasses.replace(
                base,
                turntable={**base.turntable, "host": host, "port": int(port)},
                probe={**base.probe, "port": sim.probe_path},
                reference=ReferenceSetup(profile="refmag", port=ref.path, optional=optional))
            yield RefBench(bench, sim, ref)
    finally:
        sim.stop()


def test_a_run_records_the_reference_its_profile_and_its_frames(store_url):
    with ref_bench() as rb:
        out = run_calibration(fast_procedure(), UNIT, bench=rb.bench, db=store_url)
    assert out.status == "completed", out
    store = open_store(store_url, create=False)
    files = {f.kind: f for f in store.session_files(out.session_id)}
    assert files["refmag-profile"].text == Path(reference_profile("refmag")).read_text()
    events = store.events(out.session_id)
    connected = [d for _, k, _, d in events if k == "reference"]
    assert connected == [{"model": "FG-REF", "serial": "SIMREF01", "firmware": "2.0.1",
                          "port": rb.ref.path, "axes": ["north", "east", "down"],
                          "optional": False}]
    frames = store.reference_samples(out.session_id)
    readings = [row.host_time for _, _, rows in store.acquisition(out.session_id)
                for row in rows]
    assert frames[0].host_time <= min(readings) and frames[-1].host_time >= max(readings) - 0.2
    assert store.reference_status(out.session_id)


def test_a_reference_field_off_the_bench_is_refused_before_the_table_moves(tmp_path):
    db = tmp_path / "lab.sqlite"
    with ref_bench(extra_down_nt=3000.0) as rb:
        with pytest.raises(PreflightFailed) as err:
            run_calibration(fast_procedure(), UNIT, bench=rb.bench, db=db)
        assert not rb.sim.turntable.homed and not rb.sim.turntable.moving
    msg = str(err.value)
    assert "\n" not in msg
    assert "reference field agrees" in msg and "50000 nT" in msg and "2000 nT" in msg
    assert "nothing was moved or recorded" in msg
    assert not db.exists() or SessionStore(db).session_ids() == []


def test_an_optional_reference_that_does_not_answer_is_left_out(tmp_path):
    db = tmp_path / "lab.sqlite"
    with ref_bench(optional=True) as rb:
        rb.ref.inject("silence")
        out = run_calibration(fast_procedure(), UNIT, bench=rb.bench, db=db)
    assert out.status == "completed", out
    events = SessionStore(db).events(out.session_id)
    kinds = [k for _, k, _, _ in events]
    assert "reference" not in kinds and "fault" not in kinds
    notices = [d["message"] for _, k, _, d in events if k == "notice"]
    assert any("optional reference magnetometer" in m for m in notices)
    assert kinds.count("reference_lost") == 1


def test_a_simulated_run_records_the_simulated_reference(tmp_path):
    from procedures.simbench import DEFAULT_REFERENCE_CLOCK_OFFSET_S

    db = tmp_path / "lab.sqlite"
    opt = simbench.SimOptions(speed_scale=20.0, reference=True)
    out = run_calibration(fast_procedure(), UNIT, sim=opt, db=db, seed=3)
    assert out.status == "completed", out
    store = SessionStore(db)
    assert [k for _, k, _, _ in store.events(out.session_id)].count("reference") == 1
    assert store.reference_samples(out.session_id)
    status = store.reference_status(out.session_id)[-1]
    # the simulated reference's clock runs ahead of the host's: host - reference < 0
    assert status.offset_s == pytest.approx(-DEFAULT_REFERENCE_CLOCK_OFFSET_S, abs=0.010)
