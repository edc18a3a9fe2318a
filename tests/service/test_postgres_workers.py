"""`ebm serve` and two `ebm worker` processes against one PostgreSQL database (issue 9).

The queue is shared: both workers take jobs, every job runs to completion once, and when one worker is
killed mid-job, the other finishes that job after its lease expires.
"""
from __future__ import annotations

import time

import pytest

from ebm.flighttest import simulate_campaign
from ebm.io import format_maneuver_log

from .live import Server, WorkerProcess, prepare, wait_all_done


@pytest.fixture(scope="module")
def campaign():
    return simulate_campaign(n_maneuvers=8, seed=3)


@pytest.fixture
def cluster(tmp_path, postgres_url):
    """A server without its embedded worker, and two worker processes, all on one PostgreSQL database."""
    server = Server(tmp_path / "data", lease_seconds=3.0, database_url=postgres_url, worker=False)
    workers = []
    try:
        admin = server.token("admin")  # migrates the database before anything runs on it
        server.start()
        workers = [WorkerProcess(server.env, tmp_path / f"worker-{i}.log") for i in range(2)]
        yield server, workers, {"Authorization": f"Bearer {admin}"}
    finally:
        for w in workers:
            w.stop()
        server.stop()


def _upload_all(c, cid, campaign):
    for m in campaign.maneuvers:
        r = c.post(f"/campaigns/{cid}/maneuvers", files={"file": (m.log.name + ".csv", format_maneuver_log(m.log).encode())})
        assert r.status_code == 202, r.text


def _events(c, jobs):
    return {j["id"]: c.get(f"/jobs/{j['id']}").json()["events"] for j in jobs}


def test_two_workers_share_the_queue_and_run_each_job_once(cluster, campaign):
    server, workers, headers = cluster
    c, cid = prepare(server, campaign, headers)
    _upload_all(c, cid, campaign)
    jobs = wait_all_done(c, cid)
    assert len(jobs) == len(campaign.maneuvers)
    assert all(j["state"] == "succeeded" for j in jobs), [(j["id"], j["state"], j["error"]) for j in jobs]
    events = _events(c, jobs)
    for job_id, ev in events.items():
        names = [e["event"] for e in ev]
        assert names.count("succeeded") == 1 and names.count("claimed") == 1, (job_id, names)
    by = {e["worker_id"] for ev in events.values() for e in ev if e["event"] == "succeeded"}
    assert by == {w.worker_id for w in workers}, by  # both took jobs
    maneuvers = c.get(f"/campaigns/{cid}").json()["maneuvers"]
    assert len(maneuvers) == len(campaign.maneuvers) and all(m["state"] == "succeeded" for m in maneuvers), maneuvers
    assert all(m["diverged"] is False for m in maneuvers), maneuvers  # results stored, once each


def test_a_killed_workers_job_is_finished_by_the_other_after_its_lease(cluster, campaign):
    server, (a, b), headers = cluster
    c, cid = prepare(server, campaign, headers)
    _upload_all(c, cid, campaign)
    deadline = time.monotonic() + 120
    victim = None
    while victim is None:  # a job that worker a is running
        assert time.monotonic() < deadline, "worker a never ran a job"
        for j in c.get(f"/campaigns/{cid}").json()["jobs"]:
            if j["state"] == "running" and j["worker_id"] == a.worker_id:
                victim = j["id"]
                break
        else:
            time.sleep(0.02)
    a.kill9()
    jobs = wait_all_done(c, cid)
    assert all(j["state"] == "succeeded" for j in jobs), [(j["id"], j["state"], j["error"]) for j in jobs]
    events = _events(c, jobs)
    names = [(e["event"], e["worker_id"]) for e in events[victim]]
    assert ("claimed", a.worker_id) in names and ("requeued", a.worker_id) in names, names
    assert names[-1] == ("succeeded", b.worker_id), names
    assert all([e["event"] for e in ev].count("succeeded") == 1 for ev in events.values()), events
