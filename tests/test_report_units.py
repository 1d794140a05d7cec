"""Pure parts of reports/: number formatting, canonical digest, decision rule, register."""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import sqlite3

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from reports import decision, digest, firmware, labfile, numbers
from reports.errors import ReportInputError
from reports.register import CertificateRegister

finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e9, max_value=1e9)


@given(finite)
def test_a_coefficient_is_written_the_same_in_json_and_text(x):
    c = numbers.coefficient(x)
    assert json.dumps(c) == numbers.text(c)
    assert float(numbers.text(c)) == c
    if x != 0:
        assert abs(c - x) <= 5e-7 * abs(x) * (1 + 1e-9)


@given(finite, st.floats(min_value=1e-9, max_value=1e6))
def test_uncertainty_has_two_significant_digits_and_the_value_its_decimals(x, u):
    v, uu = numbers.with_uncertainty(x, u)
    mantissa = numbers.text(uu).split("e")[0]  # the string the certificate shows
    digits = mantissa.replace(".", "").lstrip("-").lstrip("0").rstrip("0")
    assert 1 <= len(digits) <= 2
    assert math.isclose(uu, u, rel_tol=0.06)
    # The value is rounded to the decimal place of U's last digit.
    step = 10.0 ** (math.floor(math.log10(uu)) - 1)
    assert abs(v - x) <= step / 2 * (1 + 1e-6) + 1e-12 * abs(x)
    assert json.dumps(v) == numbers.text(v)


def test_rounding_examples_a_metrologist_would_write():
    assert numbers.with_uncertainty(1.0123456, 0.000234) == (1.01235, 0.00023)
    assert numbers.with_uncertainty(88.11977, 1.53) == (88.1, 1.5)
    assert numbers.with_uncertainty(0.41, 0.0996) == (0.41, 0.1)
    assert numbers.text(numbers.angle(-0.00001)) == "0.0"


def test_non_finite_numbers_are_refused():
    with pytest.raises(ValueError):
        numbers.text(float("nan"))


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | finite.map(numbers.coefficient)
    | st.text(max_size=8),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=5), kids,
                                                              max_size=4),
    max_leaves=20,
)


@given(st.dictionaries(st.text(max_size=6), json_values, max_size=6))
def test_canonical_json_survives_a_round_trip_through_a_file(doc):
    text = json.dumps(doc, indent=3)  # any layout, any key order a reader might write
    again = json.loads(text)
    assert digest.canonical_json(again) == digest.canonical_json(doc)


def test_the_content_digest_ignores_only_its_own_field():
    cert = {"a": 1.5, "digests": {"raw_data": "x"}}
    sealed = digest.seal(cert)
    assert digest.content_digest(sealed) == sealed["digests"]["content"]
    sealed["digests"]["raw_data"] = "y"
    assert digest.content_digest(sealed) != sealed["digests"]["content"]


TOL = {"azimuth": 0.3, "zenith": 0.1, "toolface": 0.1}


def row(az, u=0.05):
    return {"id": 4, "after": {"azimuth": az, "zenith": 0.0, "toolface": None},
            "u_k2": {"azimuth": u, "zenith": u, "toolface": None}}


def test_guarded_acceptance_boundary():
    assert decision.findings([row(0.25, 0.05)], TOL) == []  # |e| + U == T passes
    f = decision.findings([row(0.26, 0.05)], TOL)
    assert [(x.attitude, x.quantity, x.outside_tolerance) for x in f] == [(4, "azimuth", False)]
    assert "inside the guard band" in decision.reasons(f)[0]
    f = decision.findings([row(-0.31, 0.05)], TOL)
    assert f[0].outside_tolerance and "1 outside the tolerance" in decision.reasons(f)[0]


def test_expanded_uncertainty_treats_turntable_accuracy_as_rectangular():
    assert math.isclose(decision.expanded_uncertainty(0.01, None), 2 * 0.01 / math.sqrt(3))
    assert math.isclose(decision.expanded_uncertainty(0.0, 0.02), 0.04)


def _reserve_many(path, n, q):
    with CertificateRegister(path) as reg:
        q.put([reg.reserve("LAB", "s", 1) for _ in range(n)])


def test_numbers_are_sequential_survive_restarts_and_are_unique_across_processes(tmp_path):
    path = tmp_path / "certificates.sqlite"
    with CertificateRegister(path) as reg:
        assert reg.reserve("LAB", "s", 1) == "LAB-000001"
        assert reg.reserve("OTHER", "s", 1) == "OTHER-000001"  # per lab
    with CertificateRegister(path) as reg:  # a restart
        assert reg.reserve("LAB", "s", 1) == "LAB-000002"
    q: mp.Queue = mp.get_context("spawn").Queue()
    procs = [mp.get_context("spawn").Process(target=_reserve_many, args=(path, 15, q))
             for _ in range(2)]
    for p in procs:
        p.start()
    got = q.get(timeout=60) + q.get(timeout=60)
    for p in procs:
        p.join(timeout=60)
    assert sorted(got) == [f"LAB-{i:06d}" for i in range(3, 33)]


def test_issued_numbers_can_be_neither_changed_nor_deleted(tmp_path):
    path = tmp_path / "c.sqlite"
    with CertificateRegister(path) as reg:
        n = reg.reserve("LAB", "s", 1)
        reg.mark_issued(n, "ab" * 32)
    con = sqlite3.connect(path)
    with pytest.raises(sqlite3.DatabaseError, match="never"):
        con.execute("UPDATE numbers SET seq = 1")
    with pytest.raises(sqlite3.DatabaseError, match="never"):
        con.execute("DELETE FROM issued")


def test_a_bad_lab_code_is_refused(tmp_path):
    with CertificateRegister(tmp_path / "c.sqlite") as reg, pytest.raises(ReportInputError):
        reg.reserve("lab code", "s", 1)


@pytest.mark.parametrize("text, expect", [
    ("[lab]\nname = 'L'\naddress = 'A'\n", "lab.code is missing"),
    ("[lab]\nname = 'L'\naddress = 'A'\ncode = 'X'\n[labb]\n", "x.toml:5: unknown table [labb]"),
    ("[lab]\nname = 'L'\naddress = 'A'\ncode = 'X'\ncolour = 1\n",
     "x.toml:5: lab.colour: unknown key"),
    ("[lab]\nname = 'L'\naddress = ''\ncode = 'X'\n", "x.toml:3: lab.address: must not be empty"),
    ("[lab\n", "x.toml: not valid TOML"),
])
def test_lab_file_errors_name_file_line_and_key(text, expect):
    with pytest.raises(ReportInputError) as e:
        labfile.parse(text, "x.toml")
    assert expect in str(e.value)


def test_every_schema_field_is_documented_and_the_example_lab_file_is_valid():
    from pathlib import Path

    from reports import jsonfile

    doc = Path("docs/certificate-json.md").read_text()
    for name in jsonfile.schema()["properties"]:
        if name not in ("$schema", "schema_version"):
            assert f"`{name}" in doc, name
    lab = labfile.load(Path("reports/example-lab.toml"))
    assert lab["lab"]["code"] == "MBDEMO"


# --- identifiers in the firmware files: any text, one token, read back exactly -----------
# any text, and text made of the characters that break each format
identifiers = st.text() | st.text(st.sampled_from('?/*"\\#| \n\r\t\x00\x7fü0a'))

def _c_literal_bytes(lit: str) -> bytes:
    """What a C compiler makes of a string literal of the escapes _c_string uses."""
    assert lit[0] == lit[-1] == '"'
    body, out, i = lit[1:-1], bytearray(), 0
    while i < len(body):
        ch = body[i]
        assert ch >= " " and ch <= "~" and ch != '"', repr(ch)  # nothing raw in the source
        if ch != "\\":
            assert body[i:i + 2] != "??", "a trigraph"
            out += ch.encode("ascii")
            i += 1
        elif body[i + 1] in '"\\?':
            out += body[i + 1].encode("ascii")
            i += 2
        else:
            out.append(int(body[i + 1:i + 4], 8))
            i += 4
    return bytes(out)


@given(identifiers)
@example("SN-1\n")  # a final newline once slipped through as a bare value
def test_any_identifier_is_one_token_in_the_coefficient_file(s):
    v = firmware.text_value(s)
    assert v and (v.startswith('"') or not any(c.isspace() for c in v))
    assert "\n" not in v and "\r" not in v and not v.startswith("#")
    assert (json.loads(v) if v.startswith('"') else v) == s


@given(identifiers)
def test_any_identifier_is_a_c_string_literal_that_reads_back(s):
    assert _c_literal_bytes(firmware._c_string(s)) == s.encode("utf-8")


@given(identifiers)
@example("???")  # one pass of replacements left a "??" here
@example("*//*/")
@example("/**/")
def test_any_identifier_stays_inside_a_one_line_c_comment(s):
    c = firmware._c_comment(s)
    assert not any(x in c for x in ("*/", "/*", "??", "\n", "\r"))
