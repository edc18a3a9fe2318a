"""Service settings from the environment (prefix ``EBM_``), read when the app or a worker is built, not at import."""
from __future__ import annotations

from pathlib import Path

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings"]


class Settings(BaseSettings):
    """Environment variables: ``EBM_DATABASE_URL``, ``EBM_DATA_DIR``, ``EBM_MAX_UPLOAD_BYTES``, ...

    ``database_url`` defaults to the SQLite file ``<data_dir>/ebm.sqlite3``.
    """

    model_config = SettingsConfigDict(env_prefix="EBM_", extra="ignore")

    data_dir: Path = Field(default=Path("ebm-data"), description="folder of the default SQLite database")
    database_url: str = Field(default="", description="SQLAlchemy URL; empty: sqlite:///<data_dir>/ebm.sqlite3")
    max_upload_bytes: int = Field(default=64 * 1024 * 1024, gt=0, description="largest accepted upload [bytes]")
    lease_seconds: float = Field(default=30.0, gt=0, description="a running job's lease; renewed every third of it")
    max_attempts: int = Field(default=3, ge=1, description="claims of a job before it fails for good")
    poll_seconds: float = Field(default=0.5, gt=0, description="a worker's wait between looks at an empty queue")
    embedded_worker: bool = Field(default=True, description="ebm serve runs one worker thread in the server process")
    sqlite_busy_timeout_ms: int = Field(default=30000, ge=0, description="how long SQLite waits for a lock")

    @model_validator(mode="after")
    def _default_url(self) -> "Settings":
        if not self.database_url:
            self.database_url = f"sqlite:///{(self.data_dir / 'ebm.sqlite3').as_posix()}"
        scheme, sep, rest = self.database_url.partition("://")
        if scheme in ("postgresql", "postgres"):  # the driver ebm installs (psycopg 3), not SQLAlchemy's default
            self.database_url = f"postgresql+psycopg://{rest}"
        elif not sep or scheme.split("+")[0] not in ("sqlite", "postgresql"):
            raise ValueError(f"EBM_DATABASE_URL must be a SQLite (sqlite:///FILE) or PostgreSQL "
                             f"(postgresql://USER@HOST/DB) URL, not {self.database_url!r}")
        return self

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")

    @property
    def is_postgresql(self) -> bool:
        return self.database_url.startswith("postgresql")
