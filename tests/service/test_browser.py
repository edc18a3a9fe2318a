"""The dashboard in a real browser: Debian's Chromium, headless, driven by Playwright's Python package against
`ebm serve` on loopback.  Log in, upload a log, watch its job finish, start a model, open its grid, click a
subspace and see its table and its figure.  Skipped, with the reason printed, only where no Chromium is
installed (`.ci/run` installs Debian's package)."""
from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from ebm.aircraft import aircraft_to_dict
from ebm.flighttest import simulate_campaign
from ebm.io import write_maneuver_log

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
#: the flags the machine's closed network needs (no background fetches, no sandbox as root)
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def server(tmp_path):
    """`ebm serve` with an empty data folder: (base URL, admin token); stopped after the test."""
    env = {**os.environ, "EBM_DATA_DIR": str(tmp_path / "data"), "EBM_POLL_SECONDS": "0.1", "EBM_LEASE_SECONDS": "10"}
    ebm = [sys.executable, "-m", "ebm.cli"]
    token = subprocess.run([*ebm, "token", "create", "--role", "admin"], env=env, check=True, capture_output=True,
                           text=True).stdout.strip().splitlines()[-1]
    port = _free_port()
    log = open(tmp_path / "serve.log", "w")
    proc = subprocess.Popen([*ebm, "serve", "--host", "127.0.0.1", "--port", str(port)], env=env, stdout=log,
                            stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(200):
            try:
                if httpx.get(f"{base}/api/v1/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if proc.poll() is not None:
                raise RuntimeError(f"ebm serve exited: {(tmp_path / 'serve.log').read_text()}")
            time.sleep(0.1)
        yield base, token
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def test_log_in_upload_watch_model_and_open_a_subspace(server, tmp_path):
    if CHROMIUM is None:
        reason = "no Chromium on this machine (apt-get install -y chromium); the browser test cannot run"
        print(reason)
        pytest.skip(reason)
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright's Python package is not installed")
    base, token = server
    campaign = simulate_campaign(n_maneuvers=1, seed=5)
    log = write_maneuver_log(tmp_path / "doublet.csv", campaign.maneuvers[0].log)
    headers = {"Authorization": f"Bearer {token}"}
    ac = httpx.post(f"{base}/api/v1/aircraft", content=json.dumps(aircraft_to_dict(campaign.aircraft)),
                    headers=headers).json()["id"]
    cid = httpx.post(f"{base}/api/v1/campaigns", json={"name": "browser test", "aircraft_id": ac},
                     headers=headers).json()["id"]

    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        page.set_default_timeout(90_000)
        # a stranger is sent to the login page, and back where they were going after it
        page.goto(f"{base}/campaigns/{cid}")
        assert "/login" in page.url
        page.fill("#token", token)
        page.click("#login")
        page.wait_for_url(f"{base}/campaigns/{cid}")
        # upload from the page, then watch the estimation job finish (the page refreshes itself)
        page.set_input_files("#file", str(log))
        page.click("#upload")
        page.wait_for_selector("#notice")
        page.wait_for_selector("#maneuvers td.state-succeeded", timeout=120_000)
        # start a model and wait for its grid
        page.click("#start-model")
        page.wait_for_url(f"{base}/models/*")
        page.wait_for_selector("#grid a", timeout=180_000)
        cells = page.locator("#grid a")
        assert cells.count() > 0
        sid = cells.first.get_attribute("title")
        cells.first.click()
        page.wait_for_url(f"{base}/models/*/subspaces/{sid}")
        assert page.locator("table.fit").count() > 0 and "partial F" in page.inner_text("table.fit >> nth=0")
        page.wait_for_function("document.querySelector('#figure').complete && "
                               "document.querySelector('#figure').naturalWidth > 0")
        shot = Path(os.environ.get("EBM_SCREENSHOT_DIR", tmp_path)) / "dashboard-subspace.png"
        page.screenshot(path=str(shot), full_page=True)
        assert shot.stat().st_size > 10_000
        browser.close()
