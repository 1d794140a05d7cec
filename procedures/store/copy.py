"""Moving a bench onto the lab database: every session of one store copied into a
PostgreSQL store, idempotently, each copy checked by its raw-data digest.

A session is matched by its uid. Already in the destination with the same digest: left
alone (a second copy adds nothing). Already there with other data: a conflict. Every
session is checked before anything is written, so a conflict writes nothing at all;
then the missing sessions are copied in id order, all in one transaction, and each copy's
digest (which holds the reference magnetometer's frames, when a session has some) is
compared with the source's before the commit: any refusal on the way (a uid already
there, a digest that differs, the server gone) writes nothing. Attempts and readings take
new ids in the database and keep the ids they were recorded with, which the raw digest
holds (`PostgresStore.copy_sessions`), so a second bench's store, numbered from 1 like the
first's, copies into a database that holds the first's. The reference's status rows are
copied with its frames (they are not raw data: the digest does not hold them).

Certificates issued from an SQLite store live in the register file next to it; `magbench
db copy` brings that into the lab register (procedures.certify.import_register).
"""

from __future__ import annotations

from dataclasses import dataclass

from procedures.errors import StoreError
from procedures.store.interface import Store
from procedures.store.postgres import PostgresStore

#: how much of a uid a message shows
UID_SHOWN = 12


class CopyConflict(StoreError):
    """A session with the same uid and different data is in both stores."""


@dataclass(frozen=True)
class CopiedSession:
    """What happened to one session of the source."""

    uid: str
    source_id: int
    dest_id: int
    copied: bool  # False: it was already there with the same digest
    digest: str


@dataclass(frozen=True)
class CopyReport:
    """The outcome of `copy_store`: counts and one entry per source session, in id order."""

    copied: int
    already_there: int
    sessions_checked: int
    sessions: tuple[CopiedSession, ...] = ()


def copy_store(source: Store, dest: PostgresStore) -> CopyReport:
    """Copy every session of `source` missing from `dest` (see the module's docstring);
    raises CopyConflict, writing nothing, if any session is in both with other data."""
    there = dest.session_uids()
    missing: list[tuple[int, str]] = []
    known: dict[int, CopiedSession] = {}
    conflicts: list[str] = []
    for sid in source.session_ids():
        uid = source.session(sid).uid
        if uid not in there:
            missing.append((sid, uid))
            continue
        digest = source.raw_digest(sid)
        if dest.raw_digest(there[uid]) != digest:
            conflicts.append(uid)
        else:
            known[sid] = CopiedSession(uid, sid, there[uid], False, digest)
    if conflicts:
        more = f" (and {len(conflicts) - 1} more)" if len(conflicts) > 1 else ""
        raise CopyConflict(f"session {conflicts[0][:UID_SHOWN]}: in both stores with "
                           f"different data{more}; nothing was copied")
    digests = {sid: source.raw_digest(sid) for sid, _ in missing}
    new = dest.copy_sessions(source, [sid for sid, _ in missing])  # checks each digest
    for (sid, uid), dest_id in zip(missing, new, strict=True):
        known[sid] = CopiedSession(uid, sid, dest_id, True, digests[sid])
    done = tuple(known[sid] for sid in sorted(known))
    return CopyReport(copied=len(missing), already_there=len(done) - len(missing),
                      sessions_checked=len(done), sessions=done)
