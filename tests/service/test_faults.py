"""Faults against live ``ebm serve`` / ``ebm worker`` processes (issue 10, item 4).

A worker SIGKILLed mid-job (SQLite), the server SIGKILLed mid-upload and right after uploads were accepted,
and a database made busy by a second process holding its write lock (SQLite; PostgreSQL: a table lock).
Afterwards every accepted upload is stored with its SHA-256 verified, every job ended ``succeeded`` (or
``failed`` with a reason), no job is left ``running``, and the SQLite file passes its integrity checks.
"""
from __future__ import annotations

import json
import logging
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.exc import OperationalError

from ebm.aircraft import aircraft_to_dict
from ebm.flighttest import simulate_campaign
from ebm.io import format_maneuver_log
from service import queue
from service.app import create_app
from service.auth import create_token
from service.db import database_busy, make_engine, make_sessionmaker, migrate
from service.models import AircraftRow, Blob, Job, JobEvent, JobState, ManeuverResult, ManeuverRow, Role
from service.settings import Settings
from service.storage import load_blob, sha256_hex
from service.worker import Worker

from .live import Server, WorkerProcess, prepare, wait_all_done

SQLITE_FILES = {"ebm.sqlite3", "ebm.sqlite3-wal", "ebm.sqlite3-shm"}


@pytest.fixture(scope="module")
def logs():
    """Eight short maneuver logs, (file name, bytes), each distinct."""
    campaign = simulate_campaign(n_maneuvers=8, seed=1, maneuver_seconds=5.0)
    return campaign, [(m.log.name + ".csv", format_maneuver_log(m.log).encode()) for m in campaign.maneuvers]


@pytest.fixture
def procs():
    """Servers and workers a test starts; all stopped afterwards, whatever happened."""
    started = []
    yield started
    for p in reversed(started):
        p.stop()


def _bearer(token: str) -> dict:
    return {"Authorization": f"Bearer {token}"}


def _upload(c: httpx.Client, cid: int, item) -> httpx.Response:
    return c.post(f"/campaigns/{cid}/maneuvers", files={"file": item})


def _events(c: httpx.Client, job_id: int) -> list[tuple[str, str | None]]:
    return [(e["event"], e["worker_id"]) for e in c.get(f"/jobs/{job_id}").json()["events"]]


@contextmanager
def _database(data_dir: Path, database_url: str = ""):
    """Sessions on the service's database, as the service opens it (``service.db``)."""
    engine = make_engine(Settings(data_dir=data_dir, database_url=database_url))
    try:
        yield make_sessionmaker(engine)
    finally:
        engine.dispose()


def _sqlite_checks(data_dir: Path) -> None:
    con = sqlite3.connect(data_dir / "ebm.sqlite3")
    try:
        assert con.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        assert con.execute("PRAGMA foreign_key_check").fetchall() == []
    finally:
        con.close()


def _check_store(data_dir: Path, cid: int, accepted: dict[int, str], sent: dict[str, bytes],
                 absent: tuple[str, ...] = (), database_url: str = "", unanswered: tuple[str, ...] = ()) -> None:
    """Every accepted upload (maneuver id -> sha256) is a maneuver of the campaign whose stored bytes hash to
    what was sent; every blob is whole (its bytes hash to its key) and the aircraft's or a maneuver's (no
    orphan), except the bytes of ``unanswered`` uploads, which the service stores before anything else (a kill
    may fall between; an unanswered upload may equally have been committed whole, its answer lost in the
    kill); ``absent`` are not stored at all; every maneuver has exactly one estimation job."""
    with _database(data_dir, database_url) as sessions, sessions() as s:
        mans = {m.id: m.sha256 for m in s.execute(select(ManeuverRow).where(ManeuverRow.campaign_id == cid)).scalars()}
        for mid, digest in accepted.items():
            assert mans.get(mid) == digest, (mid, digest, mans)
            stored = load_blob(s, digest)
            assert sha256_hex(stored) == digest and stored == sent[digest], mid
        blobs = dict(s.execute(select(Blob.sha256, Blob.size)).all())
        for digest, size in blobs.items():
            assert size == len(load_blob(s, digest)) and sha256_hex(load_blob(s, digest)) == digest, digest
        aircraft = set(s.execute(select(AircraftRow.sha256)).scalars())
        referred = aircraft | set(mans.values())
        assert referred <= set(blobs), ("a maneuver or aircraft without its bytes", referred - set(blobs))
        assert set(blobs) - referred <= set(unanswered), ("a blob nothing refers to", set(blobs) - referred)
        for digest in absent:
            assert digest not in blobs
        per = dict(s.execute(select(Job.maneuver_id, func.count()).where(Job.maneuver_id.in_(list(mans)))
                             .group_by(Job.maneuver_id)).all())
        assert per == {mid: 1 for mid in mans}, per  # a maneuver row is committed with its job, never without


def _check_settled(c: httpx.Client, cid: int, data_dir: Path, database_url: str = "") -> list[dict]:
    """Every job of the campaign ended succeeded, its events agree with its attempts; each maneuver has
    exactly one result; no job anywhere is left running or queued."""
    jobs = c.get(f"/campaigns/{cid}").json()["jobs"]
    assert jobs and all(j["state"] == JobState.succeeded.value for j in jobs), \
        [(j["id"], j["state"], j["error"]) for j in jobs]
    for j in jobs:
        names = [e for e, _ in _events(c, j["id"])]
        assert names[0] == "queued" and names[-1] == "succeeded" and names.count("succeeded") == 1, (j["id"], names)
        # every claim used an attempt, except those given back while waiting on other jobs
        assert names.count("claimed") - names.count("released") == j["attempts"], (j["id"], names, j["attempts"])
    with _database(data_dir, database_url) as sessions, sessions() as s:
        mans = set(s.execute(select(ManeuverRow.id).where(ManeuverRow.campaign_id == cid)).scalars())
        results = dict(s.execute(select(ManeuverResult.maneuver_id, func.count())
                                 .where(ManeuverResult.maneuver_id.in_(list(mans)))
                                 .group_by(ManeuverResult.maneuver_id)).all())
        assert results == {m: 1 for m in mans}, results
        unfinished = s.execute(select(Job.id, Job.state).where(
            Job.state.in_([JobState.running.value, JobState.queued.value]))).all()
        assert unfinished == [], unfinished
    return jobs


def _wait_model_running(c: httpx.Client, cid: int, worker_id: str | None, timeout: float = 90) -> int:
    """The model job's id once it runs (every estimate done, so it is computing, not waiting on them)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        jobs = c.get(f"/campaigns/{cid}").json()["jobs"]
        est = [j for j in jobs if j["kind"] == "estimate"]
        for j in jobs:
            if (j["kind"] == "model" and j["state"] == "running" and (worker_id is None or j["worker_id"] == worker_id)
                    and est and all(e["state"] == "succeeded" for e in est)):
                return j["id"]
        time.sleep(0.02)
    raise AssertionError(f"the model job never ran: {[(j['id'], j['kind'], j['state']) for j in jobs]}")


# --- a second process holding the database's write lock ------------------------------------------------------

_SQLITE_LOCKER = """
import sqlite3, sys, time
con = sqlite3.connect(sys.argv[1], isolation_level=None, timeout=60)
print("ready", flush=True)
sys.stdin.readline()
con.execute("BEGIN IMMEDIATE")   # the write lock (under WAL, EXCLUSIVE is the same lock)
con.execute("UPDATE tokens SET label = label")  # a pending write, as a real writer would have
print("locked", flush=True)
time.sleep(float(sys.argv[2]))
con.execute("ROLLBACK")
print("released", flush=True)
"""

_POSTGRES_LOCKER = """
import sys, time
import psycopg
with psycopg.connect(sys.argv[1]) as con:
    print("ready", flush=True)
    sys.stdin.readline()
    con.execute("LOCK TABLE blobs, maneuvers, jobs IN ACCESS EXCLUSIVE MODE")
    print("locked", flush=True)
    time.sleep(float(sys.argv[2]))
    con.rollback()
    print("released", flush=True)
"""


class HeldLock:
    """A python process that takes the database's write lock (at once, or when :meth:`take` says so), holds
    it ``seconds``, and lets it go."""

    def __init__(self, target: str, seconds: float, postgres: bool = False, take: bool = True):
        self.proc = subprocess.Popen([sys.executable, "-c", _POSTGRES_LOCKER if postgres else _SQLITE_LOCKER,
                                      target, str(seconds)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.seconds = seconds
        self.t0 = None
        line = self.proc.stdout.readline().strip()
        assert line == "ready", f"the lock holder said {line!r}"
        if take:
            self.take()

    def take(self) -> None:
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline().strip()
        assert line == "locked", f"the lock holder said {line!r}"
        self.t0 = time.monotonic()

    def held(self) -> bool:
        return self.proc.poll() is None and time.monotonic() - self.t0 < self.seconds

    def wait(self) -> None:
        assert self.proc.stdout.readline().strip() == "released"
        assert self.proc.wait(timeout=30) == 0

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def _busy_or_ok(r: httpx.Response) -> bool:
    """A request under a busy database: it succeeded, or failed cleanly with a 503 that says so."""
    if r.is_success:
        return True
    body = r.json()
    assert r.status_code == 503, (r.status_code, r.text)
    assert set(body) >= {"message", "status"} and body["status"] == 503, body
    assert "busy" in body["message"], body
    return False


# --- 1. a worker SIGKILLed mid-job ---------------------------------------------------------------------------

def _server_and_worker(tmp_path: Path, procs, logs, worker_log: str, **env):
    """``ebm serve --no-worker`` (with the extra environment ``env``) and one ``ebm worker`` process on a new
    data folder, with a campaign made: (data folder, server, worker, client, campaign id, files)."""
    data = tmp_path / "data"
    server = Server(data, lease_seconds=3.0, worker=False)
    server.env.update(env)
    procs.append(server)
    admin = server.token("admin")
    server.start()
    worker = WorkerProcess(server.env, tmp_path / worker_log)
    procs.append(worker)
    campaign, files = logs
    c, cid = prepare(server, campaign, _bearer(admin))
    return data, server, worker, c, cid, files


def test_worker_sigkilled_mid_job_its_job_is_requeued_and_finished_by_a_new_worker(tmp_path, logs, procs):
    data, server, a, c, cid, files = _server_and_worker(tmp_path, procs, logs, "worker-a.log")
    accepted = {}  # maneuver id -> the SHA-256 of what was sent, as the client saw it accepted
    for item in files[:3]:
        r = _upload(c, cid, item)
        assert r.status_code == 202, r.text
        accepted[r.json()["maneuver_id"]] = sha256_hex(item[1])
    # a model job runs for seconds (its report draws figures): long enough to be caught running
    model = c.post(f"/campaigns/{cid}/models", json={})
    assert model.status_code == 202, model.text
    victim = _wait_model_running(c, cid, a.worker_id)
    a.kill9()
    assert c.get(f"/jobs/{victim}").json()["state"] == "running"  # killed mid-job: nothing finished it
    b = WorkerProcess(server.env, tmp_path / "worker-b.log")
    procs.append(b)
    wait_all_done(c, cid, timeout=90)
    jobs = _check_settled(c, cid, data)
    assert len(jobs) == 4
    ev = _events(c, victim)
    assert ("claimed", a.worker_id) in ev, ev
    i = ev.index(("requeued", a.worker_id))  # after a's lease expired, not before
    assert ev[i + 1:] == [("claimed", b.worker_id), ("succeeded", b.worker_id)], ev
    assert ("succeeded", a.worker_id) not in ev
    fits = c.get(f"/models/{model.json()['model_id']}/coefficients?coefficient=Cm").json()["fits"]
    assert fits
    assert b.proc.poll() is None
    assert {m["id"] for m in c.get(f"/campaigns/{cid}").json()["maneuvers"]} == set(accepted)
    _check_store(data, cid, accepted, {sha256_hex(d): d for _, d in files})
    b.stop()
    server.stop()
    _sqlite_checks(data)


# --- 2. the server SIGKILLed mid-upload and right after uploads were accepted ---------------------------------

def _partial_upload(server: Server, cid: int, token: str, content: bytes, fraction: float) -> socket.socket:
    """Start a multipart upload of ``content`` on a raw socket and send only ``fraction`` of its body."""
    boundary = "ebm-fault-boundary"
    body = (f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="half.csv"\r\n'
            f'Content-Type: text/csv\r\n\r\n').encode() + content + f"\r\n--{boundary}--\r\n".encode()
    head = (f"POST /api/v1/campaigns/{cid}/maneuvers HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
            f"Authorization: Bearer {token}\r\nContent-Type: multipart/form-data; boundary={boundary}\r\n"
            f"Content-Length: {len(body)}\r\n\r\n").encode()
    sock = socket.create_connection(("127.0.0.1", server.port), timeout=10)
    sock.sendall(head)
    part = body[:int(len(body) * fraction)]
    for k in range(0, len(part), 256 * 1024):  # slowly: the server reads (and spools) what came so far
        sock.sendall(part[k:k + 256 * 1024])
        time.sleep(0.02)
    return sock


def test_server_sigkilled_mid_upload_and_after_accepting_keeps_exactly_the_accepted_uploads(tmp_path, logs, procs):
    data = tmp_path / "data"
    spool = tmp_path / "tmp"  # the server's TMPDIR: where large multipart parts are spooled
    spool.mkdir()
    server = Server(data, lease_seconds=3.0)
    server.env["TMPDIR"] = str(spool)
    procs.append(server)
    admin = server.token("admin")
    server.start()
    campaign, files = logs
    c, cid = prepare(server, campaign, _bearer(admin))
    sent = {sha256_hex(d): d for _, d in files}
    accepted: dict[int, str] = {}
    for item in files[:2]:
        r = _upload(c, cid, item)
        assert r.status_code == 202, r.text
        accepted[r.json()["maneuver_id"]] = r.json()["sha256"]
        assert r.json()["sha256"] == sha256_hex(item[1])
    # a 3 MB body (larger than the 1 MB multipart keeps in memory), 60 % of it sent when the server dies
    half = files[2][1] + b"# padding\n" * 300_000
    sock = _partial_upload(server, cid, admin, half, 0.6)
    time.sleep(0.5)
    server.kill9()
    sock.close()

    server.start()
    c = httpx.Client(base_url=server.url, headers=_bearer(admin), timeout=60)
    _check_store(data, cid, accepted, sent, absent=(sha256_hex(half),))

    # several uploads at once; the server is killed the moment the first is accepted
    pending = files[2:]
    first = threading.Event()

    def send(item):
        try:
            with httpx.Client(base_url=server.url, headers=_bearer(admin), timeout=30) as h:
                r = _upload(h, cid, item)
        except httpx.HTTPError as e:
            return item, None, repr(e)
        if r.is_success:
            first.set()
        return item, r.status_code, r.json()

    with ThreadPoolExecutor(max_workers=len(pending)) as pool:
        futures = [pool.submit(send, item) for item in pending]
        assert first.wait(30), [f.result() for f in futures if f.done()]
        server.kill9()
        answers = [f.result() for f in futures]
    for item, code, body in answers:
        if code is not None and 200 <= code < 300:
            assert body["sha256"] == sha256_hex(item[1]), body
            accepted[body["maneuver_id"]] = body["sha256"]
    assert len(accepted) >= 3, answers

    server.start()
    c = httpx.Client(base_url=server.url, headers=_bearer(admin), timeout=60)
    unanswered = tuple(sha256_hex(item[1]) for item, code, _ in answers if code is None)
    _check_store(data, cid, accepted, sent, absent=(sha256_hex(half),), unanswered=unanswered)
    # send again what was not acknowledged: each lands once (200 where the killed server had kept it)
    for item, code, _ in answers:
        if code is None or not 200 <= code < 300:
            r = _upload(c, cid, item)
            assert r.status_code in (200, 202), r.text
            accepted[r.json()["maneuver_id"]] = r.json()["sha256"]
    assert len(accepted) == len(files)
    wait_all_done(c, cid, timeout=60)  # jobs the killed servers left queued or running finish after the restart
    _check_settled(c, cid, data)
    _check_store(data, cid, accepted, sent, absent=(sha256_hex(half),))
    server.stop()
    _sqlite_checks(data)
    assert {p.name for p in data.iterdir()} <= SQLITE_FILES, sorted(p.name for p in data.iterdir())
    assert list(spool.iterdir()) == []  # no spooled upload left behind by the killed servers


# --- 3. a busy database ---------------------------------------------------------------------------------------

BUSY_MS = 2000  # EBM_SQLITE_BUSY_TIMEOUT_MS of these tests (the default, 30 s, is too long to wait out here)


def _timed(fn, *args):
    t = time.monotonic()
    r = fn(*args)
    return r, time.monotonic() - t


def test_busy_sqlite_requests_wait_or_get_503_and_nothing_is_lost(tmp_path, logs, procs):
    data = tmp_path / "data"
    server = Server(data, lease_seconds=3.0)
    server.env["EBM_SQLITE_BUSY_TIMEOUT_MS"] = str(BUSY_MS)
    procs.append(server)
    admin = server.token("admin")
    server.start()
    campaign, files = logs
    c, cid = prepare(server, campaign, _bearer(admin))
    db = str(data / "ebm.sqlite3")
    sent = {sha256_hex(d): d for _, d in files}
    accepted: dict[int, str] = {}

    # a lock shorter than the busy timeout: writes wait for it and succeed; reads do not wait (WAL)
    lock = HeldLock(db, BUSY_MS / 2000)
    procs.append(lock)
    with ThreadPoolExecutor(max_workers=2) as pool:
        up = pool.submit(_timed, _upload, c, cid, files[0])
        got = c.get(f"/campaigns/{cid}")
        assert got.status_code == 200 and lock.held(), got.text  # answered while the lock is held
        assert c.get("/health").status_code == 200
        r, waited = up.result()
    lock.wait()
    assert r.status_code == 202, r.text
    assert waited > 0.3 * BUSY_MS / 2000, waited  # it waited for the lock
    accepted[r.json()["maneuver_id"]] = r.json()["sha256"]

    # a lock longer than the busy timeout: writes fail cleanly with a 503 (never a 500), reads still work
    lock = HeldLock(db, 2 * BUSY_MS / 1000)
    procs.append(lock)
    with ThreadPoolExecutor(max_workers=4) as pool:
        ups = [pool.submit(_upload, c, cid, item) for item in files[1:4]]
        model = pool.submit(c.post, f"/campaigns/{cid}/models", json={})
        assert c.get(f"/campaigns/{cid}").status_code == 200 and lock.held()
        answers = [f.result() for f in ups]
        model = model.result()
    lock.wait()
    busy = [not _busy_or_ok(r) for r in answers]
    assert any(busy), [r.status_code for r in answers]  # the lock outlasted the busy timeout
    assert answers[busy.index(True)].headers.get("retry-after"), answers[busy.index(True)].headers
    _busy_or_ok(model)
    for item, r in zip(files[1:4], answers):
        if r.is_success:
            accepted[r.json()["maneuver_id"]] = r.json()["sha256"]
        else:  # the client's retry after the database is free again
            r = _upload(c, cid, item)
            assert r.status_code in (200, 202), r.text  # 200: a busy write had stored it after all
            accepted[r.json()["maneuver_id"]] = r.json()["sha256"]
    _check_store(data, cid, accepted, sent)
    wait_all_done(c, cid, timeout=60)
    _check_settled(c, cid, data)
    assert server.proc.poll() is None
    server.stop()
    _sqlite_checks(data)


def test_worker_survives_a_busy_sqlite_database_and_its_jobs_succeed(tmp_path, logs, procs):
    data, server, w, c, cid, files = _server_and_worker(tmp_path, procs, logs, "worker.log",
                                                        EBM_SQLITE_BUSY_TIMEOUT_MS=str(BUSY_MS))
    for item in files[:3]:
        assert _upload(c, cid, item).status_code == 202
    model = c.post(f"/campaigns/{cid}/models", json={})
    assert model.status_code == 202, model.text
    # the lock outlasts the busy timeout and the lease; taken while the model job draws its report (seconds),
    # it is held past the job's commit of its results: the heartbeat, that commit and the worker's next claims
    # all find the database locked
    lock = HeldLock(str(data / "ebm.sqlite3"), 2.75 * BUSY_MS / 1000, take=False)
    procs.append(lock)
    job = _wait_model_running(c, cid, w.worker_id)
    deadline = time.monotonic() + 60
    while c.get(f"/jobs/{job}").json()["stage"] != "report":
        assert time.monotonic() < deadline and c.get(f"/jobs/{job}").json()["state"] == "running"
        time.sleep(0.02)
    lock.take()
    lock.wait()
    wait_all_done(c, cid, timeout=60)
    assert w.proc.poll() is None, w.log.read_text()
    assert "database is locked" in w.log.read_text()  # the lock did get in the worker's way
    _check_settled(c, cid, data)
    assert "failed" not in [e for e, _ in _events(c, job)]
    # and it goes on working
    r = _upload(c, cid, files[3])
    assert r.status_code == 202, r.text
    wait_all_done(c, cid, timeout=60)
    _check_settled(c, cid, data)
    assert w.proc.poll() is None
    assert c.get(f"/models/{model.json()['model_id']}/coefficients?coefficient=Cm").json()["fits"]
    w.stop()
    server.stop()
    _sqlite_checks(data)


@pytest.mark.parametrize("lock_s, retried", [(1.6, True), (4.0, False)], ids=["waited-out", "left-to-the-lease"])
def test_results_commit_finding_the_database_locked_does_not_fail_the_job(tmp_path, logs, monkeypatch, caplog,
                                                                           lock_s, retried):
    """In process, the timing pinned: the lock is taken just as the worker commits a job's results (busy
    timeout 1 s, lease 1 s).  The commit fails with "database is locked"; the job must never then be failed
    for good.  Held 1.6 s, the lock is waited out: the second try (at 1.1 s, waiting up to 2.1 s) commits, with
    the one attempt.  Held 4 s, past the tries of one lease (refused at 1 s and 2.1 s), the job is left to its
    lease: it runs again after it and succeeds, with a second attempt."""
    settings = Settings(data_dir=tmp_path / "data", lease_seconds=1.0, max_attempts=3, poll_seconds=0.05,
                        sqlite_busy_timeout_ms=1000)
    engine = make_engine(settings)
    migrate(engine)
    sessions = make_sessionmaker(engine)
    try:
        with sessions() as s:
            token = create_token(s, Role.admin, "faults")
        campaign, files = logs
        with TestClient(create_app(settings, embedded_worker=False)) as tc:
            tc.headers.update(_bearer(token))
            ac = tc.post("/api/v1/aircraft", content=json.dumps(aircraft_to_dict(campaign.aircraft)))
            cid = tc.post("/api/v1/campaigns", json={"name": "c", "aircraft_id": ac.json()["id"]}).json()["id"]
            up = tc.post(f"/api/v1/campaigns/{cid}/maneuvers", files={"file": files[0]})
            assert up.status_code == 202, up.text
        job_id, mid = up.json()["job_id"], up.json()["maneuver_id"]
        lock = HeldLock(settings.database_url.split("///", 1)[1], lock_s, take=False)
        tries = []
        try:
            finish = queue.finish

            def finish_under_lock(*args, **kwargs):
                tries.append(time.monotonic())
                if lock.t0 is None:
                    lock.take()
                return finish(*args, **kwargs)

            monkeypatch.setattr(queue, "finish", finish_under_lock)
            w = Worker(settings, sessions, worker_id="w")
            with caplog.at_level(logging.WARNING, logger="ebm.worker"):
                assert w.run_once()
            lock.wait()
        finally:
            lock.stop()
        assert "its results wait for the database" in caplog.text, caplog.text
        assert len(tries) >= 2  # the commit was tried again, not given up at the first refusal
        with sessions() as s:
            job = s.get(Job, job_id)
            assert job.state != JobState.failed.value, job.error
            if not retried:
                assert job.state == JobState.running.value, job.state
                assert s.get(ManeuverResult, mid) is None  # the failed commits left nothing
                assert tries[-1] - tries[0] < lock_s  # given up while the lock was still held
        if not retried:
            time.sleep(settings.lease_seconds + 0.1)
            assert w.drain() == 1
        with sessions() as s:
            job = s.get(Job, job_id)
            assert job.state == JobState.succeeded.value and job.attempts == (1 if retried else 2), \
                (job.state, job.error)
            events = [e.event for e in s.execute(select(JobEvent).where(JobEvent.job_id == job_id)
                                                 .order_by(JobEvent.id)).scalars()]
            assert events == (["queued", "claimed", "succeeded"] if retried else
                              ["queued", "claimed", "requeued", "claimed", "succeeded"]), events
            result = s.get(ManeuverResult, mid)
            assert result is not None and not result.diverged and result.smoothed_csv
    finally:
        engine.dispose()
    _sqlite_checks(settings.data_dir)


def test_database_busy_tells_a_held_lock_from_other_operational_errors(tmp_path):
    """What the API answers 503 to (and the worker retries) is a lock, not every OperationalError: a schema
    error ("no such column") stays a bug (500, a failed job)."""
    settings = Settings(data_dir=tmp_path / "data", sqlite_busy_timeout_ms=0)
    engine = make_engine(settings)
    migrate(engine)
    lock = HeldLock(settings.database_url.split("///", 1)[1], 5.0)
    try:
        with pytest.raises(OperationalError) as locked, engine.begin() as conn:
            conn.exec_driver_sql("UPDATE tokens SET label = label")
        with pytest.raises(OperationalError) as schema, engine.connect() as conn:
            conn.execution_options(ebm_read_only=True).exec_driver_sql("SELECT no_such_column FROM tokens")
    finally:
        lock.stop()
        engine.dispose()
    assert database_busy(locked.value), locked.value
    assert not database_busy(schema.value), schema.value
    assert not database_busy(ValueError("database is locked"))


def test_busy_postgresql_requests_wait_for_a_table_lock_and_succeed(tmp_path, logs, procs, postgres_url):
    data = tmp_path / "data"
    server = Server(data, lease_seconds=3.0, database_url=postgres_url)
    procs.append(server)
    admin = server.token("admin")
    server.start()
    campaign, files = logs
    c, cid = prepare(server, campaign, _bearer(admin))
    first = _upload(c, cid, files[0])
    assert first.status_code == 202, first.text
    wait_all_done(c, cid, timeout=60)
    libpq = postgres_url.replace("postgresql+psycopg://", "postgresql://")
    lock = HeldLock(libpq, 3.0, postgres=True)
    procs.append(lock)
    with ThreadPoolExecutor(max_workers=4) as pool:
        ups = [pool.submit(_timed, _upload, c, cid, item) for item in files[1:3]]
        read = pool.submit(_timed, c.get, f"/campaigns/{cid}")
        health = c.get("/health")  # the queue's counts: jobs is locked too, so it waits as well
        answers = [f.result() for f in ups]
        read = read.result()
    lock.wait()
    assert health.status_code == 200, health.text
    for r, waited in [*answers, read]:
        assert r.status_code in (200, 202), r.text
        assert waited > 1.0, waited  # they waited for the lock, then went on
    # what the client saw accepted, with the hash of what it sent (not what the server says it stored)
    accepted = {first.json()["maneuver_id"]: sha256_hex(files[0][1])}
    accepted.update({r.json()["maneuver_id"]: sha256_hex(item[1]) for (r, _), item in zip(answers, files[1:3])})
    wait_all_done(c, cid, timeout=60)
    _check_settled(c, cid, data, postgres_url)
    assert {m["id"] for m in c.get(f"/campaigns/{cid}").json()["maneuvers"]} == set(accepted)
    _check_store(data, cid, accepted, {sha256_hex(d): d for _, d in files}, database_url=postgres_url)
    assert server.proc.poll() is None
