"""The canonical raw-data text certificates rely on: byte-identical to what magbench
wrote before it had its own module, independent of the store's column order, and
escaped so that no identifier can forge a field or a line."""

from __future__ import annotations

import hashlib
import json
import sqlite3
import urllib.parse
from collections.abc import Iterator
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from procedures.store import DIGEST_FORMAT, ReadingRow, SessionStore, Store
from procedures.store.digest import escape


def old_raw_lines(path: Path, session_id: int) -> Iterator[str]:
    """The canonical text as SessionStore.raw_lines wrote it up to schema 1 (copied from
    procedures/store.py at d764d5f, SQL and all): the reference existing certificates hold."""
    db = sqlite3.connect(path)
    s = db.execute("SELECT uid, unit_serial, probe_model, probe_serial, probe_firmware, "
                   "procedure_sha256, bench_json FROM sessions WHERE id=?",
                   (session_id,)).fetchone()
    bench_sha = hashlib.sha256(json.dumps(json.loads(s[6]), sort_keys=True).encode()).hexdigest()
    yield "magbench-raw-v1"
    yield "|".join(("session", *s[:6], bench_sha))
    for p in db.execute("SELECT idx, key, role, alpha_deg, theta_deg, phi_deg FROM plan "
                        "WHERE session_id=? ORDER BY idx", (session_id,)):
        yield "|".join(("plan", str(p[0]), p[1], p[2], repr(p[3]), repr(p[4]), repr(p[5])))
    for r in db.execute(
        "SELECT a.id, a.plan_idx, a.started_at, d.actual_alpha_deg, d.actual_theta_deg, "
        "d.actual_phi_deg, d.first_reading_id, d.last_reading_id, d.n_readings "
        "FROM attempts a LEFT JOIN attempt_done d ON d.attempt_id = a.id "
        "WHERE a.session_id=? ORDER BY a.id", (session_id,)):
        yield "|".join(["attempt", *(repr(v) for v in r)])
    for row in db.execute(
        "SELECT r.* FROM readings r JOIN attempts a ON a.id = r.attempt_id "
        "WHERE a.session_id=? ORDER BY r.id", (session_id,)).fetchall():
        yield "|".join(["reading", *(repr(v) for v in row)])
    db.close()


def reading(i: int) -> ReadingRow:
    return ReadingRow(1000.0 + i / 7, i, 10 * i, (21000.5 + i, -3.25e-3 * i - 1.0, 44000.0),
                      (0.1 * i, -9.80665, 1e-17 * i + 0.5), 23.0 + i / 3)


def record(store: Store, unit: str = "SN-1", model: str = "MB-3",
           key: str = "A1") -> int:
    """A session as the engine writes one: a complete attitude, an interrupted one, a
    second attempt, readings of every phase, an event and a fit (not raw data)."""
    sid = store.create_session(
        operator="t", unit_serial=unit, probe_model=model, probe_serial=unit,
        probe_firmware="1.0", bench_id="B", bench={"b": 1, "a": [1.5, 2]},
        procedure_name="p", procedure_text="[procedure]\nname='p'\n",
        plan=[(key, "fit", 0.0, 45.0, 0.0), ("V1", "verify", 135.0, 50.1, 1 / 3)])
    a1 = store.start_attempt(sid, 0)
    ids = store.add_readings(a1, [("move", reading(0)), ("settle", reading(1))])
    ids += store.add_readings(a1, [("acquire", reading(i)) for i in range(2, 6)])
    store.finish_attempt(a1, (0.001, 44.999, 0.5), {"spread": 0.1}, ids[2], ids[-1])
    a2 = store.start_attempt(sid, 1)  # killed mid-acquisition: no attempt_done row
    store.add_readings(a2, [("acquire", reading(9))])
    a3 = store.start_attempt(sid, 1)
    ids = store.add_readings(a3, [("acquire", reading(i)) for i in range(10, 13)])
    store.finish_attempt(a3, (135.0, 50.1, 1 / 3), {}, ids[0], ids[-1])
    store.add_event(sid, "start", {})
    store.add_fit(sid, {}, "{}", None, True, {})
    return sid


def test_canonical_text_is_byte_identical_to_the_schema_1_code(tmp_path):
    store = SessionStore(tmp_path / "s.sqlite")
    sid = record(store)
    new = list(store.raw_lines(sid))
    assert new == list(old_raw_lines(tmp_path / "s.sqlite", sid))
    ref = hashlib.sha256("".join(line + "\n" for line in new).encode()).hexdigest()
    assert store.raw_digest(sid) == ref


def test_golden_lines_from_the_rows_the_test_wrote(tmp_path):
    store = SessionStore(tmp_path / "s.sqlite")
    sid = record(store)
    db = sqlite3.connect(tmp_path / "s.sqlite")
    uid, sha = db.execute("SELECT uid, procedure_sha256 FROM sessions").fetchone()
    starts = [t for (t,) in db.execute("SELECT started_at FROM attempts ORDER BY id")]
    bench_sha = hashlib.sha256(b'{"a": [1.5, 2], "b": 1}').hexdigest()
    lines = list(store.raw_lines(sid))
    assert lines[:4] == [
        DIGEST_FORMAT,
        f"session|{uid}|SN-1|MB-3|SN-1|1.0|{sha}|{bench_sha}",
        "plan|0|A1|fit|0.0|45.0|0.0",
        "plan|1|V1|verify|135.0|50.1|0.3333333333333333",
    ]
    assert lines[4:7] == [
        f"attempt|1|0|{starts[0]!r}|0.001|44.999|0.5|3|6|4",
        f"attempt|2|1|{starts[1]!r}|None|None|None|None|None|None",
        f"attempt|3|1|{starts[2]!r}|135.0|50.1|0.3333333333333333|8|10|3",
    ]
    def reading_line(rid: int, att: int, phase: str, i: int) -> str:
        r = reading(i)  # the values as written, in the canonical order, each as repr()
        return "|".join(["reading", str(rid), str(att), repr(phase), repr(r.host_time),
                         str(r.seq), str(r.t_ms), *map(repr, r.mag), *map(repr, r.acc),
                         repr(r.temp_c)])

    assert lines[7] == "reading|1|1|'move'|1000.0|0|0|21000.5|-1.0|44000.0|0.0|-9.80665|0.5|23.0"
    assert lines[7:] == [reading_line(1, 1, "move", 0), reading_line(2, 1, "settle", 1),
                         *(reading_line(i + 1, 1, "acquire", i) for i in range(2, 6)),
                         reading_line(7, 2, "acquire", 9),
                         *(reading_line(i - 2, 3, "acquire", i) for i in range(10, 13))]
    assert len(lines) == 7 + 6 + 1 + 3


def test_digest_does_not_depend_on_the_column_order_of_the_file(tmp_path):
    """The same rows in a file whose readings table lists its columns in another order
    (as a rebuilt table or another backend might) give the same digest."""
    a = tmp_path / "a.sqlite"
    store = SessionStore(a)
    sid = record(store)
    expected = store.raw_digest(sid)
    store.close()
    b = tmp_path / "b.sqlite"
    db = sqlite3.connect(b)
    src = sqlite3.connect(a)
    for (sql,) in src.execute("SELECT sql FROM sqlite_master WHERE sql IS NOT NULL "
                              "AND name NOT LIKE 'readings%' ORDER BY rowid"):
        db.execute(sql)
    db.execute("CREATE TABLE readings (temp_c REAL NOT NULL, id INTEGER PRIMARY KEY, "
               "mx REAL, my REAL, mz REAL, ax REAL, ay REAL, az REAL, phase TEXT, "
               "attempt_id INTEGER, seq INTEGER, t_ms INTEGER, host_time REAL)")
    for (t,) in src.execute("SELECT name FROM sqlite_master WHERE type='table'"):
        cols = [c[1] for c in src.execute(f"PRAGMA table_info({t})")]
        rows = src.execute(f"SELECT {', '.join(cols)} FROM {t}").fetchall()
        db.executemany(f"INSERT INTO {t} ({', '.join(cols)}) VALUES "
                       f"({', '.join('?' * len(cols))})", rows)
    db.commit()
    db.close()
    assert SessionStore(b).raw_digest(sid) == expected


def test_a_separator_inside_an_identifier_cannot_forge_a_field(store):
    # Unescaped, unit "A|B" with model "C" and unit "A" with model "B|C" give one text.
    i1 = record(store, unit="A|B", model="C")
    i2 = record(store, unit="A", model="B|C")
    l1, l2 = list(store.raw_lines(i1)), list(store.raw_lines(i2))
    assert [x.split("|")[2:4] for x in (l1[1], l2[1])] == [["A%7CB", "C"], ["A", "B%7CC"]]
    assert all(len(x.split("|")) == 8 for x in (l1[1], l2[1]))


def test_a_newline_in_a_key_or_serial_cannot_forge_a_line(store):
    forged = "X\nplan|7|EVIL|fit|0.0|0.0|0.0"
    sid = record(store, unit=forged, key="K\r\nreading|1")
    lines = list(store.raw_lines(sid))
    text = "\n".join(lines)
    assert len(text.splitlines()) == len(lines) == 7 + 6 + 1 + 3
    assert not any(x.startswith("plan|7") for x in text.splitlines())
    assert [x.split("|")[0] for x in lines].count("plan") == 2
    assert lines[2].split("|")[2] == "K%0D%0Areading%7C1"


_ORDINARY = st.text(alphabet="ABCDEFGHIJKLMNOPQRSTUVWXYZabcxyz0123456789-_. /:+#", max_size=30)


@given(_ORDINARY)
def test_ordinary_identifiers_are_written_as_they_are(text):
    assert escape(text) == text


@given(st.text(max_size=40))
def test_escape_is_reversible_and_leaves_no_separator(text):
    out = escape(text)
    assert "|" not in out and len(out.splitlines()) <= 1 and "\n" not in out
    assert urllib.parse.unquote(out, errors="strict") == text
