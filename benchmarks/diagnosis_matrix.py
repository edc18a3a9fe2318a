"""The diagnosis matrix: for each concealed effect (and none) and seed, simulate the default campaign with the
effect, run EBM with the paper-like stall held out, diagnose, and record whether the top-ranked finding names
the effect, its rank, the parameter error against the truth and the held-out improvement.

    .venv/bin/python benchmarks/diagnosis_matrix.py [--seeds 0 1 2] [--effects vane-lag ...] [--out FILE.md]

Writes the markdown page (default benchmarks/diagnosis_matrix.md: one effect, two at once, none, with the
fitted parameters) and prints its summary; ``--json ROWS.jsonl`` also keeps the rows, ``--render ROWS.jsonl``
remakes the page from them (cells run in several processes append to one file).  About 2-4 minutes per cell
on a 2-core machine.  Effects the library has no hypothesis for are run too and reported as such.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ebm.diagnosis import diagnose  # noqa: E402
from ebm.flighttest import simulate_campaign  # noqa: E402
from ebm.flighttest.effects import EFFECTS, make_effect  # noqa: E402
from ebm.hypotheses import explaining  # noqa: E402
from ebm.pipeline import run  # noqa: E402


#: the hypothesis' parameter that stands for each of the effect's (where the names differ)
_NAMES = {"structural-mode": {"f_n": "f"}}


def parameter_error(effect, finding) -> float:
    """The largest relative error of a fitted parameter against the injected one; for a vector whose parts
    may be zero (the lever arm's offset, the thrust's force per newton) the vector's relative error."""
    truth = dict(effect.params)
    fitted = {_NAMES.get(effect.name, {}).get(k, k): v["value"] for k, v in finding.fit.parameters().items()}
    if effect.name == "accel-lever-arm":  # the offset vector (dx, dy, dz)
        t = np.array([truth["dx"], truth.get("dy", 0.0), truth["dz"]])
        f = np.array([fitted["dx"], fitted["dy"], fitted["dz"]])
        return float(np.linalg.norm(f - t) / np.linalg.norm(t))
    if effect.name == "thrust":  # a thrust logged in newtons: force per newton (1, 0, 0)
        f = np.array([fitted["kX"], fitted["kZ"], fitted["kM"]])
        return float(np.linalg.norm(f - [1.0, 0.0, 0.0]))
    keys = [k for k in fitted if k in truth and truth[k] != 0.0]
    return float(max(abs(fitted[k] - truth[k]) / abs(truth[k]) for k in keys))


def cell(effect_name: str | None, seed: int) -> dict:
    """One campaign: ``effect_name`` an effect, ``a+b`` two at once, or None."""
    if effect_name and "+" in effect_name:
        return _combined(effect_name.split("+"), seed)
    effects = [make_effect(effect_name)] if effect_name else []
    c = simulate_campaign(seed=seed, effects=effects)
    t0 = time.perf_counter()
    result = run([m.log for m in c.maneuvers], c.aircraft, holdout=["05-stall-1"])
    d = diagnose(result)
    seconds = time.perf_counter() - t0
    claimed = [f.effect for f in d.claimed]
    row = {"effect": effect_name or "none", "seed": seed, "claimed": claimed, "seconds": seconds}
    if effect_name:
        hyp = explaining(effect_name)
        f = next((f for f in d.findings if f.effect == hyp), None)
        row["in_library"] = f is not None
        if f is not None:
            row.update(found=bool(d.findings[0].effect == hyp and d.findings[0].claimed), rank=f.rank,
                       error=parameter_error(effects[0], f), improvement=f.improvement,
                       fitted={k: v["value"] for k, v in f.fit.parameters().items()})
    return row


def _combined(names, seed) -> dict:
    effects = [make_effect(n) for n in names]
    c = simulate_campaign(seed=seed, effects=effects)
    t0 = time.perf_counter()
    d = diagnose(run([m.log for m in c.maneuvers], c.aircraft, holdout=["05-stall-1"]))
    claimed = [f.effect for f in d.claimed]
    wanted = [explaining(n) for n in names]
    found = all(w in claimed for w in wanted)
    errors = [parameter_error(e, next(f for f in d.findings if f.effect == w)) for e, w in zip(effects, wanted)
              if w is not None]
    return {"effect": "+".join(names), "seed": seed, "claimed": claimed, "seconds": time.perf_counter() - t0,
            "in_library": all(w is not None for w in wanted), "found": found,
            "rank": ",".join(str(next(f.rank for f in d.findings if f.effect == w)) for w in wanted if w),
            "error": max(errors) if errors else float("nan"),
            "improvement": min(f.improvement for f in d.findings if f.effect in wanted)}


def table(rows) -> str:
    out = ["| effect | seed | top finding names it | rank | parameter error | held-out improvement | claimed | s |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["effect"] == "none":
            out.append(f"| none | {r['seed']} | - | - | - | - | {', '.join(r['claimed']) or 'nothing'} | {r['seconds']:.0f} |")
        elif not r.get("in_library"):
            out.append(f"| {r['effect']} | {r['seed']} | no hypothesis yet | - | - | - | "
                       f"{', '.join(r['claimed']) or 'nothing'} | {r['seconds']:.0f} |")
        else:
            out.append(f"| {r['effect']} | {r['seed']} | {'yes' if r['found'] else 'NO'} | {r['rank']} | "
                       f"{100 * r['error']:.0f} % | {100 * r['improvement']:.0f} % | "
                       f"{', '.join(r['claimed']) or 'nothing'} | {r['seconds']:.0f} |")
    return "\n".join(out)


def render(rows, when: str = "") -> tuple[str, str]:
    """The matrix page (markdown) and its summary lines from the rows of :func:`cell`."""
    order = ["vane-lag", "accel-lever-arm", "structural-mode", "engine-gyro", "ixz-error", "thrust", "spoiler",
             "separation-lag"]
    one = sorted([r for r in rows if r["effect"] in order], key=lambda r: (order.index(r["effect"]), r["seed"]))
    two = sorted([r for r in rows if "+" in r["effect"]], key=lambda r: r["seed"])
    none = sorted([r for r in rows if r["effect"] == "none"], key=lambda r: r["seed"])
    def fitted(r):
        return ", ".join(f"{k} {v:.4g}" for k, v in r.get("fitted", {}).items())
    found = sum(r.get("found", False) for r in one)
    within = sum(r.get("error", 9) <= 0.25 for r in one)
    imp30 = sum(r.get("improvement", 0) >= 0.30 for r in one)
    errs = [r["error"] for r in one] or [float("nan")]  # a partial run may hold no single-effect row yet
    imps = [r["improvement"] for r in one] or [float("nan")]
    both = sum(r.get("found", False) for r in two)
    quiet = sum(not r["claimed"] for r in none)
    secs = [r["seconds"] for r in rows]
    summary = (f"- One effect: {found} of {len(one)} found at rank 1 and claimed; parameters within 25 % in {within} of {len(one)} "
               f"(errors {100*min(errs):.0f}-{100*max(errs):.0f} %); held-out improvement at least 30 % in {imp30} of {len(one)} "
               f"({100*min(imps):.0f}-{100*max(imps):.0f} %).\n"
               f"- Vane lag and separation lag at once: both claimed in {both} of {len(two)} seeds.\n"
               f"- No effect: nothing claimed in {quiet} of {len(none)} seeds.\n"
               f"- {min(secs)/60:.1f}-{max(secs)/60:.1f} min per campaign (two at a time on 2 cores).")
    md = f"""# Diagnosis matrix

`benchmarks/diagnosis_matrix.py` on the default Schweizer 2-32 campaign (16 maneuvers, `05-stall-1` held out),
each effect at its default strength (`ebm simulate --help` lists them), measured on the 2-core
development machine ({when}), two cells at a time, so the seconds are slower than one cell alone.
The rows are also in `diagnosis_matrix.jsonl` (`--render` remakes this page from them).

- *top finding names it*: the rank-1 finding is the hypothesis that stands for the effect, and it is claimed;
- *parameter error*: the largest |fitted - true| / |true| over the effect's parameters. For the lever arm it
  is the relative error of the offset vector (dx, dy, dz). For thrust it is |(kX, kZ, kM) - (1, 0, 0)|, the
  force per newton of the logged thrust. For the structural mode, `rms` is compared with the parameter
  before the 6.5 Hz presampling filter, which passes 0.92 of it (docs/diagnosis.md);
- *held-out improvement*: the share of the held-out mismatch beyond the assumed noise that the augmentation
  removes (`ebm.diagnosis.pooled_improvement`; mass properties, unlogged and step inputs include a 4-fold
  cross-validation over the modeled maneuvers);
- *claimed*: every effect claimed.

{summary}

`cg-offset` is not in the table: there is no hypothesis for it (docs/diagnosis.md says why).

## One effect

Command: `--effects vane-lag accel-lever-arm structural-mode engine-gyro ixz-error thrust spoiler separation-lag --seeds 0 1 2`

{table(one)}

Fitted parameters (truth: vane-lag tau 0.08 s; lever arm (0.5, 0, 0.3) m; structural mode 3.2 Hz, 0.04, 0.2 m/s^2;
H 1200 kg m^2/s; dIxz 150 kg m^2; thrust kX 1; spoiler dCL -0.12, dCD 0.04, dCm -0.015 while open, 5-9 s and
17-21 s of each maneuver; separation lag tau1 15, tau2 4 c/V):

| effect | seed | fitted |
|---|---|---|
""" + "\n".join(f"| {r['effect']} | {r['seed']} | {fitted(r)} |" for r in one) + f"""

## Two effects at once

Command: `--effects vane-lag+separation-lag --seeds 0 1 2`

{table(two)}

## No effect (ten seeds)

Command: `--effects none --seeds 0 1 2 3 4 5 6 7 8 9`

{table(none)}
"""
    return md, summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--effects", nargs="+", default=[*EFFECTS, "none"],
                    help=f"effects to inject (known: {', '.join(EFFECTS)}; 'none' for the null case)")
    ap.add_argument("--out", default=str(Path(__file__).with_name("diagnosis_matrix.md")))
    ap.add_argument("--json", help="also append each row as a JSON line to this file")
    ap.add_argument("--render", metavar="ROWS.jsonl", help="only remake the page from rows written by --json")
    ap.add_argument("--when", default=time.strftime("%Y-%m-%d"), help="the date the rows were measured")
    args = ap.parse_args(argv)
    if args.render:
        rows = [json.loads(line) for line in Path(args.render).read_text().splitlines() if line.strip()]
        md, summary = render(rows, args.when)
        Path(args.out).write_text(md)
        print(summary)
        return 0
    rows = []
    for name in args.effects:
        for seed in args.seeds:
            rows.append(cell(None if name == "none" else name, seed))
            print(table(rows[-1:]).splitlines()[-1], flush=True)
            if args.json:
                with open(args.json, "a") as fh:
                    fh.write(json.dumps(rows[-1]) + "\n")
    md, summary = render(rows, args.when)
    Path(args.out).write_text(md)
    print("\n" + summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
