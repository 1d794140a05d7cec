"""Refit many stored sessions on every core: `magbench reanalyze --all`.

The fits are computed in a pool of processes, each with its own connection to the store
(a file's readers or a database's sessions never cross a process); this process stores
the new revisions one after the other in session order, so the store ends the same as a
serial pass whatever the pool did first. A session with no fit attitudes verifies the
unit's latest stored calibration, which an earlier session of the same pass may have just
refitted: it is analysed here, at its turn, as the serial pass does.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from procedures.analysis import (
    FitReport,
    PendingFit,
    analyse,
    prepare_fit,
    store_fit,
    verifies_another_calibration,
)
from procedures.fit_summary import FitSummary
from procedures.store import Store
from procedures.store.select import open_store

_worker_store: Store | None = None  # each pool process's own connection
#: sessions a pool process takes at a time: few, so a Ctrl-C (which waits for the refits
#: under way) stops within a session or two per process, not a chunk of 32 (over a minute
#: on a loaded machine); a session's fit dwarfs the cost of handing one over
CHUNK = 2


def default_jobs() -> int:
    """Processes of a parallel reanalysis when none are asked for: one per core."""
    return os.cpu_count() or 1


def _open(db: str | Path) -> None:
    global _worker_store
    _worker_store = open_store(db, create=False)


def _prepare(sid: int, free: tuple[str, ...] | None, robust: str | None,
             field: str | None = None, field_block_s: float | None = None
             ) -> PendingFit | None:
    assert _worker_store is not None  # set by the pool's initializer
    if verifies_another_calibration(_worker_store, sid):
        return None  # analysed by the storing process at its turn
    return prepare_fit(_worker_store, sid, free, robust, reason="reanalyze", field=field,
                       field_block_s=field_block_s)


def _previous(store: Store, sid: int) -> FitReport | None:
    fits = store.fits(sid)
    if not fits:
        return None
    f = fits[-1]
    return FitReport(sid, f.revision, f.passed, FitSummary.from_dict(f.summary),
                     f.result_json, f.verification_json)


def reanalyze_many(store: Store, db: str | Path, session_ids: Sequence[int], jobs: int,
                   free: tuple[str, ...] | None = None, robust: str | None = None,
                   field: str | None = None, field_block_s: float | None = None
                   ) -> Iterator[tuple[FitReport, FitReport | None]]:
    """Refit each session (new revision, previous or None), in the order given, stored
    through `store` (the store `db` names); with `jobs` > 1 the fits are computed in that
    many processes. An error stops the pass at its session, the earlier ones stored.
    `field`, `field_block_s`: procedures.analysis.prepare_fit's field choice."""
    def serial(sid: int) -> FitReport:
        return analyse(store, sid, free=free, robust=robust, reason="reanalyze", field=field,
                       field_block_s=field_block_s)

    if jobs <= 1 or len(session_ids) <= 1:
        for sid in session_ids:
            prev = _previous(store, sid)
            yield serial(sid), prev
        return
    # spawn, not fork: a forked child would share (and at its exit close) this process's
    # database connection.
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_open,
                             initargs=(db,)) as pool:
        n = len(session_ids)
        pending = pool.map(_prepare, session_ids, [free] * n, [robust] * n, [field] * n,
                           [field_block_s] * n, chunksize=CHUNK)
        try:
            for sid, p in zip(session_ids, pending, strict=True):
                prev = _previous(store, sid)
                new = serial(sid) if p is None else store_fit(store, p)
                yield new, prev
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
