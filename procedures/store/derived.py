"""What a store derives from its records, the same on every backend: the next attitude to
record, a session's state and its one-line summary (read through the `Store` interface)."""

from __future__ import annotations

from procedures.store.interface import Store
from procedures.store.rows import AttemptDone, SessionSummary


def skipped(store: Store, session_id: int) -> set[int]:
    """Plan entries a stop rule skipped once its target was reached (procedures.adaptive):
    never to be run, so not missing."""
    from procedures.events import TargetReached

    return {int(i) for _, kind, _, data in store.events(session_id)
            if kind == TargetReached.kind for i in data.get("skipped", ())}


def ramp_state(store: Store, session_id: int) -> dict[int, str]:
    """Where the record leaves each ramp (procedures.procedure.RampSpec) a `ramp_start`
    event started: plateau index -> the stage its last `ramp_start`/`ramp_stage` event names
    ("up", "hold", "down": where a stopped run resumes), or "done" from its `ramp_done` on
    (procedures.engine). A plateau whose ramp never started is absent."""
    from procedures.events import RampDone, RampStage, RampStarted

    state: dict[int, str] = {}
    for _, kind, _, data in store.events(session_id):
        if kind not in (RampStarted.kind, RampStage.kind, RampDone.kind):
            continue
        plateau = int(data["plateau"])
        if state.get(plateau) == "done" or (kind != RampStarted.kind and plateau not in state):
            continue
        state[plateau] = "done" if kind == RampDone.kind else str(data["stage"])
    return state


def ramp_limit_before(store: Store, session_id: int, plateau: int) -> float | None:
    """The chamber's ramp limit before the session's ramp at `plateau` first wrote its own
    (the first `ramp_start` event's; a resumed ramp finds the controller holding the
    ramp's limit, not the lab's). None: never started, or not read then."""
    from procedures.events import RampStarted

    for _, kind, _, data in store.events(session_id):
        if kind == RampStarted.kind and int(data["plateau"]) == plateau:
            v = data.get("limit_before_c_per_min")
            return None if v is None else float(v)
    return None


def unfinished_ramps(store: Store, session_id: int) -> set[int]:
    """Plateaus whose ramp was started and is not done: their plan entries are visited
    again and again, so one recorded visit does not finish them; a `ramp_done` event does."""
    return {q for q, stage in ramp_state(store, session_id).items() if stage != "done"}


def ramp_plateaus(store: Store, session_id: int) -> set[int]:
    """Plateaus a ramp was run at (a `ramp_start` event; procedures.engine)."""
    return set(ramp_state(store, session_id))


def fit_attempts(store: Store, session_id: int) -> list[AttemptDone]:
    """The complete attempts whose acquisition readings the analysis uses, by plan index
    then attempt: each plan entry's first, and every visit of an entry at a ramp (the engine
    tours a ramp's attitudes again and again, each visit at another temperature)."""
    completed = store.completed(session_id)
    if len({d.plan_idx for d in completed}) == len(completed):  # no entry visited twice:
        return sorted(completed, key=lambda d: d.plan_idx)      # no ramp, no more reads
    ramps = ramp_plateaus(store, session_id)
    at_ramp = {p.idx for p in store.plan(session_id) if p.plateau in ramps} if ramps else set()
    seen: set[int] = set()
    out = []
    for d in completed:
        if d.plan_idx not in seen or d.plan_idx in at_ramp:
            out.append(d)
        seen.add(d.plan_idx)
    return sorted(out, key=lambda d: (d.plan_idx, d.attempt_id))


def next_plan_index(store: Store, session_id: int) -> int | None:
    """The first plan entry not fully recorded (nor skipped by a stop rule; an entry of a
    ramp still running is not fully recorded), or None."""
    done = store.done(session_id)
    ramping = unfinished_ramps(store, session_id)
    skip: set[int] | None = None
    for entry in store.plan(session_id):
        if entry.idx not in done or entry.plateau in ramping:
            skip = skipped(store, session_id) if skip is None else skip
            if entry.idx not in skip:
                return entry.idx
    return None


def status(store: Store, session_id: int) -> str:
    """A session's state, read from its events and records.

    `complete` (all attitudes recorded and fitted), `acquired` (all recorded, no fit),
    `running`/`interrupted` (a run segment with no stop record: still running, or
    killed), `aborted`, `failed` (stopped on a fault), `new`.
    """
    events = store.events(session_id)
    done = next_plan_index(store, session_id) is None
    if done and store.fits(session_id):
        return "complete"
    last_start = max((i for i, e in enumerate(events) if e[1] == "start"), default=None)
    if last_start is None:
        return "acquired" if done else "new"
    stops = [e for e in events[last_start:] if e[1] == "stop"]
    if not stops:
        return "interrupted"
    state = str(stops[-1][3].get("status", "stopped"))
    if done:
        return "acquired"
    return state


def summary(store: Store, session_id: int) -> SessionSummary:
    """A one-line view of a session for listings."""
    fits = store.fits(session_id)
    return SessionSummary(
        info=store.session(session_id),
        status=status(store, session_id),
        n_planned=len(store.plan(session_id)),
        n_done=len(store.done(session_id)),
        n_readings=store.count_readings(session_id),
        last_fit_revision=fits[-1].revision if fits else None,
        last_fit_passed=fits[-1].passed if fits else None,
    )
