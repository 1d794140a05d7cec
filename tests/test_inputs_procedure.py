"""Procedure files: sizes bounded and duplicated attitudes refused at load, file:line."""

from __future__ import annotations

import pytest

from procedures.errors import ProceduresInputError
from procedures.procedure import MAX_ATTITUDES, builtin_names, load_procedure, parse_procedure

BASE = '[procedure]\nname = "t"\n[acquisition]\nreadings = 20\n'


def refused(text: str) -> str:
    with pytest.raises(ProceduresInputError) as info:
        parse_procedure(text, "p.toml")
    msg = str(info.value)
    assert msg.startswith("p.toml:") and "\n" not in msg
    return msg


def line_of(text: str, needle: str, nth: int = 1) -> int:
    hits = [i for i, line in enumerate(text.splitlines(), 1) if needle in line]
    return hits[nth - 1]


def test_a_grid_too_large_to_order_is_refused_with_the_limit():
    # Before: a step of 1e-3 deg built 360,000 values per axis; ordering then builds an
    # n x n matrix and dies of MemoryError (or runs for hours).
    text = BASE + ("[[grids]]\nalpha = {start = 0, stop = 360, step = 0.001}\n"
                   "theta = [30, 90]\nphi = [0]\n")
    msg = refused(text)
    assert msg.startswith(f"p.toml:{line_of(text, '[[grids]]')}: grids[0]") or \
        msg.startswith(f"p.toml:{line_of(text, 'alpha =')}: grids[0].alpha")
    assert str(MAX_ATTITUDES) in msg


def test_a_product_of_small_axes_past_the_limit_is_refused_before_it_is_built():
    text = BASE + ("[[grids]]\nalpha = {start = 0, stop = 360, step = 1}\n"
                   "theta = {start = 0, stop = 180, step = 1}\n"
                   "phi = {start = 0, stop = 360, step = 1}\nreversal = true\n")
    msg = refused(text)
    assert f"p.toml:{line_of(text, '[[grids]]')}: grids[0]: " in msg
    assert f"at most {MAX_ATTITUDES}" in msg


def test_a_long_attitude_list_past_the_limit_is_refused():
    rows = "".join(f"[[attitudes]]\nalpha = {i % 360}\ntheta = {i // 360 + 1}\nphi = 0\n"
                   for i in range(MAX_ATTITUDES + 1))
    assert f"at most {MAX_ATTITUDES}" in refused(BASE + rows)


def test_the_limit_itself_is_accepted():
    text = BASE + ("[[grids]]\nalpha = {start = 0, stop = 360, step = 3.6}\n"
                   f"theta = [{', '.join(str(t) for t in range(10, 10 + MAX_ATTITUDES // 100))}]"
                   "\nphi = [0]\n")
    assert len(parse_procedure(text, "p.toml").attitudes) == MAX_ATTITUDES


def test_the_same_angles_twice_are_refused_naming_both_lines():
    text = BASE + ("[[attitudes]]\nalpha = 0\ntheta = 90\nphi = 0\n"
                   "[[attitudes]]\nalpha = 360\ntheta = 90\nphi = 0\n")
    msg = refused(text)
    assert msg.startswith(f"p.toml:{line_of(text, '[[attitudes]]', 2)}: attitudes[1]: ")
    assert f"line {line_of(text, '[[attitudes]]', 1)}" in msg and "same attitude" in msg


def test_a_reversal_partner_that_repeats_a_listed_attitude_is_refused():
    text = BASE + ("[[attitudes]]\nalpha = 180\ntheta = 45\nphi = 0\n"
                   "[[attitudes]]\nalpha = 0\ntheta = 45\nphi = 0\nreversal = [\"azimuth\"]\n")
    assert "same attitude" in refused(text)


def test_a_verify_attitude_equal_to_a_fit_attitude_is_not_held_out():
    # Before: accepted, so "held out" verification was not held out at all.
    text = BASE + ("[[attitudes]]\nalpha = 10\ntheta = 60\nphi = 30\n"
                   "[[attitudes]]\nkey = \"V1\"\nalpha = 10\ntheta = 60\nphi = 30\n"
                   "role = \"verify\"\n")
    msg = refused(text)
    assert msg.startswith(f"p.toml:{line_of(text, '[[attitudes]]', 2)}: attitudes[1]: ")
    assert "held out" in msg


def test_a_verify_attitude_the_same_as_a_fit_one_at_the_pole_is_refused_too():
    # At theta 0 only alpha + phi counts: (30, 0, 0) and (0, 0, 30) are one attitude.
    text = BASE + ("[[attitudes]]\nalpha = 30\ntheta = 0\nphi = 0\n"
                   "[[attitudes]]\nalpha = 0\ntheta = 0\nphi = 30\nrole = \"verify\"\n")
    assert "held out" in refused(text)


def test_every_builtin_still_loads():
    for name in builtin_names():
        assert load_procedure(name).attitudes


@pytest.mark.parametrize(("entry", "key"), [
    ("[settle]\ntimeout_s = 1e308", "settle.timeout_s"),
    ("[settle]\nwindow = 1000000000", "settle.window"),
    ("[settle]\nmag_spread_nt = 1e308", "settle.mag_spread_nt"),
    ("[settle]\nacc_spread_ms2 = 1e308", "settle.acc_spread_ms2"),
    ("[acquisition]\nseconds = 1e308", "acquisition.seconds"),
    ("[acquisition]\nreadings = 1000000000000", "acquisition.readings"),
])
def test_settle_and_acquisition_values_are_bounded(entry, key):
    # Before: accepted; a run would then wait or record for ever at its first attitude.
    section, line = entry.split("\n")
    text = BASE.replace("[acquisition]\nreadings = 20\n", "") + entry + "\n" + \
        "[[attitudes]]\nalpha = 0\ntheta = 90\nphi = 0\n"
    assert refused(text).startswith(f"p.toml:{line_of(text, line)}: {key}: ")
