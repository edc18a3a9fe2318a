"""SQLite locking as service/db.py sets it up: writers begin IMMEDIATE and queue; GET sessions never wait."""
from __future__ import annotations

import time

import pytest
from sqlalchemy import text
from sqlalchemy.exc import OperationalError

from service.db import make_engine, make_sessionmaker, migrate
from service.settings import Settings


def test_readers_do_not_wait_for_a_writer_and_writers_queue(tmp_path):
    engine = make_engine(Settings(data_dir=tmp_path, sqlite_busy_timeout_ms=300))
    migrate(engine)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
    writer, reader = make_sessionmaker(engine)(), make_sessionmaker(engine, read_only=True)()
    writer.execute(text("INSERT INTO tokens (token_sha256, role, label, created_at) "
                        "VALUES ('x', 'reader', '', '2026-01-01 00:00:00')"))
    t0 = time.monotonic()
    assert reader.execute(text("SELECT count(*) FROM tokens")).scalar() == 0  # the snapshot before the commit
    assert time.monotonic() - t0 < 0.2
    second = make_sessionmaker(engine)()
    t0 = time.monotonic()
    with pytest.raises(OperationalError, match="locked"):
        second.execute(text("SELECT 1"))  # begins IMMEDIATE: waits the busy timeout for the write lock
    assert time.monotonic() - t0 >= 0.25
    writer.commit()
    second.rollback()
    assert second.execute(text("SELECT count(*) FROM tokens")).scalar() == 1
    for s in (writer, reader, second):
        s.close()
    engine.dispose()
