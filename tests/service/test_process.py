"""`ebm serve` as a real process: SIGKILL while jobs run, then restart; twenty concurrent uploads (issue 5)."""
from __future__ import annotations

import json
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from ebm.flighttest import simulate_campaign
from ebm.io import format_maneuver_log
from service.storage import sha256_hex

from .live import EBM, Server, prepare, wait_all_done


@pytest.fixture(scope="module")
def campaign():
    return simulate_campaign(n_maneuvers=6, seed=2)


@pytest.fixture
def server(tmp_path):
    s = Server(tmp_path / "data")
    yield s
    s.stop()


def test_sigkill_while_jobs_run_then_restart_finishes_every_job_once(server, campaign):
    admin = server.token("admin")
    server.start()
    c, cid = prepare(server, campaign, {"Authorization": f"Bearer {admin}"})
    sent = {}
    for m in campaign.maneuvers:
        data = format_maneuver_log(m.log).encode()
        r = c.post(f"/campaigns/{cid}/maneuvers", files={"file": (m.log.name + ".csv", data)})
        assert r.status_code == 202, r.text
        sent[r.json()["maneuver_id"]] = sha256_hex(data)
    model = c.post(f"/campaigns/{cid}/models", json={})
    assert model.status_code == 202
    # kill the server while a job runs (the embedded worker is mid-estimation)
    deadline = time.monotonic() + 60
    while not any(j["state"] == "running" for j in c.get(f"/campaigns/{cid}").json()["jobs"]):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    server.kill9()
    server.start()
    jobs = wait_all_done(c, cid)
    assert all(j["state"] == "succeeded" for j in jobs), [(j["id"], j["state"], j["error"]) for j in jobs]
    events = {j["id"]: [e["event"] for e in c.get(f"/jobs/{j['id']}").json()["events"]] for j in jobs}
    assert all(ev.count("succeeded") == 1 for ev in events.values()), events
    assert any("requeued" in ev for ev in events.values()), events  # the killed job was taken up again
    camp = c.get(f"/campaigns/{cid}").json()
    assert {m["id"]: m["sha256"] for m in camp["maneuvers"]} == sent
    assert c.get(f"/models/{model.json()['model_id']}/coefficients?coefficient=Cm").json()["fits"]


def test_twenty_concurrent_uploads_all_accepted_and_processed(server, campaign):
    admin = server.token("admin")
    server.start()
    c, cid = prepare(server, campaign, {"Authorization": f"Bearer {admin}"})
    files = [(m.log.name + ".csv", format_maneuver_log(m.log).encode()) for m in campaign.maneuvers]
    batch = [files[i % len(files)] for i in range(20)]  # every log more than once: duplicates race too

    def send(item):
        with httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {admin}"}, timeout=120) as h:
            r = h.post(f"/campaigns/{cid}/maneuvers", files={"file": item})
            return r.status_code, r.json()

    with ThreadPoolExecutor(max_workers=20) as pool:
        answers = list(pool.map(send, batch))
    assert all(code in (200, 202) for code, _ in answers), answers
    assert sum(code == 202 for code, _ in answers) == len(files)
    assert len({a["maneuver_id"] for _, a in answers}) == len(files)
    jobs = wait_all_done(c, cid)
    assert len(jobs) == len(files) and all(j["state"] == "succeeded" for j in jobs), jobs


@pytest.mark.slow
def test_default_campaign_through_the_service_equals_ebm_run(server, tmp_path):
    """Issue 5 acceptance: `ebm simulate`'s default campaign uploaded to `ebm serve` and modelled gives the
    coefficient tables of `ebm run` on the same files."""
    sim = tmp_path / "sim"
    subprocess.run([EBM, "simulate", "--out", str(sim), "--quiet"], check=True)
    res = tmp_path / "res"
    subprocess.run([EBM, "run", "--aircraft", str(sim / "aircraft.json"), str(sim / "logs"), "--out", str(res),
                    "--no-figures", "--quiet"], check=True)
    expected = json.loads((res / "coefficients.json").read_text())
    admin = server.token("admin")
    server.start()
    c = httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {admin}"}, timeout=60)
    ac = c.post("/aircraft", content=(sim / "aircraft.json").read_bytes()).json()["id"]
    cid = c.post("/campaigns", json={"name": "default", "aircraft_id": ac}).json()["id"]
    logs = sorted((sim / "logs").glob("*.csv"))
    for p in logs:
        assert c.post(f"/campaigns/{cid}/maneuvers", files={"file": (p.name, p.read_bytes())}).status_code == 202
    model_id = c.post(f"/campaigns/{cid}/models", json={}).json()["model_id"]
    jobs = wait_all_done(c, cid, timeout=600)
    assert len(jobs) == len(logs) + 1 and all(j["state"] == "succeeded" for j in jobs)
    got = {(f["subspace"], f["coefficient"]): f for f in c.get(f"/models/{model_id}/coefficients").json()["fits"]}
    want = [(s["id"], k, f) for s in expected["subspaces"] for k, f in s["coefficients"].items()]
    assert len(got) == len(want)
    for sid, k, f in want:
        assert {x: got[(sid, k)][x] for x in f} == f, (sid, k)
