"""Device profiles: hostile values and hostile files end in one ProfileError line."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.errors import ProfileError
from drivers.profiles import load_probe_profile, load_turntable_profile, reference_profile

LOADERS = {"probe-ascii": load_probe_profile, "turntable-tcp": load_turntable_profile}


def edited(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = reference_profile(name).read_text()
    assert old in text
    p = tmp_path / f"{name}.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize(("name", "old", "new", "field"), [
    ("probe-ascii", "timeout_s = 0.5", "timeout_s = inf", "timing.timeout_s"),
    ("probe-ascii", "silence_timeout_s = 0.5", "silence_timeout_s = nan",
     "timing.silence_timeout_s"),
    ("turntable-tcp", "max_speed_deg_s = ", "max_speed_deg_s = inf #",
     "axes.alpha.max_speed_deg_s"),
    ("turntable-tcp", "min_deg = 0.0", "min_deg = nan", "axes.alpha.min_deg"),
])
def test_a_non_finite_number_is_refused_with_its_field(tmp_path, name, old, new, field):
    # Before: inf passed "> 0" and nan passed every min/max comparison.
    with pytest.raises(ProfileError) as info:
        LOADERS[name](edited(tmp_path, name, old, new))
    assert info.value.field.endswith(field) and "\n" not in str(info.value)


def test_probe_fields_that_are_not_names_are_refused(tmp_path):
    # Before: sorted() of a mixed list raised TypeError.
    old = 'fields = ["mx", "my", "mz", "ax", "ay", "az", "temp_c"]'
    p = edited(tmp_path, "probe-ascii", old, 'fields = ["mx", 1, "mz", "ax", "ay", "az", 2.5]')
    with pytest.raises(ProfileError, match="framing.fields"):
        load_probe_profile(p)


def test_a_profile_that_is_not_utf8_is_one_line(tmp_path):
    # Before: UnicodeDecodeError (a traceback).
    p = tmp_path / "p.toml"
    p.write_bytes(b'[device]\nkind = "probe"\nname = "\xff\xfe"\n')
    with pytest.raises(ProfileError, match="not UTF-8 text"):
        load_probe_profile(p)


VALUES = st.one_of(
    st.integers(-(2**70), 2**70), st.floats(), st.text(max_size=5), st.booleans(),
    st.lists(st.integers(0, 3), max_size=3), st.just("[x]"),
)


@settings(max_examples=150, deadline=3000,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(sorted(LOADERS)), st.data())
def test_any_single_value_replaced_loads_or_is_one_profile_error(tmp_path, name, data):
    text = reference_profile(name).read_text()
    lines = text.splitlines()
    keyed = [i for i, line in enumerate(lines) if "=" in line and not line.startswith("#")]
    i = data.draw(st.sampled_from(keyed))
    key = lines[i].split("=", 1)[0]
    value = data.draw(VALUES)
    if isinstance(value, str) and value != "[x]":
        shown = '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    elif isinstance(value, bool):
        shown = str(value).lower()
    elif isinstance(value, float):
        shown = {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(value), repr(value))
    else:
        shown = str(value).replace("'", '"')
    lines[i] = f"{key}= {shown}"
    p = tmp_path / "p.toml"
    p.write_text("\n".join(lines) + "\n", encoding="utf-8", errors="surrogatepass")
    try:
        LOADERS[name](p)
    except ProfileError as exc:
        assert "\n" not in str(exc)
