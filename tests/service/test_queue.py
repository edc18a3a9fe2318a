"""The durable job queue (service/queue.py) and the worker's handling of failing jobs (service/worker.py).

Times are passed explicitly (``now=``) wherever the API takes them, so no test sleeps on a lease.

Note: every SQLAlchemy transaction on the service's SQLite engine starts with BEGIN IMMEDIATE (service/db.py),
so a session left inside a transaction -- including the read that ``claim`` does after its commit -- holds the
database's write lock.  The tests therefore end each session's transaction (commit or close) before another
session writes, as the worker and the request handlers do.
"""
from __future__ import annotations

import threading
from datetime import timedelta

import pytest
from sqlalchemy import select, text, update

from service import queue
from service.db import make_engine, make_sessionmaker, migrate
from service.models import Job, JobEvent, JobKind, JobState, utcnow
from service.settings import Settings


def _enqueue(sessions, n: int = 1, max_attempts: int = 3) -> list[int]:
    with sessions() as s:
        ids = [queue.enqueue(s, JobKind.estimate, maneuver_id=None, max_attempts=max_attempts).id for _ in range(n)]
        s.commit()
    return ids


def _job(sessions, job_id: int) -> Job:
    with sessions() as s:
        return s.get(Job, job_id)


def _events(sessions, job_id: int) -> list[tuple[str, str | None, str]]:
    with sessions() as s:
        return [tuple(r) for r in s.execute(select(JobEvent.event, JobEvent.worker_id, JobEvent.detail)
                                            .where(JobEvent.job_id == job_id).order_by(JobEvent.id)).all()]


def _claim(sessions, worker: str, lease: float, now=None) -> Job | None:
    with sessions() as s:
        return queue.claim(s, worker, lease, now=now)


# --- (a) claim -----------------------------------------------------------------------------------------------

def test_enqueue_makes_a_queued_job_without_a_maneuver(sessions):
    (job_id,) = _enqueue(sessions)
    job = _job(sessions, job_id)
    assert job.state == JobState.queued.value and job.kind == "estimate"
    assert job.maneuver_id is None and job.model_id is None  # the foreign key admits NULL
    assert job.attempts == 0 and job.worker_id is None and job.lease_expires_at is None
    assert [e for e, _, _ in _events(sessions, job_id)] == ["queued"]


def test_claim_takes_the_oldest_first(sessions):
    ids = _enqueue(sessions, 3)
    now = utcnow()
    first = _claim(sessions, "w1", 30.0, now=now)
    assert first.id == ids[0]
    assert first.state == JobState.running.value
    assert first.worker_id == "w1"
    assert first.attempts == 1
    assert first.lease_expires_at == now + timedelta(seconds=30)
    assert first.lease_expires_at > utcnow()
    assert first.started_at == now
    assert _job(sessions, first.id).state == JobState.running.value  # committed, not only in the session

    second = _claim(sessions, "w2", 30.0, now=now)
    assert second.id == ids[1] and second.worker_id == "w2" and second.attempts == 1
    third = _claim(sessions, "w1", 30.0, now=now)
    assert third.id == ids[2]
    assert _claim(sessions, "w1", 30.0, now=now) is None
    assert _events(sessions, ids[0]) == [("queued", None, ""), ("claimed", "w1", "")]


def test_claim_on_an_empty_queue_returns_none(sessions):
    assert _claim(sessions, "w", 30.0) is None
    with sessions() as s:
        assert queue.claim(s, "w", 30.0) is None
        assert not s.in_transaction()  # nothing left open


def test_claim_ignores_jobs_not_yet_runnable(sessions):
    (job_id,) = _enqueue(sessions)
    job = _job(sessions, job_id)
    assert _claim(sessions, "w", 30.0, now=job.run_after - timedelta(seconds=1)) is None
    assert _claim(sessions, "w", 30.0, now=job.run_after).id == job_id


def test_run_after_orders_before_id(sessions):
    """'Oldest' is by run_after: a job released to later runs after one queued after it."""
    a, b = _enqueue(sessions, 2)
    with sessions() as s:
        s.execute(update(Job).where(Job.id == a).values(run_after=utcnow() + timedelta(seconds=5)))
        s.commit()
    later = utcnow() + timedelta(seconds=10)
    assert _claim(sessions, "w", 30.0, now=later).id == b
    assert _claim(sessions, "w", 30.0, now=later).id == a


# --- (b) atomicity -------------------------------------------------------------------------------------------

def test_concurrent_claims_take_every_job_exactly_once(sessions):
    ids = _enqueue(sessions, 50)
    n_threads = 8
    claimed: list[list[int]] = [[] for _ in range(n_threads)]
    errors: list[BaseException] = []
    start = threading.Barrier(n_threads)

    def work(k: int) -> None:
        s = sessions()
        try:
            start.wait(timeout=5)
            while True:
                job = queue.claim(s, f"w{k}", 30.0)
                if job is None:
                    break
                claimed[k].append(job.id)
                s.commit()  # end the read transaction claim left open, as a worker's session scope does
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)
        finally:
            s.close()

    threads = [threading.Thread(target=work, args=(k,)) for k in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert not any(t.is_alive() for t in threads)
    assert not errors, errors
    got = [i for c in claimed for i in c]
    assert len(got) == len(set(got)), "a job was claimed twice"
    assert sorted(got) == sorted(ids), "a job was missed"
    with sessions() as s:
        jobs = s.execute(select(Job)).scalars().all()
        assert all(j.state == JobState.running.value and j.attempts == 1 for j in jobs)
        owner = {i: f"w{k}" for k, c in enumerate(claimed) for i in c}
        assert {j.id: j.worker_id for j in jobs} == owner
        n_claimed = s.execute(select(JobEvent).where(JobEvent.event == "claimed")).scalars().all()
        assert len(n_claimed) == 50


@pytest.fixture
def pg_sessions(tmp_path, postgres_url):
    engine = make_engine(Settings(data_dir=tmp_path, database_url=postgres_url))
    migrate(engine)
    yield make_sessionmaker(engine)
    engine.dispose()


def test_on_postgresql_a_claim_skips_a_job_another_transaction_has_locked(pg_sessions):
    """FOR UPDATE SKIP LOCKED: while a transaction holds the oldest queued job's row, a claim takes the next
    one at once, instead of waiting for that row and then finding it gone.  (SQLite has no row locks: one
    write lock for the whole database.)"""
    sessions = pg_sessions
    ids = _enqueue(sessions, 2)
    holder = sessions()
    try:
        holder.execute(select(Job).where(Job.id == ids[0]).with_for_update()).scalar_one()
        with sessions() as s:
            s.execute(text("SET LOCAL lock_timeout = '2s'"))  # without SKIP LOCKED the claim would wait and fail
            job = queue.claim(s, "w2", 30.0)
        assert job is not None and job.id == ids[1]
    finally:
        holder.rollback()
        holder.close()
    assert _job(sessions, ids[0]).state == JobState.queued.value
    assert _claim(sessions, "w3", 30.0).id == ids[0]


# --- (c) lease expiry ----------------------------------------------------------------------------------------

def test_an_expired_lease_is_requeued(sessions):
    (job_id,) = _enqueue(sessions)
    t0 = utcnow()
    _claim(sessions, "w1", 0.01, now=t0)
    with sessions() as s:
        assert queue.requeue_expired(s, now=t0) == ([], [])  # not yet expired
        requeued, failed = queue.requeue_expired(s, now=t0 + timedelta(seconds=1))
    assert (requeued, failed) == ([job_id], [])
    job = _job(sessions, job_id)
    assert job.state == JobState.queued.value
    assert job.attempts == 1  # the claim used an attempt; requeueing does not give it back
    assert job.worker_id is None and job.lease_expires_at is None
    assert "w1" in job.stage
    assert _events(sessions, job_id)[-1] == ("requeued", "w1", "lease expired")
    # it can be claimed again, with the next attempt
    again = _claim(sessions, "w2", 30.0, now=t0 + timedelta(seconds=1))
    assert again.id == job_id and again.attempts == 2 and again.worker_id == "w2"


def test_requeue_expired_with_real_time(sessions):
    """The default ``now`` (a real lease running out) takes the same path."""
    (job_id,) = _enqueue(sessions)
    _claim(sessions, "w1", 0.01)
    import time
    time.sleep(0.03)
    with sessions() as s:
        assert queue.requeue_expired(s) == ([job_id], [])
    assert _job(sessions, job_id).state == JobState.queued.value


def test_a_live_lease_is_left_alone(sessions):
    (job_id,) = _enqueue(sessions)
    t0 = utcnow()
    _claim(sessions, "w1", 60.0, now=t0)
    with sessions() as s:
        assert queue.requeue_expired(s, now=t0 + timedelta(seconds=59)) == ([], [])
    assert _job(sessions, job_id).state == JobState.running.value


def test_a_job_fails_after_max_attempts_expiries(sessions):
    (job_id,) = _enqueue(sessions, max_attempts=3)
    t = utcnow()
    for attempt in (1, 2, 3):
        job = _claim(sessions, f"w{attempt}", 0.01, now=t)
        assert job.id == job_id and job.attempts == attempt
        t += timedelta(seconds=1)
        with sessions() as s:
            requeued, failed = queue.requeue_expired(s, now=t)
        if attempt < 3:
            assert (requeued, failed) == ([job_id], [])
        else:
            assert (requeued, failed) == ([], [job_id])
    job = _job(sessions, job_id)
    assert job.state == JobState.failed.value
    assert job.attempts == 3
    assert "3 attempts" in job.error and "w3" in job.error
    assert job.finished_at == t and job.lease_expires_at is None
    assert [e for e, _, _ in _events(sessions, job_id)] == [
        "queued", "claimed", "requeued", "claimed", "requeued", "claimed", "failed"]
    assert _claim(sessions, "w4", 30.0, now=t + timedelta(seconds=1)) is None


# --- (d) fencing ---------------------------------------------------------------------------------------------

def test_a_worker_that_lost_its_lease_cannot_finish(sessions):
    (job_id,) = _enqueue(sessions)
    t0 = utcnow()
    assert _claim(sessions, "A", 0.01, now=t0).worker_id == "A"
    with sessions() as s:
        assert queue.requeue_expired(s, now=t0 + timedelta(seconds=1)) == ([job_id], [])
    b = _claim(sessions, "B", 60.0, now=t0 + timedelta(seconds=1))
    assert b.id == job_id and b.worker_id == "B" and b.attempts == 2

    with sessions() as s:
        with pytest.raises(queue.LeaseLost):
            queue.finish(s, job_id, "A")
        s.rollback()
    with sessions() as s:
        with pytest.raises(queue.LeaseLost):
            queue.renew(s, job_id, "A", 30.0, progress=0.5, stage="A's stage")
        queue.fail(s, job_id, "A", "A gives up")          # no effect: not A's job any more
        queue.release(s, job_id, "A", 1.0, "A waits")     # no effect either
    job = _job(sessions, job_id)
    assert job.state == JobState.running.value and job.worker_id == "B"
    assert job.stage != "A's stage" and job.progress == 0.0 and job.error is None

    with sessions() as s:
        queue.renew(s, job_id, "B", 60.0, progress=0.5, stage="half")
        queue.finish(s, job_id, "B")
        s.commit()
    job = _job(sessions, job_id)
    assert job.state == JobState.succeeded.value and job.worker_id == "B" and job.progress == 1.0
    events = _events(sessions, job_id)
    assert [e for e in events if e[0] == "succeeded"] == [("succeeded", "B", "")]
    assert not [e for e in events if e[0] in ("failed", "released")]
    # and finished is final
    with sessions() as s:
        with pytest.raises(queue.LeaseLost):
            queue.finish(s, job_id, "B")
        s.rollback()


def test_finish_commits_only_with_the_callers_transaction(sessions):
    (job_id,) = _enqueue(sessions)
    _claim(sessions, "A", 30.0)
    with sessions() as s:
        queue.finish(s, job_id, "A")
        s.rollback()  # e.g. writing the results failed
    assert _job(sessions, job_id).state == JobState.running.value
    assert "succeeded" not in [e for e, _, _ in _events(sessions, job_id)]


# --- (e) release ---------------------------------------------------------------------------------------------

def test_release_gives_the_job_back_without_an_attempt(sessions):
    (job_id,) = _enqueue(sessions)
    _claim(sessions, "w", 30.0)
    before = utcnow()
    with sessions() as s:
        queue.release(s, job_id, "w", 60.0, "waiting for 2 estimation job(s)")
    job = _job(sessions, job_id)
    assert job.state == JobState.queued.value
    assert job.attempts == 0
    assert job.worker_id is None and job.lease_expires_at is None
    assert job.run_after >= before + timedelta(seconds=60)
    assert job.stage == "waiting for 2 estimation job(s)"
    assert _events(sessions, job_id)[-1] == ("released", "w", "waiting for 2 estimation job(s)")
    assert _claim(sessions, "w", 30.0) is None  # not runnable yet
    again = _claim(sessions, "w", 30.0, now=job.run_after)
    assert again.id == job_id and again.attempts == 1


# --- (f) the worker ------------------------------------------------------------------------------------------

def _assert_failed_cleanly(sessions, job_id: int, *needles: str) -> Job:
    job = _job(sessions, job_id)
    assert job.state == JobState.failed.value, (job.state, job.error)
    assert job.error
    for n in needles:
        assert n in job.error, job.error
    assert "Traceback" not in job.error and 'File "' not in job.error and "\n" not in job.error, job.error
    assert job.lease_expires_at is None and job.finished_at is not None
    assert _events(sessions, job_id)[-1] == ("failed", "test-worker", job.error)
    return job


def test_worker_fails_a_job_of_unknown_kind(sessions, worker):
    (job_id,) = _enqueue(sessions)
    with sessions() as s:
        s.execute(update(Job).where(Job.id == job_id).values(kind="bogus"))
        s.commit()
    assert worker.run_once() is True
    _assert_failed_cleanly(sessions, job_id, "unknown job kind", "bogus")
    assert worker.run_once() is False  # failed for good, not retried


def test_worker_fails_a_job_whose_work_raises(sessions, worker, monkeypatch):
    (job_id,) = _enqueue(sessions)

    def boom(job, beat):
        raise ValueError("the sky fell")

    monkeypatch.setattr(worker, "_estimate", boom)
    assert worker.run_once() is True
    job = _assert_failed_cleanly(sessions, job_id, "internal error", "ValueError", "the sky fell")
    assert job.attempts == 1
    assert worker.run_once() is False


def test_worker_fails_an_estimate_without_a_maneuver(sessions, worker):
    """The real estimate path on a job whose maneuver is missing: an internal error, not a crash of the loop."""
    (job_id,) = _enqueue(sessions)
    assert worker.run_once() is True
    _assert_failed_cleanly(sessions, job_id, "internal error")


def test_worker_on_an_empty_queue(worker):
    assert worker.run_once() is False
    assert worker.drain() == 0


def test_worker_requeues_an_expired_lease_before_claiming(sessions, worker, monkeypatch):
    """run_once first requeues a job whose (other) worker vanished, then takes it."""
    (job_id,) = _enqueue(sessions)
    _claim(sessions, "vanished", 30.0)
    with sessions() as s:  # its lease ran out a minute ago
        s.execute(update(Job).where(Job.id == job_id).values(lease_expires_at=utcnow() - timedelta(seconds=60)))
        s.commit()
    seen = []
    monkeypatch.setattr(worker, "_estimate", lambda job, beat: seen.append((job.id, job.attempts, job.worker_id)))
    assert worker.run_once() is True
    assert seen == [(job_id, 2, "test-worker")]
    assert [e for e, _, _ in _events(sessions, job_id)][:4] == ["queued", "claimed", "requeued", "claimed"]
