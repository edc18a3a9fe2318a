"""SQLite locking as service/db.py sets it up: writers begin IMMEDIATE and queue; GET sessions never wait."""
from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
from sqlalchemy import text
from sqlalchemy.exc import OperationalError

from service.db import make_engine, make_sessionmaker, migrate
from service.settings import Settings


def test_readers_do_not_wait_for_a_writer_and_writers_queue(tmp_path):
    engine = make_engine(Settings(data_dir=tmp_path, sqlite_busy_timeout_ms=2000))
    migrate(engine)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
    writer, reader = make_sessionmaker(engine)(), make_sessionmaker(engine, read_only=True)()
    writer.execute(text("INSERT INTO tokens (token_sha256, role, label, created_at) "
                        "VALUES ('x', 'reader', '', '2026-01-01 00:00:00')"))
    t0 = time.monotonic()
    assert reader.execute(text("SELECT count(*) FROM tokens")).scalar() == 0  # the snapshot before the commit
    assert time.monotonic() - t0 < 1.0  # far below the 2 s a wait for the writer would take
    second = make_sessionmaker(engine)()
    t0 = time.monotonic()
    with pytest.raises(OperationalError, match="locked"):
        second.execute(text("SELECT 1"))  # begins IMMEDIATE: waits the busy timeout for the write lock
    assert time.monotonic() - t0 >= 1.9
    writer.commit()
    second.rollback()
    assert second.execute(text("SELECT count(*) FROM tokens")).scalar() == 1
    for s in (writer, reader, second):
        s.close()
    engine.dispose()


def _insert(s, label: str) -> None:
    s.execute(text("INSERT INTO tokens (token_sha256, role, label, created_at) "
                   "VALUES (:h, 'reader', :l, '2026-01-01 00:00:00')"), {"h": label, "l": label})


def test_every_way_out_of_a_write_transaction_lets_the_next_writer_in(tmp_path):
    """The process's writers queue on a lock before BEGIN IMMEDIATE (service.db): a commit, a rollback, a
    close without either, an exception and a connection thrown away each release it, so a writer in another
    thread gets in at once (behind a leaked lock it would wait out the 20 s busy timeout)."""
    engine = make_engine(Settings(data_dir=tmp_path, sqlite_busy_timeout_ms=20000))
    migrate(engine)
    sessions = make_sessionmaker(engine)

    def commit():
        with sessions() as s:
            _insert(s, "commit")
            s.commit()

    def rollback():
        with sessions() as s:
            _insert(s, "rollback")
            s.rollback()

    def close_only():
        s = sessions()
        _insert(s, "close")
        s.close()

    def exception():
        with pytest.raises(ZeroDivisionError), sessions() as s:
            _insert(s, "exception")
            1 / 0

    def invalidated():
        conn = engine.connect()
        t = conn.begin()
        _insert(conn, "invalidated")
        conn.invalidate()  # the DBAPI connection is thrown away mid-transaction
        t.rollback()
        conn.close()

    for k, way in enumerate((commit, rollback, close_only, exception, invalidated)):
        way()
        other = threading.Thread(target=lambda: (lambda s: (_insert(s, f"after {k}"), s.commit(), s.close()))(sessions()))
        other.start()
        other.join(timeout=10)
        assert not other.is_alive(), f"the writer after {way.__name__} is still waiting"
    with sessions() as s:
        labels = set(s.execute(text("SELECT label FROM tokens")).scalars())
    assert labels == {"commit"} | {f"after {k}" for k in range(5)}, labels
    engine.dispose()


def test_sixteen_threads_of_writers_lose_nothing(tmp_path):
    engine = make_engine(Settings(data_dir=tmp_path))
    migrate(engine)
    sessions = make_sessionmaker(engine)

    def writer(i):
        for j in range(20):
            with sessions() as s:
                _insert(s, f"{i}-{j}")
                s.commit()

    with ThreadPoolExecutor(max_workers=16) as pool:
        list(pool.map(writer, range(16)))
    with sessions() as s:
        assert s.execute(text("SELECT count(*) FROM tokens")).scalar() == 320
    engine.dispose()
