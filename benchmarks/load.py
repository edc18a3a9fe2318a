"""Load benchmark of the service (``make bench-load``): uploads and coefficient queries against ``ebm serve``.

    .venv/bin/python benchmarks/load.py [--uploads 200] [--queries 2000] [--concurrency 16]
                                        [--time-limit 600] [--database-url URL] [--json benchmarks/load.json]

Bounded in count and in time, on loopback only.  The benchmark starts its own ``ebm serve`` (with its one
embedded worker, as ``ebm serve`` runs by default) on 127.0.0.1 on a free port, with a fresh temporary data
folder (``EBM_DATA_DIR``: the SQLite file ``ebm.sqlite3`` in it; ``--database-url`` passes
``EBM_DATABASE_URL`` instead, e.g. an empty PostgreSQL database), one BLAS thread, and otherwise the
service's default settings.  It waits for ``GET /api/v1/health`` to answer 200, creates admin, uploader
and reader tokens (``ebm token create``), registers the built-in Schweizer 2-32 and then runs:

1. set-up, not timed as load: a "model" campaign with three normal synthetic maneuvers (25 s each,
   ``simulate_campaign(n_maneuvers=3, seed=1)``), a model of it (``POST /campaigns/{id}/models``),
   waiting until its job has succeeded, so that the queries below hit a real model;
2. ``--uploads`` small uploads (one 5 s synthetic maneuver, 161 samples, ~57 kB; each upload made
   distinct by a comment line, so the service's SHA-256 deduplication does not answer it with a 200,
   and given its own name) to a second campaign, ``--concurrency`` at a time, as the uploader.  Each is
   expected to answer 202 (stored, its estimation queued);
3. ``--queries`` coefficient queries (``GET /models/{id}/coefficients``: every fit, one coefficient's
   fits, and one subspace's one coefficient, a third each, cycling through what the model holds) of the
   model of step 1, ``--concurrency`` at a time, as the reader.

The embedded worker runs in the server process throughout: it starts estimating the uploads of step 2
as they arrive and goes on during step 3, which is realistic load and is reported (the queue's counts
per job state from ``/health`` before and after each phase).  Estimation jobs still queued at the end
are left; the server is stopped (SIGTERM, SIGKILL after 30 s) and the temporary folder deleted.

Per phase: requests, errors (any answer but 202 for an upload or 200 for a query, or an exception; the
first few are printed), wall time [s], throughput [requests/s] and p50, p90, p99 and max latency [ms]
(from sending a request to having read the whole answer, measured in the client).  The client (asyncio,
one ``httpx.AsyncClient`` with ``--concurrency`` connections and as many tasks each sending its next
request when its last one is answered) runs on the same machine as the server and shares its cores, so
the numbers are those of this machine's loopback, client included.  The server's log lines that name
an error (from its first traceback or ERROR line on, and any 5xx answer) are printed whenever there
are any, and kept in the JSON; ``--keep-log`` keeps the whole log.

Exit status 0 when every request succeeded within ``--time-limit``; 1 when any request failed, the set-up
failed or the time limit was reached (then the phases done so far are reported).  ``--json`` writes the
numbers, the machine, Python's version, the date and the database backend.  Timings are wall-clock
times of a shared machine: compare runs of one machine.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # the client's numpy (the simulation) on one thread too

import argparse  # noqa: E402
import asyncio  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import uuid  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402
import numpy as np  # noqa: E402

from ebm.aircraft import aircraft_to_dict  # noqa: E402
from ebm.builtin_aircraft import builtin_aircraft  # noqa: E402
from ebm.flighttest import simulate_campaign  # noqa: E402
from ebm.io import format_maneuver_log  # noqa: E402

EBM = Path(sys.executable).with_name("ebm")
STOP_SECONDS = 30.0  # SIGTERM, then SIGKILL after this long
SHOW_ERRORS = 5


class TimeLimit(RuntimeError):
    """The run reached --time-limit."""


def ebm_command() -> list[str]:
    """``ebm`` run by this interpreter: the script next to sys.executable (its shebang is not relied on),
    or ``python -m ebm.cli`` where there is no script."""
    return [sys.executable, str(EBM)] if EBM.exists() else [sys.executable, "-m", "ebm.cli"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def server_env(data_dir: Path, database_url: str) -> dict:
    """The server's environment: this one, the data folder, one BLAS thread, this checkout on PYTHONPATH."""
    env = {**os.environ, "EBM_DATA_DIR": str(data_dir), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
    env.pop("EBM_DATABASE_URL", None)
    if database_url:
        env["EBM_DATABASE_URL"] = database_url
    return env


class Server:
    """``ebm serve`` on 127.0.0.1 on a free port, its output in ``log``."""

    def __init__(self, data_dir: Path, database_url: str = ""):
        self.env = server_env(data_dir, database_url)
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}/api/v1"
        self.log = data_dir / "serve.log"
        self.proc: subprocess.Popen | None = None
        self.killed = False

    def token(self, role: str) -> str:
        out = subprocess.run([*ebm_command(), "token", "create", "--role", role], env=self.env,
                             capture_output=True, text=True)
        if out.returncode != 0:
            raise RuntimeError(f"ebm token create --role {role} failed ({out.returncode}): {out.stderr.strip()}")
        return out.stdout.strip()

    def start(self, timeout: float = 60.0) -> None:
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen([*ebm_command(), "serve", "--host", "127.0.0.1", "--port", str(self.port)],
                                         env=self.env, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.url}/health", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None:
                raise RuntimeError(f"ebm serve exited ({self.proc.returncode}):\n{self.log_text()}")
            time.sleep(0.2)
        raise RuntimeError(f"ebm serve did not answer /health within {timeout:.0f} s:\n{self.log_text()}")

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=STOP_SECONDS)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            self.killed = True

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def error_lines(self, limit: int = 200) -> list[str]:
        """The log from the first traceback or ERROR line on, and any 5xx access-log lines (at most ``limit``)."""
        lines = self.log_text().splitlines()
        start = next((i for i, line in enumerate(lines) if "Traceback" in line or "ERROR" in line), None)
        out = lines[start:] if start is not None else []
        out += [line for line in (lines[:start] if start is not None else lines) if _is_5xx(line)]
        return out[:limit]


def _is_5xx(access_line: str) -> bool:
    parts = access_line.rsplit('" ', 1)  # uvicorn: ... "GET /path HTTP/1.1" 500 Internal Server Error
    return len(parts) == 2 and parts[1][:1] == "5" and parts[1][:3].isdigit()


def percentile_ms(latencies: list[float], q: float) -> float | None:
    return float(np.percentile(np.asarray(latencies) * 1e3, q)) if latencies else None


async def run_phase(name: str, requests: list, send, concurrency: int, expect: int, deadline: float) -> dict:
    """Send ``requests`` (each through ``await send(item)``, which returns the response), ``concurrency``
    at a time; a response whose status is not ``expect``, or an exception, is an error."""
    pending = iter(enumerate(requests))
    latencies: list[float] = []
    errors: list[str] = []
    statuses: dict[int, int] = {}
    timed_out = False

    async def one_connection():
        nonlocal timed_out
        for i, item in pending:
            if time.monotonic() > deadline:
                timed_out = True
                return
            t0 = time.perf_counter()
            try:
                r = await send(item)
                await r.aread()
                dt = time.perf_counter() - t0
                statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
                if r.status_code != expect:
                    errors.append(f"{name} {i}: {r.status_code} {r.text[:300]}")
                else:
                    latencies.append(dt)
            except Exception as e:  # a failed request is counted and shown, not raised
                errors.append(f"{name} {i}: {type(e).__name__}: {e}")

    t0 = time.perf_counter()
    try:  # a request still in flight at the time limit is cancelled (and not counted)
        await asyncio.wait_for(asyncio.gather(*(one_connection() for _ in range(concurrency))),
                               timeout=max(0.0, deadline - time.monotonic()))
    except asyncio.TimeoutError:
        timed_out = True
    wall = time.perf_counter() - t0
    done = len(latencies) + len(errors)
    return {"requests": done, "planned": len(requests), "ok": len(latencies), "errors": len(errors),
            "first_errors": errors[:SHOW_ERRORS], "statuses": {str(k): v for k, v in sorted(statuses.items())},
            "timed_out": timed_out, "wall_s": wall, "requests_per_s": done / wall if wall > 0 else None,
            "p50_ms": percentile_ms(latencies, 50), "p90_ms": percentile_ms(latencies, 90),
            "p99_ms": percentile_ms(latencies, 99), "max_ms": max(latencies) * 1e3 if latencies else None,
            "mean_ms": float(np.mean(latencies) * 1e3) if latencies else None}


def check(r: httpx.Response, status: int, what: str) -> dict:
    if r.status_code != status:
        raise RuntimeError(f"{what}: expected {status}, got {r.status_code}: {r.text[:500]}")
    return r.json()


def queue_counts(c: httpx.Client) -> dict:
    """The queue's job counts per state (``/health``)."""
    return check(c.get("/health"), 200, "GET /health")["jobs"]


def wait_job(c: httpx.Client, job_id: int, deadline: float) -> dict:
    while True:
        job = check(c.get(f"/jobs/{job_id}"), 200, f"GET /jobs/{job_id}")
        if job["state"] == "succeeded":
            return job
        if job["state"] == "failed":
            raise RuntimeError(f"job {job_id} failed: {job.get('error')}")
        if time.monotonic() > deadline:
            raise TimeLimit(f"job {job_id} still {job['state']} at the time limit")
        time.sleep(0.5)


def upload_bodies(count: int, seed: int) -> tuple[list[tuple[str, bytes]], dict]:
    """``count`` distinct small logs: one 5 s maneuver, each copy with its own comment line and name."""
    m = simulate_campaign(n_maneuvers=1, seed=seed, maneuver_seconds=5.0).maneuvers[0].log
    text = format_maneuver_log(m)
    head, sep, rest = text.partition("\nt [")  # the comment goes after the metadata, before the header
    if not sep:
        raise RuntimeError("unexpected log layout: no 't [s]' header line")
    bodies = [(f"load-{i:04d}", f"{head}\n# load benchmark upload {i} of {count}{sep}{rest}".encode())
              for i in range(count)]
    return bodies, {"samples": int(m.t.size), "duration_s": float(m.t[-1] - m.t[0]),
                    "bytes": len(bodies[0][1]) if bodies else 0}


def setup_model(c: httpx.Client, aircraft_id: int, tag: str, deadline: float) -> tuple[int, dict]:
    """A campaign of three normal maneuvers and its model, waited for; returns the model id and facts."""
    t0 = time.perf_counter()
    camp = simulate_campaign(n_maneuvers=3, seed=1)
    cid = check(c.post("/campaigns", json={"name": f"load-model-{tag}", "aircraft_id": aircraft_id}), 201,
                "POST /campaigns")["id"]
    for m in camp.maneuvers:
        check(c.post(f"/campaigns/{cid}/maneuvers",
                     files={"file": (f"{m.log.name}.csv", format_maneuver_log(m.log).encode(), "text/csv")}),
              202, f"upload {m.log.name}")
    model = check(c.post(f"/campaigns/{cid}/models", json={}), 202, "POST /campaigns/{id}/models")
    job = wait_job(c, model["job_id"], deadline)
    return model["model_id"], {"campaign_id": cid, "maneuvers": len(camp.maneuvers),
                               "samples": int(sum(m.log.t.size for m in camp.maneuvers)),
                               "model_id": model["model_id"], "job_id": job["id"],
                               "seconds": time.perf_counter() - t0}


def query_urls(c: httpx.Client, model_id: int, count: int) -> list[str]:
    """``count`` coefficient queries cycling through: all fits, one coefficient's, one subspace's one."""
    fits = check(c.get(f"/models/{model_id}/coefficients"), 200, "GET coefficients")["fits"]
    if not fits:
        raise RuntimeError(f"model {model_id} has no coefficient fits")
    base = f"/models/{model_id}/coefficients"
    coefficients = sorted({f["coefficient"] for f in fits})
    pairs = sorted({(f["subspace"], f["coefficient"]) for f in fits})
    variants = [base] + [f"{base}?coefficient={k}" for k in coefficients] + [
        f"{base}?coefficient={k}&subspace={s}" for s, k in pairs]
    # a third of the queries ask for everything, a third per coefficient, a third per subspace and coefficient
    kinds = [[variants[0]], variants[1:1 + len(coefficients)], variants[1 + len(coefficients):]]
    return [kinds[i % 3][(i // 3) % len(kinds[i % 3])] for i in range(count)]


def print_phase(name: str, r: dict) -> None:
    def ms(v):
        return f"{v:8.1f}" if v is not None else "       -"
    rate = f"{r['requests_per_s']:9.1f}" if r["requests_per_s"] is not None else "        -"
    print(f"{name:8s} {r['requests']:6d}/{r['planned']:<6d} {r['errors']:6d} {r['wall_s']:8.2f} {rate}  "
          f"{ms(r['p50_ms'])} {ms(r['p90_ms'])} {ms(r['p99_ms'])} {ms(r['max_ms'])}"
          + ("   TIME LIMIT" if r["timed_out"] else ""))


def finished(counts: dict) -> int:
    return counts.get("succeeded", 0) + counts.get("failed", 0)


def machine() -> dict:
    return {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "platform": platform.platform(), "python": platform.python_version(),
            "load_average_at_start": os.getloadavg()}


async def load_phases(url: str, tokens: dict, bodies, campaign_id: int, urls: list[str], concurrency: int,
                      deadline: float, sync: httpx.Client, results: dict) -> None:
    limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)
    timeout = httpx.Timeout(120.0)
    async with httpx.AsyncClient(base_url=url, limits=limits, timeout=timeout) as client:
        up_headers = {"Authorization": f"Bearer {tokens['uploader']}"}
        read_headers = {"Authorization": f"Bearer {tokens['reader']}"}

        def upload(item):
            name, data = item
            return client.post(f"/campaigns/{campaign_id}/maneuvers", headers=up_headers,
                               files={"file": (f"{name}.csv", data, "text/csv")}, data={"name": name})

        def query(path):
            return client.get(path, headers=read_headers)

        for phase, items, send, expect in (("uploads", bodies, upload, 202), ("queries", urls, query, 200)):
            before = queue_counts(sync)
            r = await run_phase(phase, items, send, concurrency, expect, deadline)
            r["jobs_before"], r["jobs_after"] = before, queue_counts(sync)
            results["phases"][phase] = r
            if r["timed_out"]:
                return


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                epilog=__doc__.split("\n\n", 2)[2],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--uploads", type=int, default=200, help="small uploads, each a new maneuver (default 200)")
    p.add_argument("--queries", type=int, default=2000, help="coefficient queries (default 2000)")
    p.add_argument("--concurrency", type=int, default=16, help="requests in flight at once (default 16)")
    p.add_argument("--time-limit", type=float, default=600.0, metavar="SECONDS",
                   help="stop and report when the whole run, server start included, takes longer (default 600 s); "
                        "exit status 1 then")
    p.add_argument("--database-url", default="", metavar="URL",
                   help="EBM_DATABASE_URL of the server (e.g. postgresql://ebm@127.0.0.1:5432/ebm, a database "
                        "for this run); default the SQLite file of the temporary data folder")
    p.add_argument("--seed", type=int, default=7, help="seed of the small uploads' maneuver (default 7)")
    p.add_argument("--keep-log", type=Path, metavar="PATH", help="copy the server's log here before it is deleted")
    p.add_argument("--json", type=Path, metavar="PATH", help="write the results here as JSON")
    args = p.parse_args(argv)
    if args.uploads < 0 or args.queries < 0 or args.concurrency < 1:
        p.error("--uploads and --queries must be >= 0 and --concurrency >= 1")

    t_start = time.monotonic()
    deadline = t_start + args.time_limit
    scheme = args.database_url.partition(":")[0].split("+")[0]
    backend = "postgresql" if scheme in ("postgres", "postgresql") else scheme or "sqlite"
    results = {"when": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "machine": machine(),
               "backend": backend, "uploads": args.uploads, "queries": args.queries,
               "concurrency": args.concurrency, "time_limit_s": args.time_limit, "phases": {}}
    print(f"load benchmark: {args.uploads} uploads, {args.queries} coefficient queries, concurrency "
          f"{args.concurrency}, time limit {args.time_limit:.0f} s; {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.2f} at start; database {backend}; Python {platform.python_version()}", flush=True)

    tmp = Path(tempfile.mkdtemp(prefix="ebm-load-"))
    server = Server(tmp, args.database_url)
    failure = None
    try:
        bodies, small = upload_bodies(args.uploads, args.seed)
        results["upload_log"] = small
        t0 = time.perf_counter()
        server.start(timeout=min(60.0, max(1.0, deadline - time.monotonic())))
        results["server_start_s"] = time.perf_counter() - t0
        tokens = {role: server.token(role) for role in ("admin", "uploader", "reader")}
        tag = uuid.uuid4().hex[:8]  # campaign names are unique per database: a reused database still works
        with httpx.Client(base_url=server.url, timeout=60,
                          headers={"Authorization": f"Bearer {tokens['admin']}"}) as sync:
            aircraft_id = check(sync.post("/aircraft", content=json.dumps(aircraft_to_dict(builtin_aircraft()))),
                                201, "POST /aircraft")["id"]
            print(f"server up in {results['server_start_s']:.1f} s at {server.url}; setting up the model "
                  f"campaign (3 maneuvers, estimated and modeled by the embedded worker) ...", flush=True)
            model_id, results["model_setup"] = setup_model(sync, aircraft_id, tag, deadline)
            print(f"model {model_id} ready in {results['model_setup']['seconds']:.1f} s", flush=True)
            urls = query_urls(sync, model_id, args.queries)
            results["query_variants"] = len(set(urls))
            campaign = {"name": f"load-uploads-{tag}", "aircraft_id": aircraft_id}
            campaign_id = check(sync.post("/campaigns", json=campaign), 201, "POST /campaigns")["id"]
            asyncio.run(load_phases(server.url, tokens, bodies, campaign_id, urls, args.concurrency, deadline,
                                    sync, results))
            results["jobs_at_end"] = queue_counts(sync)
    except TimeLimit as e:
        failure = f"time limit reached: {e}"
    except Exception as e:  # the set-up failed: report it with the server's log
        failure = f"{type(e).__name__}: {e}"
    finally:
        server.stop()
        results["server_killed"] = server.killed
        if args.keep_log and server.log.exists():
            shutil.copyfile(server.log, args.keep_log)
        server_errors = server.error_lines()
        shutil.rmtree(tmp, ignore_errors=True)

    phases = results["phases"]
    if phases:
        print("\nphase    requests/plan  errors   wall s  requests/s    p50 ms   p90 ms   p99 ms   max ms")
        for name, r in phases.items():
            print_phase(name, r)
        print()
        for name, r in phases.items():
            r["jobs_finished_during"] = finished(r["jobs_after"]) - finished(r["jobs_before"])
            print(f"{name}: answers {r['statuses']}; the embedded worker finished {r['jobs_finished_during']} "
                  f"estimation jobs meanwhile (queue before {r['jobs_before']}, after {r['jobs_after']})")
            for line in r["first_errors"]:
                print(f"  error: {line}")
        u = results["upload_log"]
        print(f"each upload: {u['samples']} samples, {u['duration_s']:.1f} s, {u['bytes']} bytes; queue when the "
              f"server was stopped: {results.get('jobs_at_end')} (jobs still queued then are left undone)")
    if server.killed:
        print(f"note: ebm serve did not stop within {STOP_SECONDS:.0f} s of SIGTERM and was killed")
    timed_out = any(r["timed_out"] for r in phases.values())
    errors = sum(r["errors"] for r in phases.values())
    missing = [n for n in ("uploads", "queries") if n not in phases]
    if failure is None and (timed_out or missing):
        failure = "time limit reached" if timed_out else f"phases not run: {', '.join(missing)}"
    results["total_s"] = time.monotonic() - t_start
    results["errors"] = errors
    results["failure"] = failure
    results["server_error_lines"] = server_errors
    if failure:
        print(f"\nFAILED: {failure}")
    if server_errors:
        print("\nserver log (errors):")
        for line in server_errors:
            print(f"  {line}")
    print(f"\ntotal {results['total_s']:.1f} s; {errors} errors")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")
        print(f"written: {args.json}")
    return 1 if failure or errors else 0


if __name__ == "__main__":
    sys.exit(main())
