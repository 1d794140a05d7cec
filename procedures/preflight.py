"""Pre-flight: everything that can be checked before the table moves, checked before it
moves. `run` and `resume` refuse to start on a failed check (nothing moved, nothing
recorded); `magbench check` prints every check, and also talks to the devices without
moving anything.

Each check is a `Check`: what was checked, whether it passed, and what was found or what
to do about it, in one line a technician can act on.
"""

from __future__ import annotations

import contextlib
import math
import os
import sqlite3
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from calibration.limits import DIP_DEG, GRAVITY_MS2, TOTAL_FIELD_NT
from procedures.bench import Bench
from procedures.errors import ProceduresInputError, StoreError
from procedures.procedure import MAX_ATTITUDES, Plateau, Procedure
from procedures.store import Store
from procedures.store import select as store_select

if TYPE_CHECKING:
    from procedures.store.postgres import PostgresStore

# Two attitudes closer than this on every axis are the same attitude, degrees.
SAME_ATTITUDE_DEG = 1e-6
# A probe streams at the rate asked for when it is this close, relative.
RATE_TOLERANCE = 0.1


@dataclass(frozen=True)
class Check:
    """One pre-flight check: its name, the verdict, and what was found or what to do."""

    name: str
    ok: bool
    detail: str

    def line(self) -> str:
        """`ok    name: detail` or `FAIL  name: detail`."""
        return f"{'ok' if self.ok else 'FAIL':<4}  {self.name}: {self.detail}"


class PreflightFailed(ProceduresInputError):
    """A pre-flight check failed before anything moved or was recorded."""

    def __init__(self, failed: Sequence[Check]) -> None:
        self.failed = tuple(failed)
        text = "; ".join(f"{c.name}: {c.detail}" for c in self.failed)
        super().__init__(f"pre-flight: {text}; nothing was moved or recorded "
                         f"(magbench check lists every check)")


def require(checks: Iterable[Check]) -> None:
    """Raise PreflightFailed naming every failed check."""
    failed = [c for c in checks if not c.ok]
    if failed:
        raise PreflightFailed(failed)


# -- files: no device needed ----------------------------------------------------------------
def field_check(bench: Bench) -> Check:
    """The reference field can be fitted against: each value inside its physical range
    (calibration.limits, the ranges the bench file is checked against too)."""
    f = bench.field
    name = f"reference field ({f.source})"
    for rng, value in ((TOTAL_FIELD_NT, f.total_nt), (DIP_DEG, f.dip_deg),
                       (GRAVITY_MS2, f.gravity_ms2)):
        if not rng.contains(value):
            return Check(name, False, f"{value:g} {rng.unit}: expected {rng.expected()}; "
                         f"fix [field] in {bench.source}")
    return Check(name, True, f"total {f.total_nt:.1f} nT, dip {f.dip_deg:.3f} deg")


def size_check(plan: Sequence[tuple[str, float, float, float]]) -> Check:
    """The plan is not empty and not beyond what a procedure may hold (MAX_ATTITUDES)."""
    n = len(plan)
    if not 0 < n <= MAX_ATTITUDES:
        return Check("plan size", False, f"{n} attitudes; a plan holds 1..{MAX_ATTITUDES}"
                     " (use a coarser grid)")
    return Check("plan size", True, f"{n} attitudes")


def limits_check(plan: Sequence[tuple[str, float, float, float]], turntable_profile: Any
                 ) -> Check:
    """Every planned attitude within the turntable profile's axis limits."""
    axes = turntable_profile.axes
    where = getattr(turntable_profile, "path", "the turntable profile")
    limits = ", ".join(f"{ax.name} {ax.min_deg:g}..{ax.max_deg:g}" for ax in axes)
    bad = []
    for key, *angles in plan:
        for ax, value in zip(axes, angles, strict=True):
            if not (math.isfinite(value) and ax.min_deg <= value <= ax.max_deg):
                bad.append(f"{key} {ax.name}={value:g}")
    if bad:
        more = f" and {len(bad) - 3} more" if len(bad) > 3 else ""
        return Check("plan within the turntable's limits", False,
                     f"{', '.join(bad[:3])}{more} deg outside {limits} deg ({where}); "
                     f"use a procedure inside the table's limits or the right profile")
    return Check("plan within the turntable's limits", True, f"{limits} deg")


def duplicates_check(plan: Sequence[tuple[str, str, float, float, float]]) -> Check:
    """No attitude twice, and no held-out (verify) attitude equal to a fit attitude."""
    seen: list[tuple[str, str, tuple[float, float, float]]] = []
    problems = []
    for key, role, a, t, p in plan:
        here = (a, t, p)
        for k2, r2, there in seen:
            if all(abs(_wrap(x - y)) <= SAME_ATTITUDE_DEG for x, y in zip(here, there,
                                                                          strict=True)):
                what = ("a held-out attitude equal to a fit attitude (not held out)"
                        if "verify" in (role, r2) and role != r2 else "the same attitude")
                problems.append(f"{k2} and {key} are {what}")
                break
        seen.append((key, role, here))
    if problems:
        more = f" and {len(problems) - 2} more" if len(problems) > 2 else ""
        return Check("attitudes distinct", False, "; ".join(problems[:2]) + more
                     + "; remove the duplicates from the procedure")
    return Check("attitudes distinct", True, f"{len(plan)} distinct")


def _wrap(d: float) -> float:
    return (d + 180.0) % 360.0 - 180.0


def plateau_check(bench: Bench, plateaus: Sequence[Plateau],
                  chamber_profile: Any = None) -> Check:
    """Every plateau's setpoint (a ramp's from_c, to_c and down_to_c) inside the chamber's
    rated range (the bench file's and the chamber profile's) and the probe model's (the
    bench file's [probe] min_c, max_c); a ramp no faster than the chamber profile's."""
    name = "plateaus within the rated temperatures"
    if not bench.chamber:
        return Check(name, False, f"the procedure has {len(plateaus)} temperature plateaus "
                     f"but {bench.source} has no [chamber]; add one (profile, min_c, max_c)")
    probe = bench.probe_range()
    if probe is None:
        return Check(name, False, f"the probe model's rated range is not stated; add "
                     f"[probe] min_c, max_c to {bench.source}")
    ranges = [("the probe's rated range", probe, f"[probe] in {bench.source}")]
    if (rated := bench.chamber_range()) is not None:
        ranges.append(("the chamber's rated range", rated, f"[chamber] in {bench.source}"))
    if chamber_profile is not None:
        ranges.append(("the chamber profile's range",
                       (float(chamber_profile.min_c), float(chamber_profile.max_c)),
                       str(getattr(chamber_profile, "path", "the chamber profile"))))
    # a ramp's plateau is soaked at from_c; the chamber is also sent its to_c and down_to_c
    temps = [(p.key, t) for p in plateaus
             for t in (p.ramp.temperatures() if p.ramp is not None else (p.setpoint_c,))]
    for what, (lo, hi), where in ranges:
        bad = [(k, t) for k, t in temps if not lo <= t <= hi]
        if bad:
            shown = ", ".join(f"{k} {t:g}" for k, t in bad)
            return Check(name, False, f"{shown} deg C outside {what} {lo:g} to {hi:g} deg C "
                         f"({where}); use a procedure inside it or the right bench file")
    top = getattr(chamber_profile, "max_ramp_c_min", None)
    for p in plateaus:
        if p.ramp is not None and top is not None and p.ramp.rate_c_per_min > top:
            return Check(name, False, f"the ramp's {p.ramp.rate_c_per_min:g} deg C/min is "
                         f"faster than the chamber profile's {float(top):g} deg C/min "
                         f"({getattr(chamber_profile, 'path', 'the chamber profile')}); "
                         "slow the ramp or use the right profile")
    lo = max(r[1][0] for r in ranges)
    hi = min(r[1][1] for r in ranges)
    return Check(name, True, f"{len(plateaus)} plateaus inside {lo:g} to {hi:g} deg C")


def store_check(path: str | Path | Store) -> Check:
    """The session store can be written (or created): a write transaction, rolled back; on
    PostgreSQL, the role may insert into every table a run writes. `path` is where the
    store is, or the open store a run is about to record to."""
    name = "session store writable"
    if not isinstance(path, str | Path):   # an open store: a file's path, or a database
        if store_select.is_url(path.identity):
            from procedures.store.postgres import PostgresStore

            if isinstance(path, PostgresStore):
                return _privileges_check(name, path)
        return store_check(getattr(path, "path", path.identity))
    if store_select.is_url(path):
        return _database_check(name, str(path))
    p = Path(path)
    if p.exists():
        if not p.is_file():
            return Check(name, False, f"{p} is not a file; give --db a store file")
        try:
            con = sqlite3.connect(f"file:{p}?mode=rw", uri=True, timeout=1.0)
            try:
                con.execute("BEGIN IMMEDIATE")
                con.execute("ROLLBACK")
            finally:
                con.close()
        except sqlite3.OperationalError as exc:
            return Check(name, False, f"{p}: {exc}; free it or give another --db")
        except sqlite3.DatabaseError as exc:
            return Check(name, False, f"{p}: not a session store ({exc})")
        return Check(name, True, str(p))
    folder = p.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        return Check(name, False, f"{p}: cannot create it in {folder}; give another --db")
    return Check(name, True, f"{p} (created on the first run)")


def _database_check(name: str, url: str) -> Check:
    """A PostgreSQL store: reachable and of our schema (or empty), nothing written."""
    from procedures.store.postgres import PostgresStore

    try:
        store = PostgresStore(url, create=False)   # refuses a newer schema
    except StoreError as exc:
        if "is an empty database" in str(exc):  # a new lab database: run creates the schema
            return _create_check(name, url)
        return Check(name, False, str(exc))
    with store:
        return _privileges_check(name, store)


def _create_check(name: str, url: str) -> Check:
    """An empty PostgreSQL database: the role may make the magbench tables there, as the
    first run will (asked of the server: nothing is created)."""
    from procedures.store.postgres import create_privilege, shown_url

    try:
        got = create_privilege(url)
    except StoreError as exc:
        return Check(name, False, str(exc))
    if not got.may_create:
        where = (f"schema {got.schema}" if got.schema is not None
                 else "any schema (none of its search_path exists)")
        return Check(name, False, f"{shown_url(url)}: role {got.role} may not CREATE in "
                     f"{where} of this empty database, where the first run makes the magbench "
                     "tables; the database's owner must make them (run `magbench db roles` or "
                     "any magbench command as the owner)")
    return Check(name, True, f"{shown_url(url)} (schema created on the first run)")


def _privileges_check(name: str, store: PostgresStore) -> Check:
    """An open PostgreSQL store (`PostgresStore`): the role may insert into every table a
    run writes (asked of the server: nothing is written)."""
    try:
        got = store.run_privileges()
    except StoreError as exc:
        return Check(name, False, str(exc))
    if got.missing_insert:
        return Check(name, False, f"{store.url}: role {got.role} may not INSERT into "
                     f"{', '.join(got.missing_insert)} (a viewer role?); record with a bench "
                     "role (the owner grants one: magbench db roles --bench-role NAME)")
    return Check(name, True, f"{store.url} (role {got.role})")


def plan_of(procedure: Procedure) -> list[tuple[str, str, float, float, float]]:
    """A procedure's attitudes as plan rows (key, role, alpha, theta, phi); with plateaus
    each attitude once (every plateau runs the same attitudes or a subset of them)."""
    return [(a.key, a.role, *a.angles) for a in procedure.attitudes]


def plan_checks(plan: Sequence[tuple[str, str, float, float, float]], turntable_profile: Any
                ) -> list[Check]:
    """Size, limits and duplicates of a plan (a procedure's, or a stored session's rest)."""
    keyed = [(k, a, t, p) for k, _r, a, t, p in plan]
    size = size_check(keyed)
    if not size.ok:  # too big to look at pairwise
        return [size]
    return [size, limits_check(keyed, turntable_profile), duplicates_check(plan)]


def before_moving(bench: Bench, plan: Sequence[tuple[str, str, float, float, float]],
                  turntable_profile: Any, store_path: str | Path | Store | None,
                  plateaus: Sequence[Plateau] = (), chamber_profile: Any = None
                  ) -> list[Check]:
    """Every check that needs no device: the field, the plan, the plateaus, the store."""
    checks = [field_check(bench), *plan_checks(plan, turntable_profile)]
    if plateaus:
        checks.append(plateau_check(bench, plateaus, chamber_profile))
    if store_path is not None:
        checks.append(store_check(store_path))
    return checks


# -- devices: talked to, nothing moved -----------------------------------------------------
def turntable_checks(profile: Any) -> Iterator[Check]:
    """The turntable answers, is homed or not, has no latched fault, its heartbeat counts.

    Only reads: the link is opened without writing the speed, no command is sent.
    """
    from drivers.errors import DriverError
    from drivers.turntable import Turntable

    where = (f"Modbus TCP {profile.host}:{profile.port}" if profile.transport == "tcp"
             else f"Modbus RTU {profile.serial_port}") + f" device id {profile.device_id}"
    table = Turntable(profile)
    try:
        table.connect(configure=False)
    except DriverError as exc:
        yield Check("turntable answers", False, f"{exc}; check its power, cable and the "
                    f"[turntable] address in the bench file ({where})")
        return
    try:
        yield Check("turntable answers", True, where)
        st = table.status()
        att = st.attitude
        at = (f"at alpha={att.alpha_deg:.3f} theta={att.theta_deg:.3f} "
              f"phi={att.phi_deg:.3f} deg")
        if st.estop:
            yield Check("turntable state", False, f"emergency stop pressed {at}; release "
                        f"it (run then clears the fault)")
        elif st.fault:
            yield Check("turntable state", True, f"latched fault code {st.fault_code} {at}; "
                        f"run clears it before homing")
        elif st.moving:
            yield Check("turntable state", False, f"moving {at}; wait until it is at rest "
                        f"(another program is driving it?)")
        else:
            homed = "homed" if st.homed else "not homed (run homes it first)"
            yield Check("turntable state", True, f"{homed}, at rest {at}")
        try:
            table.check_heartbeat()
            yield Check("turntable heartbeat", True, "counting")
        except DriverError as exc:
            yield Check("turntable heartbeat", False, f"{exc}; restart the controller")
    except DriverError as exc:
        yield Check("turntable status", False, str(exc))
    finally:
        table.close()


def probe_checks(profile: Any, port: str | None, rate_hz: float | None,
                 unit: str | None) -> Iterator[Check]:
    """The probe answers with its identity (the expected serial, if given) and streams at
    the procedure's rate (one second of frames, then the stream is stopped)."""
    from drivers.errors import DriverError
    from drivers.probe import Probe

    probe = Probe(profile, port)
    try:
        probe.open()
    except DriverError as exc:
        yield Check("probe line", False, f"{exc}; check the cable and [probe] port")
        return
    try:
        try:
            ident = probe.identify()
        except DriverError as exc:
            yield Check("probe identity", False, f"{exc}; check its power, baud rate and "
                        f"profile ({profile.framing}, {profile.baud} baud)")
            return
        who = f"{ident.model} serial {ident.serial!r} firmware {ident.firmware}"
        if unit is not None and ident.serial != unit:
            yield Check("probe identity", False, f"{who}, not --unit {unit!r}; put the "
                        f"right probe on the bench")
        else:
            yield Check("probe identity", True, who)
        if rate_hz is None:
            return
        yield _rate_check(probe, int(round(rate_hz)))
    finally:
        probe.close()


def _rate_check(probe: Any, hz: int) -> Check:
    from drivers.errors import DriverError

    name = f"probe streams at {hz} Hz"
    try:
        probe.set_rate(hz)
        probe.start()
        try:
            got = probe.collect(duration=1.0)
        finally:
            probe.stop()
    except DriverError as exc:
        return Check(name, False, str(exc))
    if len(got) < 2 or got[-1].t_ms <= got[0].t_ms:
        return Check(name, False, f"{len(got)} frames in 1 s; check the profile's framing "
                     f"and baud rate")
    measured = (len(got) - 1) / ((got[-1].t_ms - got[0].t_ms) / 1000.0)
    lost = probe.stats.lost_frames
    bad = probe.stats.checksum_errors
    detail = f"{measured:.1f} Hz received, {lost} lost, {bad} corrupted frames"
    if abs(measured - hz) > RATE_TOLERANCE * hz or lost or bad:
        return Check(name, False, detail + "; the line may be too slow for this rate "
                     "(raise the baud rate or lower the procedure's rate_hz)")
    return Check(name, True, detail)


#: frames the reference sends before the run for its field to be checked
REFERENCE_FRAMES = 5


def reference_checks(reference: Any, setup: Any, bench: Bench) -> tuple[list[Check], Any]:
    """The reference magnetometer (an open drivers.refmag.Refmag) answers with its identity,
    streams at its profile's rate, and the total field of its first frames agrees with the
    bench's stated total within [reference] field_limit_nt; the checks and its identity
    (None if it did not answer). The stream is stopped again: nothing is recorded."""
    from drivers.errors import DriverError
    from procedures.reference_recorder import field_disagreement, total_field_nt

    port = getattr(reference, "port", "its port")
    try:
        ident = reference.identify()
    except DriverError as exc:
        return [Check("reference magnetometer answers", False,
                      f"{exc}; check its power, its cable and [reference] port in "
                      f"{bench.source}")], None
    who = f"{ident.model} serial {ident.serial!r} firmware {ident.firmware} on {port}"
    checks = [Check("reference magnetometer answers", True, who)]
    name = "reference field agrees with the bench's"
    try:
        reference.set_rate(int(reference.rate_hz))
        reference.start()
        try:
            got = reference.collect(n=REFERENCE_FRAMES)
        finally:
            reference.stop()
            _discard(reference.samples)  # frames after the last one taken: not the run's
    except DriverError as exc:
        return [*checks, Check(name, False, f"{exc}; check the reference's cable and "
                               f"profile ({setup.profile})")], ident
    total = total_field_nt(got)
    msg = field_disagreement(total, bench.field.total_nt, setup.field_limit_nt, len(got),
                             f"[field] in {bench.source}")
    if msg is not None:
        return [*checks, Check(name, False, msg)], ident
    return [*checks, Check(name, True, f"total {total:.0f} nT, the bench's "
                           f"{bench.field.total_nt:.0f} nT (limit {setup.field_limit_nt:g} nT)")
            ], ident


def reference_device_checks(profile: Any, setup: Any, bench: Bench) -> Iterator[Check]:
    """`magbench check` of a bench's [reference]: open the reference magnetometer's line
    (`profile`, a drivers RefmagProfile), then `reference_checks`, then close it. An
    optional reference that fails is still a FAIL line, saying a run would go on without it."""
    from drivers.errors import DriverError
    from drivers.refmag import Refmag

    def told(c: Check) -> Check:
        if c.ok or not setup.optional:
            return c
        return Check(c.name, False, f"{c.detail} (the reference is optional: a run goes on "
                     "without it)")

    ref = Refmag(profile)
    try:
        ref.open()
    except DriverError as exc:
        yield told(Check("reference magnetometer line", False,
                         f"{exc}; check the cable and [reference] port in {bench.source}"))
        return
    try:
        checks, _ident = reference_checks(ref, setup, bench)
    finally:
        ref.close()
    yield from map(told, checks)


def _discard(samples: Any) -> None:
    """Empty a driver's sample queue."""
    import queue

    with contextlib.suppress(queue.Empty):
        while True:
            samples.get_nowait()
