"""A throw-away PostgreSQL cluster for the tests (``postgres_cluster`` in conftest.py).

``start_cluster()`` finds ``initdb`` and ``pg_ctl`` through ``pg_config --bindir`` (or
Debian's ``/usr/lib/postgresql/N/bin``), makes a
cluster in a new temporary folder (owned by the ``postgres`` user when running as root:
initdb refuses root), and starts it listening on a Unix socket in that folder only (no TCP),
on a port number that is free; ``Cluster.stop()`` stops it and removes the folder.  Trust
authentication: nothing outside the folder can reach it.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path


class ClusterUnavailable(Exception):
    """PostgreSQL is not installed here or its cluster did not start (the reason)."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Cluster:
    """A running cluster: its folder (also the socket's), port and the user that runs it."""

    root: Path
    bindir: Path
    port: int
    run_as: tuple[int, int] | None

    def url(self, database: str, driver: str = "") -> str:
        """SQLAlchemy URL of ``database`` (``driver`` e.g. ``"+psycopg2"``; default psycopg)."""
        return f"postgresql{driver}://postgres@/{database}?host={self.root}&port={self.port}"

    def create_database(self, name: str) -> str:
        """Create database ``name`` (letters, digits and _); its URL."""
        import psycopg

        with psycopg.connect(host=str(self.root), port=self.port, user="postgres",
                             dbname="postgres", autocommit=True) as con:
            con.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def _run(self, *args: str, timeout: float = 120) -> None:
        _run(self.bindir, self.run_as, self.root, *args, timeout=timeout)

    def stop(self) -> None:
        """Stop the server (immediately: nothing here needs to survive) and remove its folder."""
        try:
            self._run("pg_ctl", "-D", str(self.root / "data"), "-m", "immediate", "-w", "stop")
        finally:
            shutil.rmtree(self.root, ignore_errors=True)


def _run(bindir: Path, run_as, cwd: Path, tool: str, *args: str, timeout: float = 120) -> None:
    kwargs = {} if run_as is None else {"user": run_as[0], "group": run_as[1],
                                        "extra_groups": []}
    try:
        done = subprocess.run([str(bindir / tool), *args], cwd=cwd, capture_output=True,
                              text=True, timeout=timeout, stdin=subprocess.DEVNULL, **kwargs)
    except (OSError, subprocess.SubprocessError) as exc:
        raise ClusterUnavailable(f"{tool}: {exc}") from None
    if done.returncode:
        tail = (done.stderr or done.stdout).strip().splitlines()[-3:]
        raise ClusterUnavailable(f"{tool} exited {done.returncode}: {' | '.join(tail)}")


def _bindir() -> Path:
    """``pg_config --bindir``, else the newest Debian server folder."""
    pg_config = shutil.which("pg_config")
    if pg_config is not None:
        out = subprocess.run([pg_config, "--bindir"], capture_output=True, text=True,
                             check=False).stdout.strip()
        if out and (Path(out) / "initdb").is_file():
            return Path(out)
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"),
                   key=lambda p: int(p.parent.parent.name) if p.parent.parent.name.isdigit()
                   else 0)
    if not found:
        raise ClusterUnavailable("no PostgreSQL server here: pg_config --bindir names no "
                                 "initdb and /usr/lib/postgresql/*/bin has none (install the "
                                 "postgresql package)")
    return found[-1].parent


def start_cluster() -> Cluster:
    """Start a cluster (see the module notes); ClusterUnavailable says why it could not."""
    bindir = _bindir()
    for tool in ("initdb", "pg_ctl"):
        if not (bindir / tool).is_file():
            raise ClusterUnavailable(f"{bindir / tool} not found (pg_config --bindir)")
    run_as = None
    root = Path(tempfile.mkdtemp(prefix="hwpg-", dir="/tmp"))  # short: sockets take 107 bytes
    if os.geteuid() == 0:
        import pwd

        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            shutil.rmtree(root)
            raise ClusterUnavailable("running as root and there is no 'postgres' user for "
                                     "initdb") from None
        run_as = (user.pw_uid, user.pw_gid)
        os.chown(root, *run_as)
    cluster = Cluster(root, bindir, _free_port(), run_as)
    try:
        cluster._run("initdb", "-D", str(root / "data"), "-U", "postgres", "-A", "trust",
                     "-E", "UTF8", "--locale=C", "--no-sync")
        options = (f"-k {root} -p {cluster.port} -c listen_addresses='' -c fsync=off "
                   "-c synchronous_commit=off -c full_page_writes=off")
        cluster._run("pg_ctl", "-D", str(root / "data"), "-l", str(root / "server.log"),
                     "-w", "-t", "60", "-o", options, "start")
    except ClusterUnavailable:
        shutil.rmtree(root, ignore_errors=True)
        raise
    return cluster
