"""The durable job queue, in the service's own database.

A job is claimed by one atomic statement (``UPDATE ... WHERE id = (SELECT
...) RETURNING``), which sets ``running``, the worker id, a lease and one more
attempt.  SQLite runs it under its single write lock, so two workers never get
the same job.  On PostgreSQL the inner ``SELECT`` takes its row ``FOR UPDATE
SKIP LOCKED``: concurrent workers, on any number of hosts, each lock a
different queued job instead of queueing on the same row (and the loser
finding it taken).  The worker renews the lease while it runs (:func:`renew`);
its results and ``succeeded`` are committed in one transaction that first
checks it still holds the lease (:func:`finish`), so a worker that lost its
lease cannot complete a job another worker has taken over.  A job whose lease
expired (its worker was killed or hung) is queued again by :func:`requeue_expired`,
until ``max_attempts`` claims have been used; then it fails with the reason.
Every transition is written to ``job_events``.
"""
from __future__ import annotations

from datetime import datetime, timedelta

from sqlalchemy import DateTime, bindparam, select, text, update
from sqlalchemy.orm import Session

from .models import Job, JobEvent, JobKind, JobState, utcnow

__all__ = ["enqueue", "claim", "renew", "release", "finish", "fail", "requeue_expired", "LeaseLost"]


class LeaseLost(RuntimeError):
    """The worker no longer holds the job's lease (it expired and the job was requeued or taken over)."""


def _event(session: Session, job_id: int, event: str, worker_id: str | None, detail: str = "") -> None:
    session.add(JobEvent(job_id=job_id, event=event, worker_id=worker_id, detail=detail, at=utcnow()))


def enqueue(session: Session, kind: JobKind, *, maneuver_id: int | None = None, model_id: int | None = None,
            max_attempts: int = 3) -> Job:
    """Add a queued job (flushed, not committed: it commits with whatever created it)."""
    job = Job(kind=kind.value, maneuver_id=maneuver_id, model_id=model_id, state=JobState.queued.value,
              max_attempts=max_attempts, run_after=utcnow(), created_at=utcnow())
    session.add(job)
    session.flush()
    _event(session, job.id, "queued", None)
    return job


_CLAIM_SQL = """
UPDATE jobs SET state = 'running', worker_id = :worker, attempts = attempts + 1,
                lease_expires_at = :lease, started_at = COALESCE(started_at, :now), stage = 'claimed'
WHERE id = (SELECT id FROM jobs WHERE state = 'queued' AND run_after <= :now ORDER BY run_after, id LIMIT 1{lock})
  AND state = 'queued'
RETURNING id
"""
_CLAIM = {dialect: text(_CLAIM_SQL.format(lock=lock)).bindparams(bindparam("lease", type_=DateTime),
                                                                 bindparam("now", type_=DateTime))
          for dialect, lock in (("sqlite", ""), ("postgresql", " FOR UPDATE SKIP LOCKED"))}


def claim(session: Session, worker_id: str, lease_seconds: float, now: datetime | None = None) -> Job | None:
    """Atomically take the oldest runnable queued job for ``worker_id``; commits. None when there is none."""
    now = now or utcnow()
    dialect = session.get_bind().dialect.name
    if dialect not in _CLAIM:
        raise RuntimeError(f"the job queue runs on SQLite or PostgreSQL, not {dialect}")
    job_id = session.execute(_CLAIM[dialect], {"worker": worker_id, "lease": now + timedelta(seconds=lease_seconds),
                                               "now": now}).scalar_one_or_none()
    if job_id is None:
        session.commit()
        return None
    _event(session, job_id, "claimed", worker_id)
    session.flush()
    job = session.get(Job, job_id, populate_existing=True)
    session.commit()  # after the read: the session is left holding no lock (expire_on_commit is off)
    return job


def _held(job_id: int, worker_id: str):
    return (Job.id == job_id) & (Job.worker_id == worker_id) & (Job.state == JobState.running.value)


def renew(session: Session, job_id: int, worker_id: str, lease_seconds: float, progress: float | None = None,
          stage: str | None = None) -> None:
    """Extend the lease (and record progress); commits. Raises :class:`LeaseLost` if the lease is not held."""
    values = {"lease_expires_at": utcnow() + timedelta(seconds=lease_seconds)}
    if progress is not None:
        values["progress"] = float(progress)
    if stage is not None:
        values["stage"] = stage[:200]
    n = session.execute(update(Job).where(_held(job_id, worker_id)).values(**values)).rowcount
    session.commit()
    if n != 1:
        raise LeaseLost(f"job {job_id}: lease no longer held by {worker_id}")


def release(session: Session, job_id: int, worker_id: str, delay_seconds: float, why: str) -> None:
    """Give a claimed job back without using up an attempt (it waits on other jobs); commits."""
    n = session.execute(update(Job).where(_held(job_id, worker_id)).values(
        state=JobState.queued.value, worker_id=None, lease_expires_at=None, attempts=Job.attempts - 1,
        run_after=utcnow() + timedelta(seconds=delay_seconds), stage=why[:200])).rowcount
    if n == 1:
        _event(session, job_id, "released", worker_id, why)
    session.commit()


def finish(session: Session, job_id: int, worker_id: str) -> None:
    """Mark the job succeeded in the caller's open transaction, which also holds the results; the caller commits.

    Raises :class:`LeaseLost` (the caller must roll back) when the lease is no longer this worker's.
    """
    n = session.execute(update(Job).where(_held(job_id, worker_id)).values(
        state=JobState.succeeded.value, progress=1.0, stage="done", finished_at=utcnow(), lease_expires_at=None,
        error=None)).rowcount
    if n != 1:
        raise LeaseLost(f"job {job_id}: lease no longer held by {worker_id}; its results are discarded")
    _event(session, job_id, "succeeded", worker_id)


def fail(session: Session, job_id: int, worker_id: str, error: str) -> None:
    """Fail the job for good (an error retrying cannot cure, such as a log that does not parse); commits."""
    n = session.execute(update(Job).where(_held(job_id, worker_id)).values(
        state=JobState.failed.value, error=error, finished_at=utcnow(), lease_expires_at=None, stage="failed")).rowcount
    if n == 1:
        _event(session, job_id, "failed", worker_id, error)
    session.commit()


def requeue_expired(session: Session, now: datetime | None = None) -> tuple[list[int], list[int]]:
    """Queue again the running jobs whose lease expired, or fail those out of attempts; commits.

    Returns (requeued ids, failed ids).
    """
    now = now or utcnow()
    expired = session.execute(select(Job.id, Job.worker_id, Job.attempts, Job.max_attempts).where(
        (Job.state == JobState.running.value) & (Job.lease_expires_at < now))).all()
    requeued, failed = [], []
    for job_id, worker, attempts, max_attempts in expired:
        still = (Job.id == job_id) & (Job.state == JobState.running.value) & (Job.lease_expires_at < now)
        if attempts < max_attempts:
            n = session.execute(update(Job).where(still).values(
                state=JobState.queued.value, worker_id=None, lease_expires_at=None, run_after=now,
                stage=f"requeued: the lease of {worker} expired")).rowcount
            if n:
                _event(session, job_id, "requeued", worker, "lease expired")
                requeued.append(job_id)
        else:
            why = (f"gave up after {attempts} attempts: each time the worker's lease expired before it finished "
                   f"(last worker {worker}: it was killed or hung, or the database stayed busy past its timeout; the "
                   f"worker's log says which)")
            n = session.execute(update(Job).where(still).values(
                state=JobState.failed.value, error=why, finished_at=now, lease_expires_at=None, stage="failed")).rowcount
            if n:
                _event(session, job_id, "failed", worker, why)
                failed.append(job_id)
    session.commit()
    return requeued, failed
