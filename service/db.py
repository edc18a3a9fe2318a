"""Engine and sessions built from :class:`~service.settings.Settings`, and the schema brought to Alembic's head.

SQLite gets WAL journaling, a busy timeout (writers wait for each other
instead of failing) and foreign keys on every connection.  A session that may
write begins its transaction ``IMMEDIATE``, taking the write lock at once, so
a read-then-write transaction can never fail half way with ``SQLITE_BUSY``
(the lock cannot be upgraded under WAL once another writer has committed);
every such transaction is short (no computation runs inside one).  Within one
process the writers first queue on a lock of their own, which lets the next
one in the moment a transaction ends (SQLite's busy handler polls in sleeps of
up to 100 ms; other processes still meet there).  Sessions
from ``make_sessionmaker(engine, read_only=True)`` (the API's GET requests)
begin a plain deferred transaction and, under WAL, never wait for a writer.
"""
from __future__ import annotations

import sqlite3
import threading
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.engine import Engine
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from .settings import Settings

__all__ = ["make_engine", "make_sessionmaker", "migrate", "alembic_config", "database_label", "SchemaError",
           "database_busy", "error_line"]

MIGRATIONS = Path(__file__).resolve().parent.parent / "migrations"
READ_ONLY = "ebm_read_only"
_HOLDS_WRITE_LOCK = "ebm_holds_write_lock"


class SchemaError(RuntimeError):
    """The database's schema cannot be used by this version of the service."""


def database_busy(exc: BaseException) -> bool:
    """Whether ``exc`` is a database error that passes, not a bug: SQLite's lock held past the busy timeout
    (``SQLITE_BUSY``/``SQLITE_LOCKED``; not its other OperationalErrors, such as "no such column"), or any
    PostgreSQL OperationalError (the server unreachable, a lock or statement timeout)."""
    if not isinstance(exc, OperationalError):
        return False
    if isinstance(exc.orig, sqlite3.Error):
        name = getattr(exc.orig, "sqlite_errorname", "")
        return name.startswith(("SQLITE_BUSY", "SQLITE_LOCKED")) or "database is locked" in str(exc.orig)
    return True


def error_line(exc: BaseException) -> str:
    """The first line of a database error: the driver's own message, without SQLAlchemy's statement and
    background link."""
    text = str(getattr(exc, "orig", None) or exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def database_label(settings: Settings) -> str:
    """The database URL with its password masked, for messages and logs."""
    return make_url(settings.database_url).render_as_string(hide_password=True)


def make_engine(settings: Settings) -> Engine:
    """The engine of ``settings.database_url`` (SQLite: the data folder is created, pragmas set per connection)."""
    if settings.is_sqlite:
        path = settings.database_url.split("///", 1)[-1]
        if path and path != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(settings.database_url, connect_args={"check_same_thread": False,
                                                                    "timeout": settings.sqlite_busy_timeout_ms / 1000})
        busy = settings.sqlite_busy_timeout_ms

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn, _record):
            # let SQLAlchemy, not the sqlite3 module, open transactions: BEGIN IMMEDIATE below takes the
            # write lock at the start, so two writers queue on the busy timeout instead of deadlocking
            dbapi_conn.isolation_level = None
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute(f"PRAGMA busy_timeout={int(busy)}")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.close()

        # this process's writers queue on a lock of their own before BEGIN IMMEDIATE: a waiter is woken the
        # moment the writer before it is done, where SQLite's busy handler polls in sleeps of up to 100 ms
        # (the tail of concurrent uploads).  Other processes still meet at SQLite's lock; a wait here is
        # bounded by the busy timeout, after which BEGIN IMMEDIATE waits as it would without the lock.
        writers = threading.Lock()

        def _release(info) -> None:
            if info.pop(_HOLDS_WRITE_LOCK, False):
                writers.release()

        @event.listens_for(engine, "begin")
        def _begin(conn):
            if conn.get_execution_options().get(READ_ONLY):
                conn.exec_driver_sql("BEGIN")
                return
            if writers.acquire(timeout=busy / 1000 if busy > 0 else -1):
                conn.info[_HOLDS_WRITE_LOCK] = True
            try:
                conn.exec_driver_sql("BEGIN IMMEDIATE")
            except BaseException:
                _release(conn.info)
                raise

        @event.listens_for(engine, "commit")
        @event.listens_for(engine, "rollback")
        def _end(conn):
            if not conn.invalidated:  # an invalidated one released at its invalidation (and has no info now)
                _release(conn.info)

        @event.listens_for(engine, "checkin")
        def _checkin(dbapi_conn, record):  # a transaction that ended without commit or rollback events
            _release(record.info)

        @event.listens_for(engine, "invalidate")
        def _invalidate(dbapi_conn, record, exc):  # the connection thrown away (its info with it)
            _release(record.info)

        return engine
    return create_engine(settings.database_url, pool_pre_ping=True)


def make_sessionmaker(engine: Engine, read_only: bool = False) -> sessionmaker[Session]:
    """Sessions on ``engine``; ``read_only`` ones do not take SQLite's write lock when they begin."""
    return sessionmaker(engine.execution_options(**{READ_ONLY: True}) if read_only else engine,
                        expire_on_commit=False)


def alembic_config(engine: Engine | None = None) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    if engine is not None:
        cfg.set_main_option("sqlalchemy.url", engine.url.render_as_string(hide_password=False).replace("%", "%%"))
    return cfg


def migrate(engine: Engine) -> str:
    """Bring the database to the head revision; returns it.

    Raises
    ------
    SchemaError
        The database carries a revision this version does not know (written by a newer ebm).
    """
    cfg = alembic_config(engine)
    script = ScriptDirectory.from_config(cfg)
    head = script.get_current_head()
    with engine.connect() as conn:
        current = MigrationContext.configure(conn).get_current_revision()
    if current is not None:
        try:
            script.get_revision(current)
        except Exception:  # alembic raises a CommandError subclass for an unknown revision
            raise SchemaError(
                f"the database {engine.url.render_as_string(hide_password=True)} is at schema revision {current!r}, "
                f"which this ebm does not know (its newest is {head!r}): it was written by a newer ebm; "
                f"upgrade ebm or point EBM_DATABASE_URL at another database"
            ) from None
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "head")
    return head
