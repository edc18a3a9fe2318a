"""The service's database URL: SQLite or PostgreSQL, a plain postgresql:// URL given the installed driver,
anything else refused; `ebm worker` on an unreachable database says so in one line."""
from __future__ import annotations

import subprocess

import pytest

from service.db import database_label
from service.settings import Settings

from .live import EBM, free_port, service_env


def test_a_plain_postgresql_url_gets_the_psycopg_driver(tmp_path):
    for given in ("postgresql://u:secret@db.example/ebm", "postgres://u:secret@db.example/ebm"):
        s = Settings(data_dir=tmp_path, database_url=given)
        assert s.database_url == "postgresql+psycopg://u:secret@db.example/ebm" and s.is_postgresql
        assert database_label(s) == "postgresql+psycopg://u:***@db.example/ebm"
    s = Settings(data_dir=tmp_path, database_url="postgresql+psycopg://u@h/ebm")
    assert s.database_url == "postgresql+psycopg://u@h/ebm"


def test_the_default_is_the_sqlite_file_of_the_data_folder(tmp_path):
    s = Settings(data_dir=tmp_path)
    assert s.is_sqlite and s.database_url == f"sqlite:///{(tmp_path / 'ebm.sqlite3').as_posix()}"


@pytest.mark.parametrize("url", ["mysql://u@h/db", "ebm.sqlite3", "oracle+cx://h/db"])
def test_other_databases_are_refused_by_name(tmp_path, url):
    with pytest.raises(ValueError, match="must be a SQLite .* or PostgreSQL"):
        Settings(data_dir=tmp_path, database_url=url)


def test_worker_on_an_unreachable_database_says_so_in_one_line(tmp_path):
    env = service_env(tmp_path / "data", f"postgresql://ebm:secret@127.0.0.1:{free_port()}/nothing")
    out = subprocess.run([EBM, "worker", "--once"], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode != 0
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot open the database postgresql+psycopg://ebm:***@127.0.0.1" in lines[0], out.stderr
    assert "secret" not in out.stderr + out.stdout and "Traceback" not in out.stderr


def test_a_bad_url_stops_the_worker_with_its_name(tmp_path):
    env = service_env(tmp_path / "data", "mysql://u@h/db")
    out = subprocess.run([EBM, "worker", "--once"], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert "EBM_DATABASE_URL" in out.stderr and "mysql://u@h/db" in out.stderr, out.stderr
