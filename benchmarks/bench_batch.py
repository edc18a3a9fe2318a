"""Batch scaling benchmark (``make bench-batch``): estimation throughput with 1, 2 and 4 workers.

    .venv/bin/python benchmarks/bench_batch.py [--maneuvers 30] [--workers 1 2 4] [--json benchmarks/batch.json]

The same set of maneuvers (the default Schweizer 2-32 campaign's, flown with as many seeds as it takes
to reach ``--maneuvers``) is estimated through ``ebm.batch``'s two mappers, as ``ebm batch`` does:

* a pool of local processes (``process_mapper``),
* a Dask ``LocalCluster`` of single-threaded worker processes (``dask_mapper``).

For each, and each worker count, the pool or cluster is started and warmed (every worker estimates a
short maneuver first: imports and numba's cache load are not part of the throughput), then the set is
estimated once, timed.  Throughput is maneuvers per second; efficiency is the throughput over
``workers`` times the one-worker throughput of the same mapper.  Modeling, which runs in the calling
process after the estimates, is not part of it.

On a machine with fewer cores than workers the extra workers share cores: efficiency then falls, as it
should.  Timings are wall-clock seconds of a shared machine: compare the ratios of one run.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from datetime import datetime, timezone
from functools import partial
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from ebm.batch import dask_mapper, default_workers, process_mapper  # noqa: E402
from ebm.estimation import tuning_for  # noqa: E402
from ebm.flighttest import simulate_campaign  # noqa: E402
from ebm.pipeline import estimate_one  # noqa: E402


def maneuvers(count: int):
    """``count`` maneuvers of the default campaign (16 per seed, seeds 0, 1, ...) and their aircraft."""
    logs, aircraft, seed = [], None, 0
    while len(logs) < count:
        c = simulate_campaign(n_maneuvers=16, seed=seed)
        aircraft = c.aircraft
        logs.extend(m.log for m in c.maneuvers[: count - len(logs)])
        seed += 1
    return logs, aircraft


def measure(mapper_factory, workers: int, logs, aircraft, warm) -> dict:
    task = partial(estimate_one, aircraft=aircraft, tuning=tuning_for(aircraft))
    t0 = time.perf_counter()
    with mapper_factory(workers) as mapper:
        started = time.perf_counter() - t0
        list(mapper(task, [warm] * (2 * workers)))  # every worker imports, loads the kernels, estimates once
        warmed = time.perf_counter() - t0 - started
        t1 = time.perf_counter()
        results = list(mapper(task, logs))
        seconds = time.perf_counter() - t1
    failed = [r for r in results if isinstance(r, str)]
    if failed:
        raise RuntimeError(f"{len(failed)} maneuvers failed: {failed[:3]}")
    return {"workers": workers, "seconds": seconds, "maneuvers_per_second": len(logs) / seconds,
            "seconds_start": started, "seconds_warm": warmed}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--maneuvers", type=int, default=30, help="how many maneuvers (default 30)")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4], help="worker counts (default 1 2 4)")
    p.add_argument("--json", type=Path, help="write the results here as JSON")
    args = p.parse_args(argv)
    logs, aircraft = maneuvers(args.maneuvers)
    short = simulate_campaign(n_maneuvers=1, seed=99, maneuver_seconds=3.0, trim_seconds=2.0).maneuvers[0].log
    samples = sum(m.n for m in logs)
    print(f"{len(logs)} maneuvers ({samples} samples); {default_workers()} cores; "
          f"load {os.getloadavg()[0]:.2f} at start")
    results = {"when": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
               "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                           "load_average_at_start": os.getloadavg()},
               "maneuvers": len(logs), "samples": samples, "mappers": {}}
    for name, factory in (("processes", process_mapper), ("dask", lambda n: dask_mapper(workers=n))):
        rows = [measure(factory, n, logs, aircraft, short) for n in args.workers]
        base = next((r for r in rows if r["workers"] == 1), rows[0])
        for r in rows:
            r["speedup"] = r["maneuvers_per_second"] / base["maneuvers_per_second"]
            r["efficiency"] = r["speedup"] * base["workers"] / r["workers"]
        results["mappers"][name] = rows
        print(f"\n{name:10s} workers   seconds   maneuvers/s   speedup   efficiency   (start + warm-up s)")
        for r in rows:
            print(f"{'':10s} {r['workers']:7d} {r['seconds']:9.2f} {r['maneuvers_per_second']:13.1f} "
                  f"{r['speedup']:9.2f} {r['efficiency']:12.2f}   ({r['seconds_start']:.1f} + {r['seconds_warm']:.1f})")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")
        print(f"\nwritten: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
