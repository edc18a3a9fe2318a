"""Estimation benchmark (``make bench``): how long the filter and smoother take, against a filterpy baseline.

    .venv/bin/python benchmarks/bench_estimation.py [--quick] [--json benchmarks/estimation.json]

On one core (the BLAS thread pools are set to one thread before numpy loads), in one process, on
synthetic maneuvers of the default Schweizer 2-32 campaign (``04-random-1``: all three axes excited):

(a) ``ekf`` + ``mbf_smoother`` of one 25 s, 20 Hz maneuver of the 38-state model (501 samples), best of
    several runs: the reference (``ebm.ekf``, ``ebm.smoother``) and the compiled kernel
    (``ebm.fastfilter``, what ``estimate`` runs; its JIT compilation, or loading it from numba's cache,
    is timed separately and excluded from the runs, as is the check that the model's callbacks agree
    with the kernel, which ``estimate`` makes first), how far the compiled estimates are from the
    reference's, and ``estimate`` around it (model building, the check, the health check);
(b) the same filtering and smoothing done by the filterpy baseline (``filterpy_baseline.py``: filterpy's
    ExtendedKalmanFilter with ebm's model and discretisation, an RTS pass over the stored matrices), on
    the same data in the same process, with the ratios and how far its smoothed states are from ebm's;
(c) a whole 15-maneuver campaign (the paper's 15, 561 samples each) through estimation, modeling and
    validation (``ebm.pipeline.run``), with the time per stage;
(d) how the time grows with samples per maneuver (N, 2N, 4N, 8N; the last within 10% of 8 times the
    first means linear) and with the number of maneuvers in a campaign (1, 2, 4, 8, 15);
(e) peak memory (tracemalloc: numpy's arrays included) of one maneuver's ``estimate`` at N and 8N
    samples, and per sample.

Prints a table and writes everything as JSON (``--json``), with the machine it ran on.  Timings are
wall-clock seconds of a shared machine: compare the ratios of one run, not numbers across runs.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS"):
    os.environ[_var] = "1"  # one core, as the targets are stated; set before numpy loads

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from ebm import fastfilter  # noqa: E402
from ebm.ekf import ekf  # noqa: E402
from ebm.estimation import estimate, estimation_problem  # noqa: E402
from ebm.flighttest import simulate_campaign  # noqa: E402
from ebm.pipeline import run  # noqa: E402
from ebm.smoother import mbf_smoother  # noqa: E402
from filterpy_baseline import filterpy_smooth, max_sigma_difference  # noqa: E402

#: the benchmark maneuver: the campaign's fourth, a random multi-axis maneuver
MANEUVER_INDEX = 3
TRIM_SECONDS = 3.0


def benchmark_maneuver(total_seconds: float = 25.0, seed: int = 0):
    """``(maneuver, aircraft)``: the campaign's ``04-random-1`` flown for ``total_seconds`` (trim included)."""
    c = simulate_campaign(n_maneuvers=MANEUVER_INDEX + 1, seed=seed, maneuver_seconds=total_seconds - TRIM_SECONDS,
                          trim_seconds=TRIM_SECONDS)
    return c.maneuvers[MANEUVER_INDEX].log, c.aircraft


def hour_log(seconds: float = 3600.0, rate_hz: float = 50.0, seed: int = 0):
    """``(maneuver, aircraft)``: one long log at ``rate_hz`` (default a 1-hour, 50 Hz log, 180,001 samples):
    the campaign's elevator pumping at a quarter of its amplitude, from 7,500 m (the glide and its
    phugoid lose some 7 km in an hour; the altimeter's range is widened to hold it, and the ADC has 16
    bits: with the campaign's 12, the widened altimeter's 2.9 m step would add 0.85 m of noise to the
    1 m its aircraft file declares, and the health check would rightly find its innovations 1.3 times
    too large)."""
    from dataclasses import replace

    from ebm.atmosphere import density
    from ebm.builtin_aircraft import builtin_aircraft
    from ebm.flighttest.aero import TRUTH_AERO
    from ebm.flighttest.campaign import CAMPAIGN_ALTITUDE
    from ebm.flighttest.maneuvers import Schedule, campaign_programs
    from ebm.flighttest.sensors import DEFAULT_RANGES, SensorModel
    from ebm.flighttest.simulator import SimConfig, TruthModel

    aircraft = builtin_aircraft()
    Vs = TruthModel(aircraft, TRUTH_AERO["schweizer-2-32"](), (), SimConfig()).stall_speed(CAMPAIGN_ALTITUDE)
    prog = campaign_programs(1, seed, Vs, aircraft.controls, TRIM_SECONDS, seconds - TRIM_SECONDS)[0]
    h0 = 7500.0
    same_qbar = float(np.sqrt(density(CAMPAIGN_ALTITUDE) / density(h0)))  # the campaign's margin above the stall
    prog = replace(prog, name="hour-glide", h0=h0, V_trim=prog.V_trim * same_qbar,
                   perturbation=Schedule(prog.perturbation.t, 0.25 * np.asarray(prog.perturbation.values)))
    sim = SimConfig(rate_hz=2 * rate_hz if 2 * rate_hz >= 100 else 100.0)
    sensors = SensorModel(sample_rate_hz=rate_hz, quantization_bits=16,
                          ranges={**DEFAULT_RANGES, "altimeter": (-2000.0, 10000.0)})
    c = simulate_campaign(aircraft, programs=[prog], seed=seed, sensors=sensors, sim=sim)
    return c.maneuvers[0].log, c.aircraft


def best_of(fn, repeats: int) -> tuple[float, object]:
    """The shortest wall-clock time of ``repeats`` calls [s], and the last call's value."""
    best, value = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        value = fn()
        best = min(best, time.perf_counter() - t0)
    return best, value


def filter_and_smooth(problem):
    """The reference filter and smoother."""
    fr = ekf(problem.model, problem.t, problem.z, problem.x0, problem.P0)
    return fr, mbf_smoother(fr, problem.model.normalize)


def one_maneuver(repeats: int, baseline_repeats: int) -> dict:
    """(a) and (b)."""
    m, aircraft = benchmark_maneuver()
    problem = estimation_problem(m, aircraft)
    t0 = time.perf_counter()
    reason = fastfilter.unsupported_reason(problem)  # compiles (or loads) the model functions
    fastfilter.filter_and_smooth(problem)  # and the filter and smoother: the JIT warm-up
    t_compile = time.perf_counter() - t0
    if reason is not None:
        raise RuntimeError(f"the compiled filter does not support the benchmark maneuver: {reason}")
    t_ebm, (fr, sm) = best_of(lambda: filter_and_smooth(problem), repeats)
    # the filter and smoother; the check that the model's callbacks agree with the kernel's (what
    # ``estimate`` asks before running the kernel) is timed apart
    t_fast, (ffr, fsm) = best_of(lambda: fastfilter.filter_and_smooth(problem, check=False), 10 * repeats)
    t_check, _ = best_of(lambda: fastfilter.unsupported_reason(problem), 10 * repeats)
    t_est, _ = best_of(lambda: estimate(m, aircraft), repeats)
    t_base, base = best_of(lambda: filterpy_smooth(problem), baseline_repeats)
    return {
        "maneuver": m.name, "samples": int(m.n), "states": int(problem.x0.size), "channels": len(problem.channels),
        "seconds_ekf_mbf": t_ebm, "seconds_compiled": t_fast, "seconds_compile": t_compile,
        "seconds_model_check": t_check,
        "seconds_estimate": t_est, "seconds_filterpy": t_base,
        "speedup_vs_filterpy": t_base / t_ebm,
        "compiled_speedup_vs_reference": t_ebm / t_fast, "compiled_speedup_vs_filterpy": t_base / t_fast,
        "compiled_bytes_per_sample": fastfilter.stored_bytes_per_sample(problem.x0.size, len(problem.channels)),
        "compiled_smoothed_difference_sigma": max_sigma_difference(fsm.x, sm.x, sm.sigma),
        "compiled_sigma_difference_relative": float(np.max(np.abs(fsm.sigma - sm.sigma) / sm.sigma)),
        "filterpy_filtered_difference_sigma": max_sigma_difference(fr.x_post, base.x_filter, sm.sigma),
        "filterpy_smoothed_difference_sigma": max_sigma_difference(sm.x, base.x, sm.sigma),
    }


def campaign(n_maneuvers: int = 15) -> dict:
    """(c): ``pipeline.run`` over the paper's 15 maneuvers, timed per stage, after a warm-up run of two
    short maneuvers (numba compiles, or loads from its cache, the filter and the validation flight on
    their first call in a process: timed apart, as ``seconds_warmup``)."""
    warm = simulate_campaign(n_maneuvers=2, seed=1, maneuver_seconds=4.0, trim_seconds=2.0)
    t0 = time.perf_counter()
    run([m.log for m in warm.maneuvers], warm.aircraft)
    warmup = time.perf_counter() - t0
    c = simulate_campaign(n_maneuvers=n_maneuvers, seed=0)
    logs = [m.log for m in c.maneuvers]
    stages: dict[str, float] = {}
    mark = {"stage": None, "t": 0.0}

    def progress(stage, item, done, total):
        now = time.perf_counter()
        if mark["stage"] is not None:
            stages[mark["stage"]] = stages.get(mark["stage"], 0.0) + now - mark["t"]
        mark["stage"], mark["t"] = stage, now

    t0 = time.perf_counter()
    run(logs, c.aircraft, progress=progress)
    total = time.perf_counter() - t0
    progress(None, "", 0, 0)
    return {"maneuvers": n_maneuvers, "samples": int(sum(m.n for m in logs)), "seconds": total,
            "seconds_per_stage": {k: round(v, 4) for k, v in stages.items()}, "seconds_warmup": warmup}


def growth_with_samples(multiples=(1, 2, 4, 8), repeats: int = 1) -> dict:
    """(d), samples: the same maneuver flown longer, compiled (what ``estimate`` runs) and reference;
    (e) the peak memory of ``estimate`` at each length."""
    rows = []
    for k in multiples:
        m, aircraft = benchmark_maneuver(total_seconds=25.0 * k)
        problem = estimation_problem(m, aircraft)
        seconds, _ = best_of(lambda: fastfilter.filter_and_smooth(problem), 5 * repeats)
        seconds_reference, _ = best_of(lambda: filter_and_smooth(problem), repeats)
        tracemalloc.start()
        estimate(m, aircraft)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        rows.append({"multiple": k, "samples": int(m.n), "seconds": seconds, "us_per_sample": 1e6 * seconds / m.n,
                     "seconds_reference": seconds_reference,
                     "us_per_sample_reference": 1e6 * seconds_reference / m.n,
                     "peak_bytes": int(peak), "peak_bytes_per_sample": peak / m.n})
    first, last = rows[0], rows[-1]
    linearity = last["seconds"] / (first["seconds"] * last["samples"] / first["samples"])
    return {"rows": rows, "linearity": linearity}


def one_hour() -> dict:
    """(e), long logs: :func:`hour_log` estimated (compiled): time per sample and peak memory (tracemalloc
    and the process's peak resident set)."""
    import resource

    t0 = time.perf_counter()
    m, aircraft = hour_log()
    simulated = time.perf_counter() - t0
    t0 = time.perf_counter()
    problem = estimation_problem(m, aircraft)
    fastfilter.filter_and_smooth(problem)  # the filter and smoother alone (with the model check)
    kernel = time.perf_counter() - t0
    del problem
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    tracemalloc.start()
    t0 = time.perf_counter()
    sh = estimate(m, aircraft)
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return {"maneuver": m.name, "samples": int(m.n), "sample_rate_hz": 50.0, "seconds_simulating": simulated,
            "seconds": seconds, "us_per_sample": 1e6 * seconds / m.n,
            "seconds_filter_smoother": kernel, "us_per_sample_filter_smoother": 1e6 * kernel / m.n,
            "peak_bytes": int(peak),
            "peak_rss_bytes": int(rss), "peak_rss_bytes_before": int(rss_before),
            "diverged": bool(sh.health.diverged)}


def growth_with_maneuvers(counts=(1, 2, 4, 8, 15)) -> dict:
    """(d), maneuvers: campaigns of 1 to 15 maneuvers through the whole pipeline."""
    rows = []
    for n in counts:
        r = campaign(n)
        rows.append({"maneuvers": n, "seconds": r["seconds"], "seconds_per_maneuver": r["seconds"] / n})
    return {"rows": rows}


def machine() -> dict:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numba

    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__,
            "platform": platform.platform(), "load_average_at_start": os.getloadavg(),
            "threads": "1 (OMP/OpenBLAS/MKL)"}


def table(results: dict) -> str:
    a = results["one_maneuver"]
    lines = [
        f"machine: {results['machine']['cpu']}, {results['machine']['cores']} cores (1 used), "
        f"load {results['machine']['load_average_at_start'][0]:.2f} at start; {results['when']}",
        "",
        f"(a) EKF + MBF, {a['maneuver']}: {a['samples']} samples, {a['states']} states, {a['channels']} channels",
        f"    reference ekf + mbf_smoother    {1e3 * a['seconds_ekf_mbf']:9.1f} ms",
        f"    compiled (ebm.fastfilter)       {1e3 * a['seconds_compiled']:9.2f} ms   (target < 20 ms)   "
        f"{a['compiled_speedup_vs_reference']:.1f}x the reference",
        f"      JIT warm-up (compile or cache load, excluded above) {a['seconds_compile']:.2f} s; "
        f"{a['compiled_bytes_per_sample']} bytes stored per sample",
        f"      the model check before it (in estimate, excluded above) {1e3 * a['seconds_model_check']:.2f} ms",
        f"      vs reference: smoothed x {a['compiled_smoothed_difference_sigma']:.1e} sigma, "
        f"sigma {a['compiled_sigma_difference_relative']:.1e} relative at most",
        f"    ebm estimate (all of it)        {1e3 * a['seconds_estimate']:9.1f} ms",
        f"(b) filterpy EKF + RTS baseline     {1e3 * a['seconds_filterpy']:9.1f} ms   "
        f"reference {a['speedup_vs_filterpy']:.1f}x faster, compiled {a['compiled_speedup_vs_filterpy']:.1f}x "
        f"(target >= 20x)",
        f"    baseline vs ebm: filtered {a['filterpy_filtered_difference_sigma']:.1e} sigma, "
        f"smoothed {a['filterpy_smoothed_difference_sigma']:.2g} sigma at most",
    ]
    c = results.get("campaign")
    if c:
        stages = ", ".join(f"{k} {v:.2f} s" for k, v in c["seconds_per_stage"].items())
        lines.append(f"(c) campaign of {c['maneuvers']} maneuvers ({c['samples']} samples): {c['seconds']:.2f} s "
                     f"(target < 3 s): {stages}; after a warm-up (JIT) of {c['seconds_warmup']:.2f} s")
    g = results.get("samples")
    if g:
        lines.append("(d) samples   compiled s  us/sample   reference s  us/sample   (e) peak MiB   bytes/sample")
        for r in g["rows"]:
            lines.append(f"    {r['samples']:7d} {r['seconds']:11.4f} {r['us_per_sample']:10.1f} "
                         f"{r['seconds_reference']:13.3f} {r['us_per_sample_reference']:10.1f} "
                         f"{r['peak_bytes'] / 2**20:14.1f} {r['peak_bytes_per_sample']:14.0f}")
        k = g["rows"][-1]["multiple"]
        lines.append(f"    compiled: {k}N / ({k} x N) = {g['linearity']:.3f} (target: 8N within 10% of 8 x N)")
    h = results.get("hour")
    if h:
        lines.append(f"(e) {h['samples']} samples at {h['sample_rate_hz']:g} Hz ({h['samples'] / h['sample_rate_hz'] / 3600:.2f} h): "
                     f"filter and smoother {h['seconds_filter_smoother']:.1f} s ({h['us_per_sample_filter_smoother']:.1f} "
                     f"us/sample), estimate {h['seconds']:.1f} s ({h['us_per_sample']:.1f} us/sample); "
                     f"peak {h['peak_bytes'] / 2**30:.2f} GiB traced, "
                     f"process peak {h['peak_rss_bytes'] / 2**30:.2f} GiB; filter {'DIVERGED' if h['diverged'] else 'healthy'}")
    n = results.get("maneuvers")
    if n:
        lines.append("(d) maneuvers   seconds   per maneuver")
        for r in n["rows"]:
            lines.append(f"    {r['maneuvers']:9d} {r['seconds']:9.2f} {r['seconds_per_maneuver']:12.3f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--quick", action="store_true", help="fewer repeats, no campaign-size growth (a smoke run)")
    p.add_argument("--json", type=Path, help="write the results here as JSON")
    p.add_argument("--maneuver-only", action="store_true", help="only (a) and (b)")
    p.add_argument("--hour", action="store_true",
                   help="also simulate a 1-hour 50 Hz log (a few minutes) and estimate it: time and memory")
    args = p.parse_args(argv)
    results = {"when": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "machine": machine()}
    results["one_maneuver"] = one_maneuver(repeats=2 if args.quick else 5, baseline_repeats=1 if args.quick else 3)
    if not args.maneuver_only:
        results["campaign"] = campaign()
        results["samples"] = growth_with_samples((1, 2) if args.quick else (1, 2, 4, 8))
    if not (args.quick or args.maneuver_only):
        results["maneuvers"] = growth_with_maneuvers()
    if args.hour:
        results["hour"] = one_hour()
    print(table(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
        print(f"\nwritten: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
