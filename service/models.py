"""ORM tables (SQLAlchemy 2.0).  The schema itself is owned by the Alembic migrations in ``migrations/``;
a test checks that these declarations and the head revision agree."""
from __future__ import annotations

import enum
from datetime import datetime, timezone

from sqlalchemy import Boolean, DateTime, Float, ForeignKey, Index, Integer, LargeBinary, String, Text, UniqueConstraint
from sqlalchemy import false as sa_false
from sqlalchemy import text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

__all__ = ["Base", "Blob", "AircraftRow", "Campaign", "ManeuverRow", "ManeuverResult", "ModelRow", "FitRow",
           "TermRow", "Job", "JobEvent", "JobState", "JobKind", "Token", "Role", "utcnow"]


def utcnow() -> datetime:
    """Now in UTC, naive (SQLite keeps no time zone; every time in the database is UTC)."""
    return datetime.now(timezone.utc).replace(tzinfo=None)


class Base(DeclarativeBase):
    pass


class JobState(str, enum.Enum):
    queued = "queued"        # waiting for a worker (new, retried after a lost lease, or waiting on estimates)
    running = "running"      # claimed by worker_id until lease_expires_at; the worker renews the lease
    succeeded = "succeeded"  # results committed in the same transaction as this state
    failed = "failed"        # the error says why; no more attempts


class JobKind(str, enum.Enum):
    estimate = "estimate"    # filter and smooth one maneuver
    model = "model"          # modeling and validation over a campaign's estimated maneuvers


class Role(str, enum.Enum):
    reader = "reader"        # GET only
    uploader = "uploader"    # + upload logs, create campaigns, start models
    admin = "admin"          # + register aircraft


class Blob(Base):
    """An uploaded file's bytes, unchanged, addressed by their SHA-256."""

    __tablename__ = "blobs"
    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    size: Mapped[int] = mapped_column(Integer)
    content: Mapped[bytes] = mapped_column(LargeBinary)
    filename: Mapped[str] = mapped_column(String(255), default="")
    received_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class AircraftRow(Base):
    __tablename__ = "aircraft"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    sha256: Mapped[str] = mapped_column(String(64), ForeignKey("blobs.sha256"), unique=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class Campaign(Base):
    __tablename__ = "campaigns"
    # a name is unique within its team (and among the campaigns of no team): a name taken in another team
    # cannot be told from a free one
    __table_args__ = (UniqueConstraint("team", "name", name="uq_campaigns_team_name"),
                      Index("uq_campaigns_name_no_team", "name", unique=True, sqlite_where=text("team IS NULL"),
                            postgresql_where=text("team IS NULL")))
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    aircraft_id: Mapped[int] = mapped_column(ForeignKey("aircraft.id"))
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    #: the owning team: only its tokens (and admin tokens of no team) see the campaign; None: every token
    team: Mapped[str | None] = mapped_column(String(64), nullable=True)
    maneuvers: Mapped[list["ManeuverRow"]] = relationship(order_by="ManeuverRow.id", viewonly=True)
    models: Mapped[list["ModelRow"]] = relationship(order_by="ModelRow.id", viewonly=True)


class ManeuverRow(Base):
    __tablename__ = "maneuvers"
    __table_args__ = (UniqueConstraint("campaign_id", "sha256", name="uq_maneuvers_campaign_sha256"),
                      UniqueConstraint("campaign_id", "name", name="uq_maneuvers_campaign_name"))
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaigns.id"))
    sha256: Mapped[str] = mapped_column(String(64), ForeignKey("blobs.sha256"))
    name: Mapped[str] = mapped_column(String(200))
    filename: Mapped[str] = mapped_column(String(255), default="")
    samples: Mapped[int] = mapped_column(Integer)
    duration_s: Mapped[float] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class ManeuverResult(Base):
    """Estimation of one maneuver: the smoothed and innovation tables as written by ``ebm estimate``."""

    __tablename__ = "maneuver_results"
    maneuver_id: Mapped[int] = mapped_column(ForeignKey("maneuvers.id"), primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id"))
    diverged: Mapped[bool] = mapped_column(Boolean)
    health: Mapped[str] = mapped_column(Text)
    smoothed_csv: Mapped[str | None] = mapped_column(Text, nullable=True)
    innovations_csv: Mapped[str] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class ModelRow(Base):
    __tablename__ = "models"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaigns.id"))
    holdout: Mapped[str] = mapped_column(Text, default="[]")          # JSON list of maneuver names
    options: Mapped[str] = mapped_column(Text, default="{}")          # JSON regression options
    maneuver_ids: Mapped[str | None] = mapped_column(Text, nullable=True)  # JSON, the maneuvers it used
    # JSON, per maneuver of the campaign when the model was made: its role and why one was left out (0005)
    maneuver_status: Mapped[str | None] = mapped_column(Text, nullable=True)
    model_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    subspaces_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    validation_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    diagnose: Mapped[bool] = mapped_column(Boolean, default=False, server_default=sa_false())  # asked for a diagnosis
    diagnosis_json: Mapped[str | None] = mapped_column(Text, nullable=True)  # diagnosis.json, when asked for
    report_html: Mapped[str | None] = mapped_column(Text, nullable=True)  # report.html of ebm run
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    fits: Mapped[list["FitRow"]] = relationship(order_by="FitRow.id", viewonly=True)


class FitRow(Base):
    """One coefficient's stepwise fit in one subspace of a model."""

    __tablename__ = "fits"
    __table_args__ = (UniqueConstraint("model_id", "subspace", "coefficient", name="uq_fits_model_subspace_coef"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    model_id: Mapped[int] = mapped_column(ForeignKey("models.id"), index=True)
    subspace: Mapped[str] = mapped_column(String(8))
    alpha_lo_deg: Mapped[float] = mapped_column(Float)
    alpha_hi_deg: Mapped[float] = mapped_column(Float)
    beta_lo_deg: Mapped[float] = mapped_column(Float)
    beta_hi_deg: Mapped[float] = mapped_column(Float)
    coefficient: Mapped[str] = mapped_column(String(8))
    status: Mapped[str] = mapped_column(String(32))
    samples: Mapped[int] = mapped_column(Integer)
    mean: Mapped[float | None] = mapped_column(Float, nullable=True)
    mean_se: Mapped[float | None] = mapped_column(Float, nullable=True)
    r2: Mapped[float | None] = mapped_column(Float, nullable=True)
    s2: Mapped[float | None] = mapped_column(Float, nullable=True)
    condition: Mapped[float | None] = mapped_column(Float, nullable=True)
    lack_of_fit: Mapped[float | None] = mapped_column(Float, nullable=True)
    adequate: Mapped[bool] = mapped_column(Boolean)
    message: Mapped[str] = mapped_column(Text, default="")
    # the structure-selection rule and the residual colour behind the corrected standard errors (0004)
    mean_se_nominal: Mapped[float | None] = mapped_column(Float, nullable=True)
    selection: Mapped[str] = mapped_column(String(16), default="nominal", server_default="nominal")
    runs: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    tau: Mapped[float | None] = mapped_column(Float, nullable=True)
    n_eff: Mapped[float | None] = mapped_column(Float, nullable=True)
    lags: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    terms: Mapped[list["TermRow"]] = relationship(order_by="TermRow.position", viewonly=True)


class TermRow(Base):
    """A selected term of a fit: value, standard error (corrected for the residuals' colour), partial F, and the
    nominal standard error of Eq. (39)."""

    __tablename__ = "fit_terms"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    fit_id: Mapped[int] = mapped_column(ForeignKey("fits.id"), index=True)
    position: Mapped[int] = mapped_column(Integer)
    term: Mapped[str] = mapped_column(String(64))
    value: Mapped[float] = mapped_column(Float)
    se: Mapped[float] = mapped_column(Float)
    partial_f: Mapped[float | None] = mapped_column(Float, nullable=True)
    regressor_means: Mapped[str] = mapped_column(Text, default="{}")  # JSON {factor: subspace mean}
    se_nominal: Mapped[float | None] = mapped_column(Float, nullable=True)  # Eq. (39)'s, samples independent (0004)


class Job(Base):
    __tablename__ = "jobs"
    __table_args__ = (Index("ix_jobs_state_run_after", "state", "run_after"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))
    maneuver_id: Mapped[int | None] = mapped_column(ForeignKey("maneuvers.id"), nullable=True, index=True)
    model_id: Mapped[int | None] = mapped_column(ForeignKey("models.id"), nullable=True, index=True)
    state: Mapped[str] = mapped_column(String(16), default=JobState.queued.value)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    stage: Mapped[str] = mapped_column(String(200), default="")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    run_after: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    lease_expires_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    worker_id: Mapped[str | None] = mapped_column(String(100), nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)


class JobEvent(Base):
    """What happened to a job, in order: claimed, released, requeued, succeeded, failed (an audit trail)."""

    __tablename__ = "job_events"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id"), index=True)
    event: Mapped[str] = mapped_column(String(16))
    worker_id: Mapped[str | None] = mapped_column(String(100), nullable=True)
    detail: Mapped[str] = mapped_column(Text, default="")
    at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class Token(Base):
    __tablename__ = "tokens"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[str] = mapped_column(String(16))
    label: Mapped[str] = mapped_column(String(200), default="")
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    #: the token's team: it sees its team's campaigns and those of no team; None: no team
    team: Mapped[str | None] = mapped_column(String(64), nullable=True)
