"""Accuracy against an independent truth (``make bench-jsbsim``): ebm on a JSBSim campaign, scored against JSBSim.

    .venv/bin/python benchmarks/jsbsim_accuracy.py [--out benchmarks/out/jsbsim] [--seed 0]
                     [--holdout 12-stall-quasi-steady] [--json benchmarks/jsbsim_accuracy.json]

Builds the clean campaign of ``jsbsim_campaign.py`` (JSBSim's Schweizer SGS 2-33, seed 0, the default
sensors) into ``--out`` (git-ignored), runs ``ebm.pipeline.run`` on its logs and Aircraft file with one
stall held out, and measures the identified model against JSBSim's aerodynamics
(``jsbsim_campaign.truth_coefficients``):

* derivatives at the centre of every Table-1 subspace holding at least 100 samples: Cm_alpha, Cm_de,
  Cm_q + Cm_alphadot, Cl_p, Cl_da, Cl_beta, Cn_beta, Cn_dr, Cn_r, by central finite differences of
  ``AeroModel.evaluate`` and of the truth at the subspace centre (alpha and |beta| of its middle, rates
  zero, each control at the subspace's mean; Cm_q + Cm_alphadot as d/dq_hat + d/dalpha_dot_hat, the
  truth's alpha-dot part being the XML's); within 30 % of the truth counts as a hit.  The model blends
  neighbouring subspaces with weights that are linear between centres, so at a centre its slope in
  alpha or beta has a kink: the central difference averages the two sides, which carry the neighbours'
  offsets over the centre spacing.  The subspace's own fitted term (``fit_term``, where the stepwise
  regression selected it) is reported beside it;
* static CL, Cm, CD at the centre of every subspace with at least 50 samples: within 0.05, 0.02 and
  10 % of the truth; and the same at the mean alpha and |beta| of the subspace's samples (``at_data``,
  ``static_share_at_data``): a subspace the campaign crossed in a sliver (0.4-0.7 deg of alpha at one
  edge) has its centre value extrapolated from there, and the two tell a model wrong where it was flown
  from one extrapolated where it was not;
* the held-out stall: Theil U and R^2 of q, and of a_z about its measured mean (a_z itself sits near
  -g, where Theil U is small for any model).

Prints a table and writes the numbers as JSON (``--json``) with the commit (``git rev-parse HEAD``) and
the date.  A maneuver the filter could not estimate, or that diverged, is listed with its message.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from ebm.io import load_aircraft, write_json  # noqa: E402
from ebm.io.formats import read_log  # noqa: E402
from ebm.pipeline import run  # noqa: E402
from common import DERIVATIVES, provenance, validation  # noqa: E402
from jsbsim_campaign import fly_campaign, truth_coefficients, write_campaign  # noqa: E402

DERIVATIVE_MIN_SAMPLES = 100
STATIC_MIN_SAMPLES = 50
DERIVATIVE_TOLERANCE = 0.30  # relative
STATIC_TOLERANCE = {"CL": 0.05, "Cm": 0.02, "CD": 0.10}  # absolute, absolute, relative
#: finite-difference steps: angles and controls [rad], dimensionless rates [-]
STEP = {"alpha": 1e-3, "beta": 1e-3, "de": 1e-3, "da": 1e-3, "dr": 1e-3, "p_hat": 1e-3, "q_hat": 1e-3, "r_hat": 1e-3,
        "alpha_dot_hat": 1e-3}
DEFAULT_HOLDOUT = "12-stall-quasi-steady"


def centre_point(ss) -> dict[str, float]:
    """The evaluation point of a subspace: its middle in alpha and |beta|, rates zero, controls at their means."""
    a, b = ss.centre
    return {"alpha": a, "beta": b, "p_hat": 0.0, "q_hat": 0.0, "r_hat": 0.0, "alpha_dot_hat": 0.0,
            **{c: float(np.mean(ss.data[c])) for c in ("de", "da", "dr")}}


def _central(fn, point, var, coef, h, limits=None):
    """Central difference of ``fn(points)[coef]`` in ``var`` at ``point``; shifted inside ``limits`` (lo, hi)."""
    x0 = point[var]
    lo, hi = x0 - h, x0 + h
    if limits is not None:
        if lo < limits[0]:
            lo, hi = limits[0], limits[0] + 2 * h
        if hi > limits[1]:
            lo, hi = limits[1] - 2 * h, limits[1]
    pts = {k: np.array([v, v]) for k, v in point.items()}
    pts[var] = np.array([lo, hi])
    c = fn(pts)[coef]
    return float((c[1] - c[0]) / (hi - lo))


def derivative(fn, point, coef, variables, limits=None) -> float:
    """The sum of the central differences of ``coef`` in ``variables`` at ``point``."""
    return sum(_central(fn, point, v, coef, STEP[v], (limits or {}).get(v)) for v in variables)


def score(result, holdout: str, truth=truth_coefficients, control_limits=None) -> dict:
    """Every number of the benchmark for a :class:`ebm.pipeline.RunResult` (module docstring)."""
    model = result.model
    derivs, statics = [], []
    for sid, ss in sorted(result.subspaces.items()):
        pt = centre_point(ss)
        if ss.n >= DERIVATIVE_MIN_SAMPLES:
            for name, coef, variables in DERIVATIVES:
                m = derivative(model.evaluate, pt, coef, variables)
                t = derivative(truth, pt, coef, variables, control_limits)
                fit = model.fit(sid, coef)
                terms = [fit.term(v).value for v in variables if fit is not None and fit.status == "fitted" and fit.term(v) is not None]
                own = sum(terms) if terms else None
                derivs.append({"subspace": sid, "samples": ss.n, "derivative": name, "model": m, "truth": t,
                               "relative_error": (m - t) / abs(t) if t else float("nan"),
                               "hit": bool(abs(m - t) <= DERIVATIVE_TOLERANCE * abs(t)),
                               "fit_term": own,
                               "fit_term_hit": None if own is None else bool(abs(own - t) <= DERIVATIVE_TOLERANCE * abs(t))})
        if ss.n >= STATIC_MIN_SAMPLES:
            row = {"subspace": sid, "samples": ss.n, "alpha_deg": float(np.degrees(pt["alpha"])),
                   "beta_deg": float(np.degrees(pt["beta"])), **_statics(model, truth, pt, control_limits)}
            # where the samples are: a subspace the campaign crossed in a sliver is flown there, not at its centre
            at_data = {**pt, "alpha": float(np.mean(ss.data["alpha"])), "beta": float(np.mean(ss.data["beta"]))}
            row["at_data"] = {"alpha_deg": float(np.degrees(at_data["alpha"])), "beta_deg": float(np.degrees(at_data["beta"])),
                              "alpha_range_deg": [float(np.degrees(np.min(ss.data["alpha"]))),
                                                  float(np.degrees(np.max(ss.data["alpha"])))],
                              **_statics(model, truth, at_data, control_limits)}
            statics.append(row)
    out = {"derivatives": derivs, "statics": statics}
    out["derivative_share"] = {name: _share([d for d in derivs if d["derivative"] == name]) for name, _, _ in DERIVATIVES}
    out["derivative_share"]["all"] = _share(derivs)
    selected = [{"hit": d["fit_term_hit"]} for d in derivs if d["fit_term"] is not None]
    out["fit_term_share"] = {**_share(selected), "not_selected": len(derivs) - len(selected)}
    out["static_share"] = {c: _share([{"hit": s[c]["hit"]} for s in statics]) for c in ("CL", "Cm", "CD")}
    out["static_share_at_data"] = {c: _share([{"hit": s["at_data"][c]["hit"]} for s in statics]) for c in ("CL", "Cm", "CD")}
    out["holdout"] = validation(result, holdout)
    return out


def _statics(model, truth, point, control_limits=None) -> dict:
    """CL, Cm, CD of the model and the truth at ``point`` (controls clipped to their travel), each with its error
    (CD relative) and whether it is within :data:`STATIC_TOLERANCE`."""
    one = {k: np.array([v]) for k, v in point.items()}
    for c, (lo, hi) in (control_limits or {}).items():
        if c in one:
            one[c] = np.clip(one[c], lo, hi)
    mv, tv = model.evaluate(one), truth(one)
    out = {}
    for c in ("CL", "Cm", "CD"):
        m, t = float(mv[c][0]), float(tv[c][0])
        err = (m / t - 1.0) if c == "CD" else (m - t)
        out[c] = {"model": m, "truth": t, "error": err, "hit": bool(abs(err) < STATIC_TOLERANCE[c])}
    return out


def _share(rows) -> dict:
    n = len(rows)
    hits = sum(1 for r in rows if r["hit"])
    return {"hits": hits, "total": n, "share": hits / n if n else float("nan")}


def report(numbers: dict) -> str:
    """The benchmark as a text table."""
    lines = []
    c = numbers["campaign"]
    lines.append(f"JSBSim campaign: {c['maneuvers']} maneuvers, {c['samples']} samples, alpha {c['alpha_deg'][0]:.1f} .. "
                 f"{c['alpha_deg'][1]:.1f} deg, beta {c['beta_deg'][0]:.1f} .. {c['beta_deg'][1]:.1f} deg; "
                 f"failed: {len(numbers['failed'])}")
    for f in numbers["failed"]:
        lines.append(f"  FAILED {f['maneuver']}: {f['message']}")
    s = numbers["score"]
    lines.append("")
    lines.append(f"Derivatives at subspace centres (>= {DERIVATIVE_MIN_SAMPLES} samples), hit = within "
                 f"{DERIVATIVE_TOLERANCE:.0%} of JSBSim")
    lines.append(f"{'derivative':>18s} {'hits':>10s} {'share':>6s}   misses: subspace model / truth")
    for name, _, _ in DERIVATIVES:
        sh = s["derivative_share"][name]
        miss = [f"{d['subspace']} {d['model']:.3g}/{d['truth']:.3g}" for d in s["derivatives"]
                if d["derivative"] == name and not d["hit"]]
        lines.append(f"{name:>18s} {sh['hits']:>4d} of {sh['total']:<3d} {sh['share']:>6.2f}   {', '.join(miss)}")
    a = s["derivative_share"]["all"]
    lines.append(f"{'all':>18s} {a['hits']:>4d} of {a['total']:<3d} {a['share']:>6.2f}")
    f = s["fit_term_share"]
    lines.append(f"  the subspace's own fitted term (where the stepwise regression selected it): {f['hits']} of {f['total']} "
                 f"within {DERIVATIVE_TOLERANCE:.0%} ({f['share']:.2f}); not selected: {f['not_selected']}")
    lines.append("")
    lines.append(f"Static coefficients at subspace centres (>= {STATIC_MIN_SAMPLES} samples): CL within 0.05, Cm within 0.02, "
                 f"CD within 10 %")
    lines.append(f"{'subspace':>8s} {'n':>5s} {'alpha':>6s} {'beta':>5s} {'CL model':>9s} {'truth':>7s} {'Cm model':>9s} "
                 f"{'truth':>7s} {'CD model':>9s} {'truth':>7s}")
    def flag(row, c):
        return " " if row[c]["hit"] else "*"

    for r in s["statics"]:
        lines.append(f"{r['subspace']:>8s} {r['samples']:>5d} {r['alpha_deg']:>6.1f} {r['beta_deg']:>5.1f} "
                     f"{r['CL']['model']:>8.3f}{flag(r, 'CL')} {r['CL']['truth']:>7.3f} {r['Cm']['model']:>8.4f}{flag(r, 'Cm')} "
                     f"{r['Cm']['truth']:>7.4f} {r['CD']['model']:>8.4f}{flag(r, 'CD')} {r['CD']['truth']:>7.4f}")
    lines.append("  share: " + ", ".join(f"{c} {v['hits']} of {v['total']} ({v['share']:.2f})" for c, v in s["static_share"].items())
                 + "   (* a miss)")
    lines.append("  at the mean alpha and |beta| of each subspace's samples instead of its centre: "
                 + ", ".join(f"{c} {v['hits']} of {v['total']}" for c, v in s["static_share_at_data"].items()))
    for r in s["statics"]:
        if not all(r[c]["hit"] for c in ("CL", "Cm", "CD")):
            d = r["at_data"]
            lines.append(f"    {r['subspace']}: samples at alpha {d['alpha_range_deg'][0]:.1f} .. {d['alpha_range_deg'][1]:.1f} deg "
                         f"(centre {r['alpha_deg']:.1f}), mean |beta| {d['beta_deg']:.1f} (centre {r['beta_deg']:.1f}); there: "
                         + ", ".join(f"{c} {d[c]['model']:.4g} / {d[c]['truth']:.4g}" + ("" if d[c]["hit"] else " *")
                                     for c in ("CL", "Cm", "CD")))
    lines.append("")
    h = s["holdout"]
    if h.get("estimated"):
        lines.append(f"Held-out {h['maneuver']}: q Theil U {h['q']['theil']:.3f}, R^2 {h['q']['r2']:.3f}; "
                     f"a_z about its mean Theil U {h['az']['theil']:.3f}, R^2 {h['az']['r2']:.3f}"
                     + (f"; the flight left the envelope at {h['stopped_at_s']:.1f} s" if h["stopped_at_s"] is not None else ""))
    else:
        lines.append(f"Held-out {h['maneuver']}: not estimated")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__)
    ap.add_argument("--out", type=Path, default=HERE / "out" / "jsbsim", help="campaign folder (default benchmarks/out/jsbsim)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--holdout", default=DEFAULT_HOLDOUT, help=f"the stall held out of the modeling (default {DEFAULT_HOLDOUT})")
    ap.add_argument("--json", type=Path, default=None, help="write the numbers here (e.g. benchmarks/jsbsim_accuracy.json)")
    a = ap.parse_args(argv)
    print(f"flying the JSBSim campaign (seed {a.seed}) into {a.out}", file=sys.stderr)
    campaign = fly_campaign(seed=a.seed)
    write_campaign(a.out, campaign, force=True)
    aircraft = load_aircraft(a.out / "aircraft.json")
    logs = [read_log(p) for p in sorted((a.out / "logs").glob("*.csv"))]
    print(f"running ebm on {len(logs)} logs, holding out {a.holdout}", file=sys.stderr)
    result = run(logs, aircraft, holdout=[a.holdout])
    limits = {c: campaign.jsbsim.control_range(c) for c in ("de", "da", "dr")}
    cov = campaign.coverage()
    numbers = {
        # the commit, and whether tracked files had changed since (the numbers are of the working tree)
        **provenance(),
        "seed": a.seed,
        "jsbsim_version": campaign.jsbsim.version,
        "campaign": {"maneuvers": len(campaign.maneuvers), "samples": cov["samples"], "alpha_deg": cov["alpha_deg"],
                     "beta_deg": cov["beta_deg"], "samples_beyond_CL_peak": cov["samples_beyond_CL_peak"],
                     "table1_counts": cov["table1_counts"]["counts"]},
        "modeled_counts": result.counts.as_dict()["counts"],
        "failed": [{"maneuver": n, "message": m} for n, m in result.failed],
        "score": score(result, a.holdout, control_limits=limits),
    }
    print(report(numbers))
    if a.json:
        write_json(a.json, numbers)
        print(f"wrote {a.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
