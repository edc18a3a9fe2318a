"""The Alembic migrations own the schema: they build it from nothing, take it down again, agree with the ORM
declarations, and a database written by a newer ebm is refused with a clear message."""
from __future__ import annotations

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from fastapi.testclient import TestClient
from sqlalchemy import inspect, text

from service.app import create_app
from service.db import SchemaError, alembic_config, make_engine, migrate
from service.models import Base

APP_TABLES = set(Base.metadata.tables)


@pytest.fixture
def engine(settings):
    e = make_engine(settings)
    yield e
    e.dispose()


def _tables(engine) -> set[str]:
    return set(inspect(engine).get_table_names())


def _version(engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def _head() -> str:
    return ScriptDirectory.from_config(alembic_config()).get_current_head()


def test_app_tables_are_known():
    assert {"jobs", "job_events", "tokens", "blobs", "maneuvers", "models"} <= APP_TABLES


def test_migrate_builds_the_schema_from_nothing(engine):
    assert _tables(engine) == set()
    head = migrate(engine)
    assert head == _head() and head
    assert APP_TABLES <= _tables(engine)
    assert _tables(engine) - APP_TABLES == {"alembic_version"}
    with engine.connect() as conn:
        assert conn.execute(text("SELECT version_num FROM alembic_version")).scalars().all() == [head]
    assert _version(engine) == head


def test_migrate_twice_is_a_no_op(engine):
    head = migrate(engine)
    assert migrate(engine) == head
    assert _version(engine) == head
    assert APP_TABLES <= _tables(engine)


def test_downgrade_and_upgrade_with_a_url_only(engine):
    """The ``alembic`` command-line path: migrations/env.py builds its own engine from sqlalchemy.url."""
    head = migrate(engine)
    cfg = alembic_config(engine)
    assert cfg.get_main_option("sqlalchemy.url") == engine.url.render_as_string(hide_password=False)
    assert "connection" not in cfg.attributes
    command.downgrade(cfg, "base")
    assert _tables(engine) & APP_TABLES == set()
    assert _version(engine) is None
    command.upgrade(alembic_config(engine), "head")
    assert APP_TABLES <= _tables(engine)
    assert _version(engine) == head


def test_downgrade_and_upgrade_with_a_connection(engine):
    """The service's path: the connection is passed in ``cfg.attributes['connection']`` as migrate does."""
    head = migrate(engine)
    cfg = alembic_config(engine)
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.downgrade(cfg, "base")
    assert _tables(engine) & APP_TABLES == set()
    assert _version(engine) is None
    cfg = alembic_config(engine)
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "head")
    assert APP_TABLES <= _tables(engine)
    assert _version(engine) == head
    # and migrate still accepts the result
    assert migrate(engine) == head


def test_orm_and_head_migration_agree(engine):
    migrate(engine)
    with engine.connect() as conn:
        ctx = MigrationContext.configure(conn, opts={"compare_type": True, "compare_server_default": True})
        diff = compare_metadata(ctx, Base.metadata)
    assert diff == [], f"ORM declarations and the head migration differ (write a migration): {diff}"


def test_orm_and_head_agree_after_a_round_trip(engine):
    """Downgrade to base and upgrade again yields the same schema (downgrade leaves nothing behind)."""
    migrate(engine)
    command.downgrade(alembic_config(engine), "base")
    migrate(engine)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata)
    assert diff == []


def _stamp_newer(engine, revision: str = "ffff9999") -> None:
    migrate(engine)
    with engine.begin() as conn:
        conn.execute(text("UPDATE alembic_version SET version_num = :r"), {"r": revision})
    assert _version(engine) == revision


def test_a_newer_revision_is_refused(engine):
    _stamp_newer(engine)
    with pytest.raises(SchemaError) as err:
        migrate(engine)
    msg = str(err.value)
    assert "ffff9999" in msg
    assert "upgrade" in msg.lower()
    assert _head() in msg
    # nothing was touched
    assert _version(engine) == "ffff9999"


def test_the_app_refuses_to_start_on_a_newer_revision(engine, settings):
    _stamp_newer(engine)
    engine.dispose()
    app = create_app(settings)
    with pytest.raises(SchemaError, match="ffff9999"):
        with TestClient(app):
            pass
    assert _version(engine) == "ffff9999"


def test_the_comparison_would_see_a_drift(engine):
    """compare_metadata is not vacuous here: an index missing from the database is reported."""
    migrate(engine)
    with engine.begin() as conn:
        conn.execute(text("DROP INDEX ix_jobs_state_run_after"))
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata)
    assert any(d[0] == "add_index" and d[1].name == "ix_jobs_state_run_after" for d in diff), diff
