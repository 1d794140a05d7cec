"""Identifiers (serials, bench ids, procedure names, attitude keys) validated where they
enter, by one rule (drivers/identifiers.py); a serial with a newline is refused, not written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.errors import ProbeNak
from drivers.identifiers import (
    MAX_LENGTH,
    RULE,
    IdentifierError,
    check_identifier,
    identifier_problem,
)
from drivers.probe import Probe
from drivers.sim import start_simulated_bench
from drivers.sim.probe_sim import ProbeIdentityData
from procedures.bench import parse_bench
from procedures.errors import ProceduresInputError
from procedures.procedure import parse_procedure

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("ok", ["SN-0001", "SIM0001", "MB-3", "G1-01~az~zen", "v1.2.0",
                                "a", "X" * MAX_LENGTH, "S_1+2"])
def test_ordinary_identifiers_pass(ok):
    assert identifier_problem(ok) is None and check_identifier(ok, "--unit") == ok


@pytest.mark.parametrize("bad", ["", " ", "SN\nmag_M 1 0 0", "SN\r", "SN,1", "a b", "SN;1",
                                 "X" * (MAX_LENGTH + 1), "-rf", "SN\t1", "SN\x00", "Sé",
                                 'S"1', "S'1", "S/1", "S\\1", "S=1", "S#1", "S*1", "S$1"])
def test_separators_newlines_and_oversize_are_refused_saying_the_rule(bad):
    with pytest.raises(IdentifierError) as info:
        check_identifier(bad, "--unit")
    msg = str(info.value)
    assert msg.startswith("--unit: ") and "\n" not in msg and RULE in msg


@given(st.text(max_size=80))
def test_an_accepted_identifier_is_safe_in_every_writer(text):
    # What the coefficient files, C header, CSV and digest text need: one token, one line.
    if identifier_problem(text) is None:
        assert 1 <= len(text) <= MAX_LENGTH and text.isascii() and text.isprintable()
        assert not any(c in text for c in " ,;\"'\\/=#*$\r\n\t")
        assert not text.startswith("-")


def test_the_message_says_what_is_wrong():
    assert identifier_problem("-rf") == "starts with '-'"
    assert identifier_problem("SN\n1") == "'\\n' is not allowed"
    assert identifier_problem("") == "empty"


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)


@pytest.mark.parametrize("unit", ["", "SN-1\nmag_M 9 9 9", "SN 1", "SN,1"])
def test_run_refuses_a_bad_unit_before_anything_starts(tmp_path, unit):
    # Before: "" and a newline were accepted; the serial went into the session, the
    # certificate and the firmware coefficients file (injecting mag_M lines).
    db = tmp_path / "s.sqlite"
    p = run_cli("run", "--procedure", "quick-12", "--unit", unit, "--sim", "--db", str(db),
                "--quiet", cwd=tmp_path)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr.count("\n") == 1 and p.stderr.startswith("magbench: error: --unit: ")
    assert "Traceback" not in p.stderr


@pytest.mark.parametrize("serial", ["SN\nmag_M 1 0 0", "", "SN 7"])
def test_a_probe_that_reports_a_bad_serial_is_refused_at_identify(serial):
    b = start_simulated_bench(identity=ProbeIdentityData(serial=serial))
    try:
        with pytest.raises(ProbeNak, match="serial"):
            Probe(b.probe_profile).open().identify()
    finally:
        b.stop()


BENCH = ('[bench]\nid = "{id}"\nlab = "L"\n[location]\nlatitude_deg = 55\nlongitude_deg = 37\n'
         '[field]\nsource = "measured"\ntotal_nt = 50000\ndip_deg = 65\n'
         "[turntable]\naxis_accuracy_deg = 0.01\n")


@pytest.mark.parametrize("bench_id", ["B 1", "B,1", "B\\n1", "x" * 65])
def test_a_bench_id_is_an_identifier(bench_id):
    text = BENCH.format(id=bench_id)
    with pytest.raises(ProceduresInputError, match=r"^b\.toml:2: bench\.id: "):
        parse_bench(text, "b.toml")


PROC = '[procedure]\nname = "{name}"\n[[attitudes]]\n{key}alpha = 0\ntheta = 90\nphi = 0\n'


@pytest.mark.parametrize(("name", "key", "where"), [
    ("my proc", "", r"^p\.toml:2: procedure\.name: "),
    ("ok", 'key = "A,1"\n', r"^p\.toml:4: attitudes\[0\]\.key: "),
    ("ok", 'key = "A\\n1"\n', r"^p\.toml:4: attitudes\[0\]\.key: "),
])
def test_procedure_names_and_attitude_keys_are_identifiers(name, key, where):
    with pytest.raises(ProceduresInputError, match=where):
        parse_procedure(PROC.format(name=name, key=key), "p.toml")


def test_a_grid_key_prefix_is_an_identifier():
    text = ('[procedure]\nname = "g"\n[[grids]]\nkey = "G 1"\nalpha = [0]\ntheta = [90]\n'
            "phi = [0]\n")
    with pytest.raises(ProceduresInputError, match=r"^p\.toml:4: grids\[0\]\.key: "):
        parse_procedure(text, "p.toml")
