"""A throwaway PostgreSQL server for the tests: a cluster in a temporary folder, on loopback, stopped after.

Debian's package (``postgresql``, which ``.ci/run`` installs where it is missing) provides ``initdb`` and
``pg_ctl``; as root they run as the ``postgres`` user the package creates (PostgreSQL refuses to run as
root).  The cluster trusts local connections of its one role ``ebm`` on 127.0.0.1 only, and trades
durability for speed (``fsync=off``): it holds test data and is deleted afterwards.

``EBM_TEST_POSTGRES_URL`` (a SQLAlchemy URL of a server the tests may create and drop databases on)
makes the tests use that server instead of starting one.
"""
from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
import uuid
from pathlib import Path

from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

__all__ = ["binaries", "PostgresServer", "create_database", "drop_database"]


def binaries() -> Path | None:
    """The folder of ``initdb`` and ``pg_ctl``: on PATH, else Debian's newest ``/usr/lib/postgresql/*/bin``."""
    found = shutil.which("pg_ctl")
    if found and shutil.which("initdb"):
        return Path(os.path.realpath(found)).parent
    for folder in sorted(glob.glob("/usr/lib/postgresql/*/bin"), key=lambda p: int(p.split("/")[-2]), reverse=True):
        if Path(folder, "initdb").exists() and Path(folder, "pg_ctl").exists():
            return Path(folder)
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PostgresServer:
    """``with PostgresServer() as url:`` a running server; ``url`` reaches its ``postgres`` database."""

    def __init__(self):
        self.bin = binaries()
        if self.bin is None:
            raise RuntimeError("no PostgreSQL server binaries (initdb, pg_ctl): install Debian's postgresql")
        self.root = Path(tempfile.mkdtemp(prefix="ebm-pg-"))
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        self.port = _free_port()
        self.as_user: list[str] = []
        if os.geteuid() == 0:  # PostgreSQL refuses to run as root: run it as the package's user
            shutil.chown(self.root, "postgres", "postgres")
            self.as_user = ["runuser", "-u", "postgres", "--"]

    def _run(self, *args: str) -> None:
        out = subprocess.run(self.as_user + [str(self.bin / args[0]), *args[1:]], capture_output=True, text=True)
        if out.returncode != 0:
            log = self.log.read_text() if self.log.exists() else ""
            raise RuntimeError(f"{' '.join(args[:2])} failed ({out.returncode}): {out.stderr.strip()}\n{log}")

    def start(self) -> str:
        self._run("initdb", "-D", str(self.data), "-U", "ebm", "-A", "trust", "-E", "UTF8", "--locale=C", "--no-sync")
        options = (f"-p {self.port} -c listen_addresses=127.0.0.1 -k {self.root} -c fsync=off "
                   "-c synchronous_commit=off -c full_page_writes=off -c max_connections=200")
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-o", options, "-w", "-t", "60", "start")
        return f"postgresql+psycopg://ebm@127.0.0.1:{self.port}/postgres"

    def stop(self) -> None:
        try:
            if (self.data / "postmaster.pid").exists():
                self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop")
        finally:
            shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> str:
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc) -> None:
        self.stop()


def _outside_a_transaction(server_url: str, statement: str) -> None:
    """Run ``statement`` (CREATE or DROP DATABASE, which no transaction may hold) on the server."""
    engine = create_engine(server_url, isolation_level="AUTOCOMMIT")
    try:
        with engine.connect() as conn:
            conn.execute(text(statement))
    finally:
        engine.dispose()


def create_database(server_url: str) -> str:
    """A new empty database on the server; returns its URL."""
    name = f"ebm_test_{uuid.uuid4().hex[:12]}"
    _outside_a_transaction(server_url, f'CREATE DATABASE "{name}"')
    return make_url(server_url).set(database=name).render_as_string(hide_password=False)


def drop_database(server_url: str, url: str) -> None:
    """Drop the database of ``url`` (made by :func:`create_database`), its connections closed by force."""
    _outside_a_transaction(server_url, f'DROP DATABASE IF EXISTS "{make_url(url).database}" WITH (FORCE)')
