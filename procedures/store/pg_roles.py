"""Database roles of a lab's PostgreSQL store: benches insert, viewers read, nobody else but
the owner of the tables changes the schema.

A bench role may SELECT (what a run, a resume and a refit read) and INSERT on every magbench
table, and take the next value of their identity sequences; it may never UPDATE, DELETE or
TRUNCATE: the server refuses those with "permission denied", before the append-only
triggers (which refuse them to everyone, the owner included) are reached. A viewer role may
only SELECT. The grants cover the tables of later migrations too (default privileges of the
role that runs them), so a bench keeps recording after the owner upgrades the schema.

A role that does not exist is made without a login (a group role): the lab gives each bench
or person a login of its own in it (`CREATE ROLE bench3 LOGIN PASSWORD '...' IN ROLE
magbench_bench`), so a password is never handled by magbench.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import psycopg
from psycopg import sql

from procedures.errors import ProceduresInputError, StoreError

# PostgreSQL identifiers magbench makes: lower case, as an unquoted name folds to (63 bytes).
_ROLE_NAME = re.compile(r"[a-z_][a-z0-9_]{0,62}")


@dataclass(frozen=True)
class RoleGrant:
    """What `grant_roles` did for one role."""

    role: str
    kind: str  # "bench" or "viewer"
    created: bool  # made now, without a login (a group role for the lab's logins)


def check_role_name(name: str, option: str) -> str:
    """`name` as a role name, or one line naming `option` (a user's mistake)."""
    if not _ROLE_NAME.fullmatch(name):
        raise ProceduresInputError(f"{option} {name!r}: a role name is 1 to 63 of a-z, 0-9 and _, "
                         "not starting with a digit")
    return name


def _role(db: psycopg.Connection[Any], name: str) -> tuple[bool, bool] | None:
    """(superuser, may log in) of an existing role, None if there is none."""
    row = db.execute("SELECT rolsuper, rolcanlogin FROM pg_roles WHERE rolname = %s",
                     (name,)).fetchone()
    return None if row is None else (bool(row[0]), bool(row[1]))


def _refuse_privileged(db: psycopg.Connection[Any], name: str, where: str) -> None:
    role = _role(db, name)
    if role is not None and role[0]:
        raise StoreError(f"{where}: role {name} is a superuser, which no privilege "
                         "restrains; give a role of its own")
    owner = db.execute("SELECT tableowner FROM pg_tables WHERE schemaname = current_schema() "
                       "AND tablename = 'sessions'").fetchone()
    if owner is not None and owner[0] == name:
        raise StoreError(f"{where}: role {name} owns the magbench tables; a bench or viewer "
                         "role must be another role")


def grant_roles(db: psycopg.Connection[Any], where: str, bench: str | None,
                viewer: str | None) -> list[RoleGrant]:
    """Make (if missing) and grant the bench and viewer roles, inside the caller's
    transaction: a refusal leaves no role made and nothing granted."""
    wanted = [(r, k) for r, k in ((bench, "bench"), (viewer, "viewer")) if r is not None]
    if bench is not None and bench == viewer:
        raise StoreError(f"{where}: the bench and viewer roles must differ ({bench})")
    (me,) = db.execute("SELECT current_user").fetchone() or ("",)
    (dbname,) = db.execute("SELECT current_database()").fetchone() or ("",)
    (schema,) = db.execute("SELECT current_schema()").fetchone() or ("public",)
    out: list[RoleGrant] = []
    for name, kind in wanted:
        if name == me:
            raise StoreError(f"{where}: role {name} is the one connected; grant to "
                             "another role")
        _refuse_privileged(db, name, where)
        r, s, d = sql.Identifier(name), sql.Identifier(schema), sql.Identifier(dbname)
        created = _role(db, name) is None
        if created:
            db.execute(sql.SQL("CREATE ROLE {} NOLOGIN").format(r))
        # Whatever the role held before: start from nothing on the tables, then grant.
        db.execute(sql.SQL("REVOKE ALL ON ALL TABLES IN SCHEMA {} FROM {}").format(s, r))
        db.execute(sql.SQL("REVOKE ALL ON ALL SEQUENCES IN SCHEMA {} FROM {}").format(s, r))
        db.execute(sql.SQL("GRANT CONNECT ON DATABASE {} TO {}").format(d, r))
        db.execute(sql.SQL("GRANT USAGE ON SCHEMA {} TO {}").format(s, r))
        tables = sql.SQL("SELECT, INSERT" if kind == "bench" else "SELECT")
        db.execute(sql.SQL("GRANT {} ON ALL TABLES IN SCHEMA {} TO {}").format(tables, s, r))
        db.execute(sql.SQL("ALTER DEFAULT PRIVILEGES IN SCHEMA {} GRANT {} ON TABLES "
                           "TO {}").format(s, tables, r))
        if kind == "bench":  # the identity columns' sequences (every INSERT draws its id there)
            db.execute(sql.SQL("GRANT USAGE ON ALL SEQUENCES IN SCHEMA {} TO {}")
                       .format(s, r))
            db.execute(sql.SQL("ALTER DEFAULT PRIVILEGES IN SCHEMA {} GRANT USAGE ON "
                               "SEQUENCES TO {}").format(s, r))
        out.append(RoleGrant(name, kind, created))
    return out


#: the tables a run inserts into (a bench role's grant covers them, a viewer's none)
RUN_TABLES = ("sessions", "plan", "plateaus", "plan_plateau", "session_files", "attempts",
              "readings", "attempt_done", "events", "fits", "reference_samples",
              "reference_status")


@dataclass(frozen=True)
class RunPrivileges:
    """The connected role and the run's tables (RUN_TABLES present) it may not INSERT into."""

    role: str
    missing_insert: tuple[str, ...]


def run_privileges(db: psycopg.Connection[Any]) -> RunPrivileges:
    """What the connected role may record, asked of the server (nothing written): a role's
    grants through its group roles count."""
    (me,) = db.execute("SELECT current_user").fetchone() or ("",)
    rows = db.execute(
        "SELECT t FROM unnest(%s::text[]) WITH ORDINALITY AS u(t, n) "
        "WHERE to_regclass(quote_ident(t)) IS NOT NULL "
        "AND NOT has_table_privilege(quote_ident(t), 'INSERT') ORDER BY n",
        (list(RUN_TABLES),)).fetchall()
    return RunPrivileges(str(me), tuple(str(r[0]) for r in rows))


@dataclass(frozen=True)
class CreatePrivilege:
    """The connected role and the schema the magbench tables would be made in (the first
    use of an empty database migrates it): whether the role may CREATE there."""

    role: str
    schema: str | None  # current_schema(): None when no schema of the search path exists
    may_create: bool


def create_privilege(db: psycopg.Connection[Any]) -> CreatePrivilege:
    """Whether the connected role may make the magbench tables, asked of the server (nothing
    created): CREATE on the current schema, through its group roles too."""
    row = db.execute("SELECT current_user, current_schema(), "
                     "COALESCE(has_schema_privilege(current_schema(), 'CREATE'), false)"
                     ).fetchone()
    assert row is not None
    return CreatePrivilege(str(row[0]), None if row[1] is None else str(row[1]), bool(row[2]))
