"""The canonical serialisation of a session's raw data, and its SHA-256 (the raw digest).

A certificate records this digest; `magbench verify` recomputes it from the store, so the
text must never change for data already certified. It is built from typed rows (any
backend returns the same rows), never from a backend's column order:

    magbench-raw-v1
    session|uid|unit serial|probe model|probe serial|probe firmware|procedure sha|bench sha
    plan|idx|key|role|alpha|theta|phi                       (each planned attitude)
    plateau|idx|key|role|setpoint|band|slope|window|timeout (a thermal session's only)
    plan-plateau|plan idx|plateau idx                       (a thermal session's only)
    attempt|id|plan idx|started|alpha|theta|phi|first|last|n (every attempt, in id order)
    reading|id|attempt id|'phase'|host time|seq|t_ms|mx|my|mz|ax|ay|az|temp  (id order)
    reference|host time|seq|utc_ms|fx|fy|fz|temp   (a session with a reference's only;
                                                    its frames in arrival order)

Floats are written with repr() (the shortest text that round-trips the float64), integers
in decimal, an incomplete attempt's missing fields as ``None``, the phase as repr() of the
text (quoted). A session without plateaus has no plateau lines, one without reference
frames no reference lines: its text is what it always was. (The reference's status rows,
like events, are not raw data.) Text fields are escaped (`escape`) so no field can hold
a '|' or a line break: a key or serial cannot forge a field or a line.
"""

from __future__ import annotations

import hashlib
import json
import unicodedata
from collections.abc import Iterator

from procedures.store.rows import RawData

DIGEST_FORMAT = "magbench-raw-v1"
#: A plateau's soak rule, in its digest line's order.
SOAK_FIELDS = ("band_c", "max_slope_c_per_min", "window_s", "timeout_s")

# Characters a text field may not hold as-is: the field separator, the escape itself,
# and every control or line/paragraph separator character (str.splitlines breaks on some).
_SPECIAL = frozenset("|%")


def _needs_escape(c: str) -> bool:
    return c in _SPECIAL or unicodedata.category(c) in ("Cc", "Zl", "Zp")


def escape(text: str) -> str:
    """Percent-encode (UTF-8 bytes, upper-case hex) '%', '|' and control/line-break chars.

    Every other character is kept, so an ordinary identifier (letters, digits, '-', '_',
    '.', spaces) is unchanged; the encoding is reversible, so two texts never collide.
    """
    if not any(_needs_escape(c) for c in text):
        return text
    return "".join(
        "".join(f"%{b:02X}" for b in c.encode("utf-8")) if _needs_escape(c) else c
        for c in text
    )


def bench_sha256(bench: dict[str, object]) -> str:
    """The digest of a stored bench description (its JSON with sorted keys)."""
    return hashlib.sha256(json.dumps(bench, sort_keys=True).encode()).hexdigest()


def _num(v: float | int | None) -> str:
    return repr(v)


def canonical_lines(raw: RawData) -> Iterator[str]:
    """The canonical text of a session's raw data, one record per line (no newlines)."""
    s = raw.session
    yield DIGEST_FORMAT
    yield "|".join(["session", *map(escape, (
        s.uid, s.unit_serial, s.probe_model, s.probe_serial, s.probe_firmware,
        s.procedure_sha256, bench_sha256(s.bench)))])
    for p in raw.plan:
        yield "|".join(("plan", str(int(p.idx)), escape(p.key), escape(p.role),
                        _num(float(p.alpha_deg)), _num(float(p.theta_deg)),
                        _num(float(p.phi_deg))))
    for q in raw.plateaus:
        yield "|".join(("plateau", str(int(q.idx)), escape(q.key), escape(q.role),
                        _num(float(q.setpoint_c)),
                        *(_num(float(q.soak[k])) for k in SOAK_FIELDS)))
    if raw.plateaus:
        for p in raw.plan:
            yield "|".join(("plan-plateau", str(int(p.idx)), _num(p.plateau)))
    for a in raw.attempts:
        actual: tuple[float | None, ...] = (
            (None, None, None) if a.actual is None else tuple(float(x) for x in a.actual))
        yield "|".join(["attempt", _num(int(a.attempt_id)), _num(int(a.plan_idx)),
                        _num(float(a.started_at)), *map(_num, actual),
                        _num(a.first_reading_id), _num(a.last_reading_id),
                        _num(a.n_readings)])
    # The same text as `_num` on each field, with the few phases escaped once: a refit
    # of a lab's sessions spends much of its time here.
    phases: dict[str, str] = {}
    for r in raw.readings:
        x = r.reading
        phase = str(r.phase)
        quoted = phases.get(phase)
        if quoted is None:
            quoted = phases[phase] = escape(repr(phase))
        yield "|".join(["reading", repr(int(r.id)), repr(int(r.attempt_id)), quoted,
                        repr(float(x.host_time)), repr(int(x.seq)), repr(int(x.t_ms)),
                        *map(repr, map(float, x.mag)), *map(repr, map(float, x.acc)),
                        repr(float(x.temp_c))])
    for f in raw.reference:
        yield "|".join(["reference", _num(float(f.host_time)), _num(int(f.seq)),
                        _num(int(f.utc_ms)), *(_num(float(v)) for v in f.field_nt),
                        _num(float(f.temp_c))])


def raw_digest(raw: RawData) -> str:
    """SHA-256 (hex) of the canonical text, each line followed by a newline."""
    h = hashlib.sha256()
    for line in canonical_lines(raw):
        h.update(line.encode("utf-8"))
        h.update(b"\n")
    return h.hexdigest()
