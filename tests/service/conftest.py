"""Service fixtures: a temporary SQLite file per test, the app without its embedded worker, tokens per role."""
from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.auth import create_token
from service.db import make_engine, make_sessionmaker, migrate
from service.models import Role
from service.settings import Settings
from service.worker import Worker


@pytest.fixture
def settings(tmp_path):
    return Settings(data_dir=tmp_path / "data", lease_seconds=5.0, max_attempts=3, poll_seconds=0.05,
                    max_upload_bytes=8 * 1024 * 1024)


@pytest.fixture
def sessions(settings):
    engine = make_engine(settings)
    migrate(engine)
    yield make_sessionmaker(engine)
    engine.dispose()


@pytest.fixture
def tokens(sessions):
    with sessions() as s:
        return {r.value: create_token(s, r, f"test {r.value}") for r in Role}


@pytest.fixture
def client(settings, sessions):
    with TestClient(create_app(settings, embedded_worker=False), raise_server_exceptions=False) as c:
        yield c


@pytest.fixture
def worker(settings, sessions):
    return Worker(settings, sessions, worker_id="test-worker")


def auth(token: str) -> dict:
    return {"Authorization": f"Bearer {token}"}
