"""A throwaway PostgreSQL cluster for the tests: Debian's server binaries, a temporary data
directory, 127.0.0.1 on a free port, password (SCRAM) authentication.

The server refuses to run as root, so as root the cluster belongs to the unprivileged
`postgres` user (the Debian package creates it) and every server command runs as that user.

    python -m tests.pg_cluster start DIR   # prints the superuser's URL
    python -m tests.pg_cluster stop DIR
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

USER = "magbench"
PASSWORD = "magbench-test"  # a throwaway cluster on loopback: the password guards nothing
_RUN_AS = "postgres"  # the server's unprivileged user when the tests run as root


class ClusterUnavailable(RuntimeError):
    """PostgreSQL's server binaries are missing or the cluster did not start."""


def bindir() -> Path:
    """The newest installed server's binaries (Debian: /usr/lib/postgresql/N/bin)."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"),
                   key=lambda p: int(Path(p).parent.parent.name))
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    if initdb:
        return Path(initdb).parent
    raise ClusterUnavailable("PostgreSQL server binaries not found (no initdb): "
                             "install Debian's postgresql (scripts/system-deps.sh)")


def _as_owner(cmd: list[str]) -> list[str]:
    return ["runuser", "-u", _RUN_AS, "--", *cmd] if os.geteuid() == 0 else cmd


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(_as_owner(cmd), capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        raise ClusterUnavailable(f"{' '.join(cmd[:2])} failed: "
                                 f"{(proc.stderr or proc.stdout).strip()[-500:]}")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def url(directory: str | Path, dbname: str = "postgres") -> str:
    """The superuser's URL of the cluster in `directory` (started by `start`)."""
    port = (Path(directory) / "port").read_text().strip()
    return f"postgresql://{USER}:{PASSWORD}@127.0.0.1:{port}/{dbname}"


def start(directory: str | Path, durable: bool = False) -> str:
    """Make and start a cluster in `directory` (created, must be empty); returns its URL.

    Not `durable` (tests): no fsync, commits not waited for on disk; `durable` (benchmarks):
    PostgreSQL's defaults, so a commit's time includes its WAL flush."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    data = d / "data"
    pwfile = d / "pwfile"
    pwfile.write_text(PASSWORD + "\n")
    if os.geteuid() == 0:
        shutil.chown(d, _RUN_AS)
        shutil.chown(pwfile, _RUN_AS)
        d.chmod(0o700)
        if subprocess.run(_as_owner(["test", "-r", str(pwfile)])).returncode != 0:
            raise ClusterUnavailable(f"{d}: the {_RUN_AS} user cannot reach this folder "
                                     "(a parent is private); give one directly under /tmp")
    b = bindir()
    _run([str(b / "initdb"), "-D", str(data), "-U", USER, f"--pwfile={pwfile}",
          "--auth=scram-sha-256", "-E", "UTF8", "--locale=C", "--no-sync"])
    port = _free_port()
    (d / "port").write_text(f"{port}\n")
    (d / "durable").write_text(f"{int(durable)}\n")
    _serve(d)
    return url(d)


def _serve(d: Path) -> None:
    """Start the server of the cluster made in `d`, on its port, with its durability."""
    port = (d / "port").read_text().strip()
    durable = (d / "durable").read_text().strip() == "1"
    # fsync off: a test cluster is thrown away; sockets in the temp dir, not /var/run.
    opts = (f"-c listen_addresses=127.0.0.1 -c port={port} -c unix_socket_directories={d} "
            "-c max_connections=100")
    if not durable:
        opts += " -c fsync=off -c synchronous_commit=off -c full_page_writes=off"
    _run([str(bindir() / "pg_ctl"), "-D", str(d / "data"), "-l", str(d / "server.log"),
          "-o", opts, "-w", "-t", "60", "start"])


def crash(directory: str | Path) -> None:
    """Stop the server as a power cut would (`pg_ctl stop -m immediate`: no checkpoint,
    every connection cut); `restart` brings it back through crash recovery."""
    _run([str(bindir() / "pg_ctl"), "-D", str(Path(directory) / "data"), "-m", "immediate",
          "-w", "stop"])


def restart(directory: str | Path) -> None:
    """Start again the stopped server of a cluster `start` made (same port and options)."""
    _serve(Path(directory))


def stop(directory: str | Path) -> None:
    """Stop the cluster in `directory` (fast shutdown); its files stay for `rm -rf`."""
    data = Path(directory) / "data"
    if (data / "postmaster.pid").exists():
        _run([str(bindir() / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop"])


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("start", "stop"):
        print("usage: python -m tests.pg_cluster start|stop DIR", file=sys.stderr)
        return 2
    try:
        if argv[0] == "start":
            print(start(argv[1]))
        else:
            stop(argv[1])
    except ClusterUnavailable as exc:
        print(f"pg_cluster: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
