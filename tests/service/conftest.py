"""Service fixtures: a database per test, the app without its embedded worker, tokens per role.

Every test that takes ``settings`` (or what is built on it: ``sessions``, ``client``, ``worker``) runs
twice, on a temporary SQLite file and on a fresh database of a PostgreSQL server, which
:mod:`tests.service.pgserver` starts for the session (or ``EBM_TEST_POSTGRES_URL`` names); the PostgreSQL
runs are skipped, saying so, where no server can be had.
"""
from __future__ import annotations

import os

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.auth import create_token
from service.db import make_engine, make_sessionmaker, migrate
from service.models import Role
from service.settings import Settings
from service.worker import Worker

from . import pgserver


@pytest.fixture(scope="session")
def postgres_server():
    """The SQLAlchemy URL of a PostgreSQL server's ``postgres`` database, for the test session."""
    url = os.environ.get("EBM_TEST_POSTGRES_URL")
    if url:
        yield url
        return
    if pgserver.binaries() is None:
        pytest.skip("no PostgreSQL server: install Debian's postgresql (.ci/run does) or set EBM_TEST_POSTGRES_URL")
    with pgserver.PostgresServer() as url:
        yield url


@pytest.fixture
def postgres_url(postgres_server):
    """A fresh, empty PostgreSQL database for one test, dropped afterwards."""
    url = pgserver.create_database(postgres_server)
    yield url
    pgserver.drop_database(postgres_server, url)


@pytest.fixture(params=["sqlite", "postgresql"])
def backend(request):
    """The database URL of a test's service: '' (the SQLite file in its data folder) or a PostgreSQL database."""
    return request.getfixturevalue("postgres_url") if request.param == "postgresql" else ""


@pytest.fixture
def settings(tmp_path, backend):
    return Settings(data_dir=tmp_path / "data", database_url=backend, lease_seconds=5.0, max_attempts=3,
                    poll_seconds=0.05, max_upload_bytes=8 * 1024 * 1024)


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
