"""Live service processes for the tests: ``ebm serve`` and ``ebm worker`` on a free port, against the
SQLite file of a data folder or a PostgreSQL database, and the HTTP steps the process tests share."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from ebm.aircraft import aircraft_to_dict

EBM = str(Path(sys.executable).with_name("ebm"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def service_env(data_dir: Path, database_url: str = "", lease_seconds: float = 3.0) -> dict:
    """The environment of a test's ``ebm serve`` and ``ebm worker`` processes."""
    env = {**os.environ, "EBM_DATA_DIR": str(data_dir), "EBM_LEASE_SECONDS": str(lease_seconds),
           "EBM_POLL_SECONDS": "0.1", "EBM_MAX_ATTEMPTS": "5"}
    env.pop("EBM_DATABASE_URL", None)
    if database_url:
        env["EBM_DATABASE_URL"] = database_url
    return env


class Server:
    """``ebm serve`` on a free port with its data in ``data_dir`` (or the database ``database_url``);
    ``worker=False`` serves without the embedded worker (``ebm worker`` processes do the jobs)."""

    def __init__(self, data_dir: Path, lease_seconds: float = 3.0, database_url: str = "", worker: bool = True):
        self.env = service_env(data_dir, database_url, lease_seconds)
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}/api/v1"
        self.proc = None
        self.log = data_dir.parent / "serve.log"
        self.args = [] if worker else ["--no-worker"]

    def token(self, role: str) -> str:
        out = subprocess.run([EBM, "token", "create", "--role", role], env=self.env, capture_output=True, text=True,
                             check=True)
        return out.stdout.strip()

    def start(self) -> "Server":
        self.proc = subprocess.Popen([EBM, "serve", "--port", str(self.port), *self.args], env=self.env,
                                     stdout=open(self.log, "a"), stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.url}/health", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            assert self.proc.poll() is None, self.log.read_text()
            time.sleep(0.2)
        raise AssertionError("ebm serve did not come up:\n" + self.log.read_text())

    def kill9(self) -> None:
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()


class WorkerProcess:
    """An ``ebm worker`` process in ``env``; its worker id is the one it prints when it starts."""

    def __init__(self, env: dict, log: Path):
        self.log = log
        self.proc = subprocess.Popen([EBM, "worker"], env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            said = [line for line in log.read_text().splitlines() if line.startswith("ebm worker ")]
            if said:  # "ebm worker HOST:PID:ID: database URL", after the migration's log lines
                self.worker_id = said[0].split()[2].rstrip(":")
                return
            assert self.proc.poll() is None, log.read_text()
            time.sleep(0.1)
        raise AssertionError("ebm worker did not start:\n" + log.read_text())

    def kill9(self) -> None:
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def prepare(server, campaign, headers):
    c = httpx.Client(base_url=server.url, headers=headers, timeout=60)
    ac = c.post("/aircraft", content=json.dumps(aircraft_to_dict(campaign.aircraft)))
    assert ac.status_code == 201, ac.text
    cp = c.post("/campaigns", json={"name": "c", "aircraft_id": ac.json()["id"]})
    assert cp.status_code == 201, cp.text
    return c, cp.json()["id"]


def wait_all_done(c, cid, timeout=240):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        jobs = c.get(f"/campaigns/{cid}").json()["jobs"]
        if jobs and all(j["state"] in ("succeeded", "failed") for j in jobs):
            return jobs
        time.sleep(0.5)
    raise AssertionError(f"jobs not finished: {[(j['id'], j['state']) for j in jobs]}")


