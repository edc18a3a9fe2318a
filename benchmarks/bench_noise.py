"""Noise-estimation benchmark (``make bench-noise``): what estimating the noise adds to ``ebm estimate``.

    .venv/bin/python benchmarks/bench_noise.py [--repeat 3] [--attas PATH/flt_data] [--json benchmarks/noise.json]

On one core (the BLAS thread pools set to one thread before numpy loads), for every maneuver of the
default synthetic campaign (seed 0, 16 maneuvers): :func:`ebm.estimation.estimate` with the aircraft
file's sigmas (no noise estimation: the filter and smoother once) and with every sensor's sigma
``"auto"`` (the measurement sigmas and the process densities estimated by EM, :mod:`ebm.noise`), best
of ``--repeat`` runs each after a warm-up run that compiles the kernels.  The ratio of the two per
maneuver is what the noise estimation costs; the EM iterations and how it stopped are reported beside
it.  With ``--attas`` (else ``$EBM_ATTAS_DATA``), the same on the eight DLR ATTAS maneuvers of
``examples/attas`` (their sigmas all "auto"; the baseline runs with ``estimate_noise`` false, every
sigma the white-noise level of its samples).

Prints a table and writes the numbers as JSON (``--json``) with the commit and the date.  Wall-clock
seconds of a shared machine: compare the ratios of one run.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS"):
    os.environ[_var] = "1"  # set before numpy loads

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

from ebm.aircraft import aircraft_from_dict, aircraft_to_dict  # noqa: E402
from ebm.estimation import estimate  # noqa: E402
from ebm.flighttest import simulate_campaign  # noqa: E402
from common import provenance  # noqa: E402
from ebm.io import write_json  # noqa: E402


def all_auto(aircraft):
    """``aircraft`` with every sensor's sigma "auto"."""
    d = aircraft_to_dict(aircraft)
    for name, sensor in d["sensors"].items():
        if name == "vanes":
            for vane in sensor.values():
                vane["sigma"] = "auto"
        elif isinstance(sensor, dict):
            sensor["sigma"] = "auto"
    return aircraft_from_dict(d)


def without_estimation(aircraft):
    """``aircraft`` with ``filter.estimate_noise`` false (an auto sigma takes its samples' white-noise level)."""
    d = aircraft_to_dict(aircraft)
    d.setdefault("filter", {})["estimate_noise"] = False
    return aircraft_from_dict(d)


def best_time(function, repeat: int) -> tuple[float, object]:
    out, best = None, float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = function()
        best = min(best, time.perf_counter() - t0)
    return best, out


def compare(maneuvers, given, auto, repeat: int, own=None) -> list[dict]:
    """Per maneuver: estimate's best time with ``given`` and with ``auto`` (``own``: a maneuver's own pair)."""
    rows = []
    for m in maneuvers:
        g, a = (own or {}).get(m.name, (given, auto))
        estimate(m, g)  # warm-up: the kernels compiled or loaded from numba's cache
        estimate(m, a)
        t_given, _ = best_time(lambda: estimate(m, g), repeat)
        t_auto, sh = best_time(lambda: estimate(m, a), repeat)
        noise = sh.noise
        rows.append({"maneuver": m.name, "samples": int(m.n), "given_s": t_given, "auto_s": t_auto,
                     "ratio": t_auto / t_given, "iterations": None if noise is None else int(noise.iterations),
                     "converged": None if noise is None else bool(noise.converged),
                     "message": "" if noise is None else noise.message,
                     "diverged": bool(sh.health.diverged)})
    return rows


def summary(rows: list[dict]) -> dict:
    r = np.array([row["ratio"] for row in rows])
    return {"median_ratio": float(np.median(r)), "max_ratio": float(r.max()), "min_ratio": float(r.min()),
            "total_ratio": float(sum(row["auto_s"] for row in rows) / sum(row["given_s"] for row in rows)),
            "median_iterations": float(np.median([row["iterations"] or 0 for row in rows]))}


def attas(data: Path, repeat: int) -> list[dict]:
    import attas_accuracy as A
    from ebm.io import aircraft_files_for, load_aircraft

    logs = A.import_logs(data, HERE / "out" / "attas")
    aircraft = load_aircraft(A.EXAMPLE / "attas.json")
    own, _ = aircraft_files_for(list(logs.values()), A.EXAMPLE / "attas.json")
    pairs = {name: (without_estimation(ac), ac) for name, ac in own.items()}
    return compare([logs[n] for n in A.LINEAR + A.STALLS], without_estimation(aircraft), aircraft, repeat, pairs)


def report(name: str, rows: list[dict]) -> str:
    lines = [f"{name}:", f"  {'maneuver':24s} {'samples':>7s} {'given [s]':>9s} {'auto [s]':>9s} {'ratio':>6s} {'its':>4s}"]
    for r in rows:
        lines.append(f"  {r['maneuver']:24s} {r['samples']:7d} {r['given_s']:9.3f} {r['auto_s']:9.3f} {r['ratio']:6.1f} "
                     f"{r['iterations'] if r['iterations'] is not None else '-':>4}")
    s = summary(rows)
    lines.append(f"  ratio: median {s['median_ratio']:.1f}, {s['min_ratio']:.1f} to {s['max_ratio']:.1f}; all maneuvers "
                 f"together {s['total_ratio']:.1f}; median iterations {s['median_iterations']:g}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each estimate, the best kept (default 3)")
    ap.add_argument("--attas", default=None, help="the ATTAS recordings' flt_data folder (default $EBM_ATTAS_DATA, "
                    "else data/attas/flt_data of this repository where it exists; none: skipped)")
    ap.add_argument("--json", default=None, help="write the numbers here")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat {args.repeat}: must be at least 1")
    from attas_accuracy import data_folder

    args.attas = data_folder(args.attas)
    campaign = simulate_campaign(seed=0)
    given = campaign.aircraft
    numbers = {"default_campaign": compare([m.log for m in campaign.maneuvers], given, all_auto(given), args.repeat)}
    print(report("default campaign (seed 0)", numbers["default_campaign"]))
    if args.attas:
        numbers["attas"] = attas(Path(args.attas), args.repeat)
        print(report("ATTAS", numbers["attas"]))
    else:
        print("ATTAS: skipped (no --attas and no EBM_ATTAS_DATA)")
    for k in [k for k in ("default_campaign", "attas") if k in numbers]:
        numbers[f"{k}_summary"] = summary(numbers[k])
    numbers.update(provenance(), repeat=args.repeat)
    if args.json:
        write_json(args.json, numbers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
