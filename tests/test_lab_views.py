"""The lab views on real stores (SQLite and PostgreSQL): a unit calibrated on two benches,
its history and drift, its control charts, `sessions --bench`, and what a user gets
wrong (an unknown serial, too few calibrations, an output over the store)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from procedures.analysis import analyse
from procedures.bench import parse_bench, sim_bench
from procedures.control_chart import MIN_POINTS
from procedures.errors import ProceduresInputError
from procedures.history import control_charts, read_charts, unit_history
from procedures.store.select import open_store
from tests import lab_sessions as lab
from tests.test_store_cli_faults import magbench, one_error_line

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def recorded(store_url: str) -> tuple[str, list[int]]:
    """Six calibrations of lab.SERIAL on two benches, the last after a 100 nT offset jump,
    and one session of another unit."""
    with open_store(store_url) as store:
        sids = lab.calibrations(store)
        lab.record(store, lab.unit(seed=8), seed=1, serial="OTHER-1", on=lab.bench("LAB-3"))
    return store_url, sids


def test_history_lists_every_calibration_across_benches_with_its_drift(store_url: str) -> None:
    with open_store(store_url) as store:
        sids = lab.calibrations(store)
        # a refit of the first: its latest revision is the one the history uses
        analyse(store, sids[0], robust="huber", reason="refit")
        # a verification only (no fit attitudes) is no new calibration of the unit
        verify_only = lab.record(store, lab.unit(), seed=300, fit_attitudes=False)
        assert store.fits(verify_only)[-1].options["mode"] == "verify-only"
        h = unit_history(store, lab.SERIAL)
    assert h.n_sessions == 7
    assert [c.session_id for c in h.calibrations] == sids
    assert [c.bench_id for c in h.calibrations] == ["SIM-1", "LAB-2"] * 3
    assert [c.revision for c in h.calibrations] == [2, 1, 1, 1, 1, 1]
    assert len(h.parameter_names()) == 24  # 12 per triad
    for c in h.calibrations:
        assert 0 < c.verification["azimuth_rms_after"] <= c.verification["azimuth_max_after"]
        mis = c.parameters["mag.misalignment_xy"]
        assert mis.unit == "deg" and 0 < mis.expanded < 0.1  # degrees, not radians
    jump = [d for d in h.drifts if d.name == "mag.offset_x" and d.to_session == sids[-1]]
    assert len(jump) == 1 and jump[0].significant and jump[0].unit == "nT"
    assert jump[0].diff == pytest.approx(100.0, abs=3 * jump[0].expanded)
    steady = [d for d in h.drifts if d.name == "mag.offset_x" and d.to_session != sids[-1]]
    assert len(steady) == 4
    for d in steady:  # the same unit four times: changes of the order of their U
        assert abs(d.diff) < 3 * d.expanded


def test_the_offset_jump_is_out_of_control(store_url: str) -> None:
    with open_store(store_url) as store:
        sids = lab.calibrations(store)
    view = read_charts(lab.SERIAL, db=store_url)  # the Python API, by the store's name
    assert view.check_standard_of == ["SIM-1", "LAB-2"]
    charts = {q.quantity: q for q in view.charts}
    q = charts["mag.offset_x"]
    assert [c.session_id for c in q.calibrations] == sids
    assert q.chart.out_of_control == [len(sids) - 1] and "1" in q.chart.flags[-1]
    assert {"azimuth_rms_after", "azimuth_max_after"} <= set(charts)


def test_sessions_by_bench(recorded: tuple[str, list[int]]) -> None:
    url, sids = recorded
    r = magbench("sessions", "--bench", "LAB-2", "--json", "--db", url)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert [s["id"] for s in got] == sids[1::2]
    assert {s["bench"] for s in got} == {"LAB-2"}
    r = magbench("sessions", "--bench", "LAB-3", "--unit", lab.SERIAL, "--db", url)
    assert r.returncode == 0 and lab.SERIAL not in r.stdout
    text = magbench("sessions", "--bench", "LAB-3", "--db", url).stdout
    assert "OTHER-1" in text and lab.SERIAL not in text


def test_history_cli_table_json_and_plot(recorded: tuple[str, list[int]],
                                         tmp_path: Path) -> None:
    url, sids = recorded
    png = tmp_path / "history.png"
    plot = [] if "://" in url else ["--png", str(png)]  # the plot is the same on either
    r = magbench("history", lab.SERIAL, "--db", url, *plot)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"unit {lab.SERIAL}: 6 calibration(s) in 6 session(s)")
    flagged = [ln for ln in r.stdout.splitlines() if "SIGNIFICANT" in ln]
    assert any(ln.split()[0] == str(sids[-1]) and "drift +" in ln for ln in flagged)
    assert not plot or png.read_bytes().startswith(PNG_MAGIC)
    j = json.loads(magbench("history", lab.SERIAL, "--json", "--db", url).stdout)
    assert [c["session"] for c in j["calibrations"]] == sids
    assert [c["bench"] for c in j["calibrations"]] == ["SIM-1", "LAB-2"] * 3
    off = [d for d in j["drifts"] if d["parameter"] == "mag.offset_x"]
    assert [d["significant"] for d in off][-1] is True
    last = j["calibrations"][-1]["parameters"]["mag.offset_x"]
    assert last["U_k2"] == pytest.approx(2 * last["u1"])


def test_control_chart_cli_csv_and_png(recorded: tuple[str, list[int]],
                                       tmp_path: Path) -> None:
    url, sids = recorded
    png, out = tmp_path / "cc.png", tmp_path / "cc.csv"
    plot = [] if "://" in url else ["--png", str(png)]  # the plot is the same on either
    r = magbench("control-chart", lab.SERIAL, "--db", url, *plot, "--csv", str(out))
    assert r.returncode == 1, r.stderr  # a flagged point
    assert f"{lab.SERIAL} is the check standard of bench SIM-1, LAB-2" in r.stdout
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("mag.offset_x"))
    assert f"OUT OF CONTROL: session {sids[-1]} (rule 1" in line
    rows = list(csv.DictReader(io.StringIO(out.read_text())))
    offx = [row for row in rows if row["quantity"] == "mag.offset_x"]
    assert [int(row["session"]) for row in offx] == sids
    assert "1" in offx[-1]["flags"].split(";") and all(row["flags"] == "" for row in offx[:-1])
    values = [float(row["value"]) for row in offx]
    assert float(offx[0]["mean"]) == pytest.approx(sum(values) / len(values))
    for row in offx:
        lo, mean, hi = (float(row[k]) for k in ("lcl_3s", "mean", "ucl_3s"))
        assert lo < mean < hi and hi - mean == pytest.approx(3 * float(row["sigma"]))
    assert float(offx[-1]["value"]) > float(offx[-1]["ucl_3s"])
    assert not plot or png.read_bytes().startswith(PNG_MAGIC)
    # the other unit is no bench's check standard and has too few calibrations
    assert "needs at least" in one_error_line(
        magbench("control-chart", "OTHER-1", "--db", url))


def test_unknown_serial_is_one_line(recorded: tuple[str, list[int]]) -> None:
    url, _ = recorded
    for cmd in ("history", "control-chart"):
        line = one_error_line(magbench(cmd, "NO-SUCH-UNIT", "--db", url))
        assert "'NO-SUCH-UNIT': no session of this serial" in line


def test_outputs_never_over_the_store_or_each_other(tmp_path: Path) -> None:
    db = tmp_path / "lab.sqlite"
    with open_store(db) as store:
        lab.record(store, lab.unit(), seed=1)
    before = db.read_bytes()
    line = one_error_line(magbench("history", lab.SERIAL, "--db", str(db), "--png", str(db)))
    assert "is the session store; refusing" in line
    wal = f"{db}-wal"
    line = one_error_line(magbench("control-chart", lab.SERIAL, "--db", str(db), "--csv", wal))
    assert "is the session store" in line
    same = tmp_path / "x.out"
    line = one_error_line(magbench("control-chart", lab.SERIAL, "--db", str(db),
                                   "--png", str(same), "--csv", str(same)))
    assert "same file" in line and not same.exists()
    assert db.read_bytes() == before


def test_too_few_calibrations_for_a_chart(tmp_path: Path) -> None:
    from procedures.history import UnitHistory

    with pytest.raises(ProceduresInputError, match=f"needs at least {MIN_POINTS}"):
        control_charts(UnitHistory("SN-1", 2, (), ()))
    db = tmp_path / "s.sqlite"
    with open_store(db) as store:
        lab.record(store, lab.unit(), seed=1, on=lab.bench("LAB-9", check_standard=lab.SERIAL))
    line = one_error_line(magbench("control-chart", lab.SERIAL, "--db", str(db)))
    assert f"1 calibration(s) in the store; a control chart needs at least {MIN_POINTS}" in line
    assert "check standard of bench LAB-9" in line


def test_check_standard_in_a_bench_file() -> None:
    from procedures.bench import SIM_BENCH_TOML, Bench

    b = lab.bench("LAB-2", check_standard="CS-0042")
    assert b.check_standard == "CS-0042"
    assert Bench.from_dict(b.to_dict()) == b
    # a bench without one stores what it always has (its digest does not change)
    assert "check_standard" not in sim_bench().to_dict()
    bad = SIM_BENCH_TOML + '\n[check_standard]\nserial = "CS 42/x"\n'
    with pytest.raises(ProceduresInputError, match=r"bench.toml:\d+: check_standard.serial"):
        parse_bench(bad, "bench.toml")
    with pytest.raises(ProceduresInputError, match="check_standard.probe"):
        parse_bench(SIM_BENCH_TOML + '\n[check_standard]\nprobe = "x"\n', "bench.toml")
