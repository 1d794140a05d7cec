"""Writing a command's output file: never over what it reads, a store, a register or a
certificate, and atomically (a reader sees the old file or the new one, never half).

Every writer of a user-named file uses `write_atomic` (magbench fit's RESULT.json, export,
the certificate files, the GUI through procedures.certify). Files are compared by identity
(device and inode, so a symlink, a hard link or another spelling of the same path is
caught), and by resolved path for a file that does not exist yet.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from procedures.errors import ProceduresInputError

SQLITE_MAGIC = b"SQLite format 3\x00"
# SQLite keeps these next to a database while it is in use; writing one corrupts it.
SQLITE_SIDECARS = ("-wal", "-shm", "-journal")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_NEW_FILE_MODE = 0o666 & ~_umask()  # what open() would give a new file


class OutputRefused(ProceduresInputError):
    """An output path that would overwrite an input, a store, a register or a certificate."""


def store_files(db: str | Path) -> list[Path]:
    """A SQLite file and the journal files SQLite keeps beside it."""
    p = Path(db)
    return [p, *(p.with_name(p.name + s) for s in SQLITE_SIDECARS)]


def same_file(a: str | Path, b: str | Path) -> bool:
    """True when two paths name one file: same inode if both exist, else same real path."""
    ra, rb = os.path.realpath(a), os.path.realpath(b)
    if ra == rb:
        return True
    try:
        return os.path.samefile(ra, rb)
    except OSError:  # one of them does not exist (yet)
        return False


def _is_sqlite(path: str) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(len(SQLITE_MAGIC)) == SQLITE_MAGIC
    except OSError:
        return False


def _is_certificate(path: str) -> bool:
    # A certificate JSON names its schema first (reports.jsonfile writes it so).
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    if b'"$schema"' not in head:
        return False
    from reports.jsonfile import schema_ids  # only then: the schema files are the one source

    return any(i.encode("utf-8") in head for i in schema_ids())


def check_output(
    path: str | Path,
    protected: Iterable[tuple[str, str | Path]] = (),
    *,
    exclusive: bool = False,
) -> Path:
    """The real path to write `path` to, or OutputRefused (one line) when it would destroy
    something: one of the `protected` (what, path) pairs, a SQLite database, a certificate
    JSON, a folder, or (with `exclusive`) any existing file."""
    real = Path(os.path.realpath(path))  # through symlinks, also dangling ones
    for what, q in protected:
        if same_file(real, q):
            shown = f"{path}" if str(path) == str(q) else f"{path} (the same file as {q})"
            raise OutputRefused(f"{shown}: is {what}; refusing to write over it")
    if real.is_dir():
        raise OutputRefused(f"{path}: is a folder; expected a file name")
    if real.exists():
        if _is_sqlite(str(real)):
            raise OutputRefused(f"{path}: is a SQLite database (a session store or a "
                                "certificate register?); refusing to write over it")
        if _is_certificate(str(real)):
            raise OutputRefused(f"{path}: is a calibration certificate; refusing to write "
                                "over it")
        if exclusive:
            raise OutputRefused(f"{path}: already exists; refusing to write over it")
    return real


def write_atomic(
    path: str | Path,
    data: bytes | str,
    protected: Iterable[tuple[str, str | Path]] = (),
    *,
    exclusive: bool = False,
) -> Path:
    """Write `data` (str as UTF-8) to `path` through a temporary file in the same folder,
    fsync and rename; refused as `check_output` says. Returns the real path written."""
    real = check_output(path, protected, exclusive=exclusive)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    try:
        mode = real.stat().st_mode & 0o7777 if real.exists() else _NEW_FILE_MODE
        fd, tmp = tempfile.mkstemp(dir=real.parent, prefix=f".{real.name}.", suffix=".tmp")
    except OSError as exc:
        raise ProceduresInputError(f"{path}: cannot write ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode)
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        if exclusive:  # link() never replaces: a file that appeared meanwhile is kept
            os.link(tmp, real)
            os.unlink(tmp)
        else:
            os.replace(tmp, real)
    except FileExistsError:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise OutputRefused(f"{path}: already exists; refusing to write over it") from None
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise ProceduresInputError(f"{path}: cannot write ({exc.strerror or exc})") from None
    _fsync_dir(real.parent)
    return real


def _fsync_dir(folder: Path) -> None:
    # The rename is durable once the folder's entry is on disk (best effort: not every
    # file system lets a folder be opened for fsync).
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
