"""The worker: claims jobs from the queue, runs ``ebm`` on them, commits results and state together.

Nothing heavy runs in a request handler: routes only store and enqueue.  A
worker runs in ``ebm worker`` processes and, by default, as one thread inside
``ebm serve``.  While a job runs a heartbeat thread renews its lease every
third of ``lease_seconds``; if the lease is lost the job is abandoned at its
next progress step and its results are never committed.  A job's results are
committed with its success in one transaction; a database busy past its
timeout at that moment is waited out for up to one lease before the job is
left to its lease (to run again).
"""
from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
import traceback
import uuid
from collections.abc import Callable

from sqlalchemy import delete, select
from sqlalchemy.orm import Session, sessionmaker

from ebm.aircraft import AircraftError
from ebm.coefficients import ThrustError, coefficient_history
from ebm.estimation import EstimationError, estimate, tuning_for
from ebm.io import LogError
from ebm.diagnosis import DiagnosisConfig, diagnose
from ebm.pipeline import RunError, run
from ebm.regression import RegressionConfig
from ebm.threads import one_blas_thread

from . import queue
from .db import database_busy, error_line
from .convert import (
    aircraft_from_bytes,
    dumps,
    estimation_row,
    maneuver_aircraft,
    maneuver_from_bytes,
    maneuver_status,
    model_rows,
    report_html,
)
from .models import (
    AircraftRow,
    Campaign,
    FitRow,
    Job,
    JobKind,
    JobState,
    ManeuverResult,
    ManeuverRow,
    ModelRow,
    TermRow,
)
from .settings import Settings
from .storage import load_blob

__all__ = ["Worker", "JobFailed"]

log = logging.getLogger("ebm.worker")


class JobFailed(RuntimeError):
    """An error retrying cannot cure (bad input, nothing to model): the job fails with this message."""


class _Abandon(RuntimeError):
    """The lease was lost while the job ran."""


class _Wait(RuntimeError):
    """The job must wait for other jobs (a model waits for its campaign's estimates)."""


class Worker:
    """Runs queued jobs.  ``run_once`` takes at most one; ``run_forever`` loops until ``stop`` is set."""

    def __init__(self, settings: Settings, sessions: sessionmaker[Session], worker_id: str | None = None):
        self.settings = settings
        self.sessions = sessions
        self.worker_id = worker_id or f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"

    # --- loop -------------------------------------------------------------

    def run_forever(self, stop: threading.Event) -> None:
        log.info("worker %s started", self.worker_id)
        while not stop.is_set():
            try:
                if not self.run_once():
                    stop.wait(self.settings.poll_seconds)
            except Exception:  # the database went away for a moment, say: log, wait, go on
                log.exception("worker %s: error outside a job", self.worker_id)
                stop.wait(self.settings.poll_seconds)
        log.info("worker %s stopped", self.worker_id)

    def run_once(self) -> bool:
        """Requeue expired leases, claim one job and run it; False when the queue had nothing runnable."""
        with self.sessions() as s:
            queue.requeue_expired(s)
            job = queue.claim(s, self.worker_id, self.settings.lease_seconds)
        if job is None:
            return False
        self._run(job)
        return True

    def drain(self, max_jobs: int = 10_000) -> int:
        """Run jobs until the queue has nothing runnable (tests, one-off processing); returns how many ran."""
        n = 0
        while n < max_jobs and self.run_once():
            n += 1
        return n

    # --- one job ------------------------------------------------------------

    def _run(self, job: Job) -> None:
        with one_blas_thread():  # small matrices: one BLAS thread does them fastest (ebm.threads)
            self._run_job(job)

    def _run_job(self, job: Job) -> None:
        beat = _Heartbeat(self, job.id)
        beat.start()
        try:
            if job.kind == JobKind.estimate.value:
                self._estimate(job, beat)
            elif job.kind == JobKind.model.value:
                self._model(job, beat)
            else:
                raise JobFailed(f"unknown job kind {job.kind!r}")
        except _Abandon:
            log.warning("job %s: lease lost, abandoned", job.id)
        except _Wait as w:
            beat.stop()
            with self.sessions() as s:
                queue.release(s, job.id, self.worker_id, 1.0, str(w))
        except queue.LeaseLost as e:
            log.warning("%s", e)
        except JobFailed as e:
            beat.stop()
            with self.sessions() as s:
                queue.fail(s, job.id, self.worker_id, str(e))
        except Exception as e:  # a bug: fail with the reason, keep the trace in the log, not in the API
            if database_busy(e):  # not the job's fault (the database was locked past the busy timeout, or away):
                # not failed; it stays claimed until its lease expires, then it runs again (max_attempts bounds it)
                log.warning("job %s: database busy or unavailable (%s); it runs again when its lease expires",
                            job.id, error_line(e))
                return
            log.error("job %s failed:\n%s", job.id, traceback.format_exc())
            beat.stop()
            with self.sessions() as s:
                queue.fail(s, job.id, self.worker_id, f"internal error ({type(e).__name__}: {e}); see the worker log")
        finally:
            beat.stop()

    def _estimate(self, job: Job, beat: "_Heartbeat") -> None:
        with self.sessions() as s:
            m = s.get(ManeuverRow, job.maneuver_id)
            aircraft_row = s.get(AircraftRow, s.get(Campaign, m.campaign_id).aircraft_id)
            data, ac_bytes = load_blob(s, m.sha256), load_blob(s, aircraft_row.sha256)
            name, filename = m.name, m.filename or f"maneuver-{m.id}.csv"
        beat.progress(0.05, "parse")
        try:
            aircraft = aircraft_from_bytes(ac_bytes, f"aircraft {aircraft_row.id}")
            maneuver = maneuver_from_bytes(data, filename, name, aircraft)
            aircraft = maneuver_aircraft(maneuver, aircraft, filename)  # its own mass properties, if it gives any
        except (AircraftError, LogError) as e:
            raise JobFailed(str(e)) from None
        beat.progress(0.1, "filter and smoother")
        try:
            sh = estimate(maneuver, aircraft, tuning_for(aircraft))
        except EstimationError as e:
            raise JobFailed(str(e)) from None
        beat.check()
        beat.progress(0.9, "coefficients")
        try:
            coefs = None if sh.health.diverged else coefficient_history(sh, aircraft)
        except ThrustError as e:
            raise JobFailed(str(e)) from None
        row = estimation_row(job.maneuver_id, job.id, sh, coefs)  # formatted before the write lock is taken
        beat.stop()

        def write(s: Session) -> None:  # (a rollback expunges ``row``, so a retry adds it again)
            s.execute(delete(ManeuverResult).where(ManeuverResult.maneuver_id == job.maneuver_id))
            s.add(row)

        self._commit_results(job.id, write)

    def _model(self, job: Job, beat: "_Heartbeat") -> None:
        with self.sessions() as s:
            model = s.get(ModelRow, job.model_id)
            campaign = s.get(Campaign, model.campaign_id)
            aircraft_row = s.get(AircraftRow, campaign.aircraft_id)
            ac_bytes = load_blob(s, aircraft_row.sha256)
            mans = s.execute(select(ManeuverRow).where(ManeuverRow.campaign_id == campaign.id)
                             .order_by(ManeuverRow.id)).scalars().all()
            pending = s.execute(select(Job.id).where(Job.kind == JobKind.estimate.value,
                                                     Job.maneuver_id.in_([m.id for m in mans]),
                                                     Job.state.in_([JobState.queued.value, JobState.running.value]))
                                ).scalars().all()
            if pending:
                raise _Wait(f"waiting for {len(pending)} estimation job(s) of campaign {campaign.id}")
            done = {r.maneuver_id: r for r in s.execute(select(ManeuverResult).where(
                ManeuverResult.maneuver_id.in_([m.id for m in mans]))).scalars()}
            use = [m for m in mans if m.id in done and not done[m.id].diverged]
            # the others, and why: the filter diverged, or the estimation failed (its last job's error)
            errors = {j.maneuver_id: j.error for j in s.execute(select(Job).where(
                Job.kind == JobKind.estimate.value, Job.maneuver_id.in_([m.id for m in mans if m.id not in done]))
                .order_by(Job.id)).scalars()}
            left_out = [(m.id, m.name, f"diverged when estimated: {done[m.id].health}" if m.id in done
                         else f"not estimated: {errors.get(m.id) or 'no estimation result'}")
                        for m in mans if m not in use]
            inputs = [(m.id, m.name, m.filename or f"maneuver-{m.id}.csv", load_blob(s, m.sha256)) for m in use]
            holdout = json.loads(model.holdout)
            options = json.loads(model.options)
            wants_diagnosis = bool(model.diagnose)
        if not inputs:
            raise JobFailed(f"campaign {campaign.id} has no estimated maneuver to model "
                            f"({len(mans)} uploaded; see their estimation jobs)")
        aircraft = aircraft_from_bytes(ac_bytes, f"aircraft {aircraft_row.id}")
        names = [n for _, n, _, _ in inputs]
        missing = [h for h in holdout if h not in names]
        if missing:
            raise JobFailed(f"holdout {', '.join(missing)}: not an estimated maneuver of campaign {campaign.id} "
                            f"(estimated: {', '.join(names)})")
        try:
            maneuvers = [maneuver_from_bytes(b, fn, n, aircraft) for _, n, fn, b in inputs]
            config = RegressionConfig(**options)
        except (LogError, TypeError, ValueError) as e:
            raise JobFailed(str(e)) from None
        # progress steps: estimate, coefficients and validate per maneuver, the model, each hypothesis tested
        total = 3 * len(maneuvers) + 1 + (len(DiagnosisConfig().hypotheses) if wants_diagnosis else 0)
        steps = [0]

        def progress(stage: str, name: str, done: int, of: int) -> None:
            steps[0] += 1
            beat.progress(min(0.95, steps[0] / total), f"{stage} {name}")
            beat.check()

        try:
            result = run(maneuvers, aircraft, holdout, config=config, progress=progress)
        except RunError as e:
            raise JobFailed(str(e)) from None
        diagnosis = None
        if wants_diagnosis:
            diagnosis = diagnose(result, progress=progress)
        beat.progress(0.97, "report")
        beat.check()
        report = report_html(result, diagnosis)
        beat.stop()

        def write(s: Session) -> None:
            model = s.get(ModelRow, job.model_id)
            old = s.execute(select(FitRow.id).where(FitRow.model_id == model.id)).scalars().all()
            if old:
                s.execute(delete(TermRow).where(TermRow.fit_id.in_(old)))
                s.execute(delete(FitRow).where(FitRow.model_id == model.id))
            model.maneuver_ids = json.dumps([i for i, _, _, _ in inputs])
            model.maneuver_status = dumps(maneuver_status(result, [(i, n) for i, n, _, _ in inputs], left_out))
            model.diagnosis_json = None if diagnosis is None else dumps(diagnosis.to_dict())
            model.report_html = report
            rows = model_rows(model, result)
            for fit, _ in rows:
                s.add(fit)
            s.flush()
            for fit, terms in rows:
                for t in terms:
                    t.fit_id = fit.id
                    s.add(t)

        self._commit_results(job.id, write)

    def _commit_results(self, job_id: int, write: Callable[[Session], None]) -> None:
        """Mark the job succeeded and ``write`` its results in one transaction, and commit.

        A database busy past its timeout (another process holding the write lock) is tried again, after pauses
        of 0.1 s doubling to 1 s, for up to one lease from the first refusal: results that took minutes to
        compute are not thrown away, nor an attempt used, for a lock held a while.  Past that the error goes up
        and the job is left to its lease (``_run_job``).  :class:`queue.LeaseLost` is never retried.
        """
        deadline, pause = None, 0.1
        while True:
            with self.sessions() as s:
                try:
                    queue.finish(s, job_id, self.worker_id)
                    write(s)
                    s.commit()
                    return
                except BaseException as e:
                    s.rollback()
                    if not database_busy(e):
                        raise
                    now = time.monotonic()
                    deadline = now + self.settings.lease_seconds if deadline is None else deadline
                    if now + pause > deadline:
                        raise
                    log.warning("job %s: its results wait for the database (%s); trying again in %.1f s",
                                job_id, error_line(e), pause)
            time.sleep(pause)
            pause = min(2 * pause, 1.0)


class _Heartbeat:
    """Renews a running job's lease from a thread; carries the job's progress to the database with it."""

    def __init__(self, worker: Worker, job_id: int):
        self.worker, self.job_id = worker, job_id
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._progress: tuple[float, str] | None = None
        self.lost = False
        self._thread = threading.Thread(target=self._loop, name=f"lease-{job_id}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join()

    def progress(self, fraction: float, stage: str) -> None:
        with self._lock:
            self._progress = (fraction, stage)

    def check(self) -> None:
        if self.lost:
            raise _Abandon()

    def _loop(self) -> None:
        # renew at most every second (and at least three times per lease), sending the latest progress
        period = min(self.worker.settings.lease_seconds / 3.0, 1.0)
        while not self._stop.is_set():
            with self._lock:
                fraction, stage = self._progress or (None, None)
            try:
                with self.worker.sessions() as s:
                    queue.renew(s, self.job_id, self.worker.worker_id, self.worker.settings.lease_seconds,
                                fraction, stage)
            except queue.LeaseLost:
                self.lost = True
                return
            except Exception:
                log.exception("job %s: lease renewal failed (will retry)", self.job_id)
            if self._stop.wait(period):
                return
