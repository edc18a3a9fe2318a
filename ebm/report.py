"""The HTML report of a run: one self-contained page (figures embedded, no network) that a flight-test
engineer opens from the file system.

:func:`report_facts` gathers what the page shows from a :class:`~ebm.pipeline.RunResult` (the campaign
summary and the Table-1 sample counts), the results tables (``coefficients.json``, ``validation.json``
and ``diagnosis.json`` as dicts) and the figures as PNG bytes; :func:`render_report` turns those facts into
the page through the Jinja2 template ``ebm/templates/report.html.j2`` (autoescaped).  Writing the file is
:func:`ebm.io.write_report`'s job.

Sections, each an element with its id: ``summary`` (aircraft, maneuvers: samples, duration, alpha and
sideslip ranges, health, role), ``subspaces`` (the Table-1 counts as a grid coloured by the sample count),
``figures`` (the paper's figure set), ``coefficients`` (per subspace, each coefficient's terms with value,
standard error and partial F, and the fit's R^2, s^2 and lack of fit), ``validation`` (per maneuver and
channel Theil U and RMS) and ``diagnosis`` (findings with parameters, test and held-out fit before and
after, their figures, and the unexplained mismatches).
"""
from __future__ import annotations

import base64
import math
from datetime import datetime, timezone

import numpy as np

from . import __version__
from .units import display

__all__ = ["report_facts", "render_report", "count_colour", "theil_colour"]

#: the units of the validation channels' RMS
_CHANNEL_UNITS = {"ax": "m/s^2", "ay": "m/s^2", "az": "m/s^2", "pdot": "rad/s^2", "qdot": "rad/s^2",
                  "rdot": "rad/s^2", "p": "rad/s", "q": "rad/s", "r": "rad/s", "V": "m/s", "h": "m"}


def count_colour(n: int, most: int) -> str:
    """A cell's background for ``n`` samples when the fullest cell holds ``most``: white for none, then
    light to deep blue on a log scale."""
    if n <= 0 or most <= 0:
        return "#ffffff"
    share = math.log1p(n) / math.log1p(max(most, 1))
    lightness = 95 - 55 * share
    return f"hsl(210, 70%, {lightness:.0f}%)"


def theil_colour(u) -> str:
    """Green (U = 0, a perfect match) through amber to red (U >= 0.5) for a Theil inequality coefficient."""
    if u is None or not np.isfinite(u):
        return "#eeeeee"
    hue = 120 * (1 - min(max(float(u), 0.0), 0.5) / 0.5)
    return f"hsl({hue:.0f}, 65%, 80%)"


def report_facts(result, coefficients: dict, validation: dict, diagnosis: dict | None,
                 figures: dict[str, bytes], noise: dict | None = None) -> dict:
    """Everything the page shows, as plain values: ``result`` a RunResult; ``coefficients``, ``validation``,
    ``diagnosis`` and ``noise`` the results folder's tables (``diagnosis`` None when the run was not diagnosed);
    ``figures`` {stem: PNG bytes} (the paper's and the diagnosis' figures)."""
    ac = result.aircraft
    roles = {}
    for sh in result.smoothed:
        roles[sh.name] = "held out" if sh.name in result.holdout else "modeled"
    for sh in result.diverged:
        roles[sh.name] = "diverged (left out)"
    health = {sh.name: sh.health.message for sh in list(result.smoothed) + list(result.diverged)}
    maneuvers = []
    for sh in list(result.smoothed) + list(result.diverged):
        u, v, w = sh.state("u"), sh.state("v"), sh.state("w")
        alpha = np.degrees(np.arctan2(w, u))
        beta = np.degrees(np.abs(np.arcsin(np.clip(v / np.sqrt(u * u + v * v + w * w), -1.0, 1.0))))
        maneuvers.append({"name": sh.name, "samples": int(sh.t.size), "duration_s": float(sh.t[-1] - sh.t[0]),
                          "alpha_min_deg": float(np.nanmin(alpha)), "alpha_max_deg": float(np.nanmax(alpha)),
                          "beta_max_deg": float(np.nanmax(beta)), "health": health[sh.name],
                          "role": roles[sh.name]})
    failed = [{"name": n, "reason": r} for n, r in result.failed if n not in roles]

    g = result.model.grid
    counts = np.asarray(result.counts.counts)
    most = int(counts.max()) if counts.size else 0
    rows = []
    for i in range(g.shape[0]):
        cells = []
        for j in range(g.shape[1]):
            sid = g.subspace_id(i, j)
            n = int(counts[i, j])
            colour = count_colour(n, most)
            dark = colour.startswith("hsl") and float(colour.rsplit(",", 1)[1].strip(" %)")) < 60
            cells.append({"id": sid, "samples": n, "colour": colour, "ink": "#ffffff" if dark else "#1d2733"})
        rows.append({"label": f"{np.degrees(g.beta_edges[i]):.0f}..{np.degrees(g.beta_edges[i + 1]):.0f}",
                     "cells": cells})
    alpha_labels = [f"{np.degrees(g.alpha_edges[j]):.0f}..{np.degrees(g.alpha_edges[j + 1]):.0f}"
                    for j in range(g.shape[1])]

    def png(stem):
        return "data:image/png;base64," + base64.b64encode(figures[stem]).decode("ascii")

    paper = [{"stem": s, "src": png(s)} for s in sorted(figures) if s.startswith("fig")]
    subspaces = [e for e in coefficients["subspaces"] if e["coefficients"]]
    channels = sorted({ch for v in validation["maneuvers"] for ch in v["channels"]},  # the same order every run
                      key=lambda c: (list(_CHANNEL_UNITS).index(c) if c in _CHANNEL_UNITS else 99, c))
    findings = []
    if diagnosis is not None:
        for f in diagnosis["findings"]:
            figs = [{"stem": s, "src": png(s)} for s in sorted(figures)
                    if s == f"diagnosis-{f['effect']}" or s.startswith(f"diagnosis-{f['effect']}-")]
            findings.append({**f, "figures": figs})
    return {
        "title": f"EBM report: {ac.name}",
        "generated": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "version": __version__,
        "aircraft": {"name": ac.name, "mass_kg": ac.mass, "wing_area_m2": ac.wing_area, "span_m": ac.span,
                     "chord_m": ac.chord, "controls": list(ac.controls)},
        "maneuvers": maneuvers, "failed": failed, "holdout": list(result.holdout),
        "grid": {"alpha_labels": alpha_labels, "rows": rows, "fold": g.fold_sideslip,
                 "inside": int(counts.sum()), "outside": int(result.counts.outside), "most": most},
        "paper_figures": paper,
        "subspaces": subspaces,
        "validation": validation, "channels": channels, "channel_units": _CHANNEL_UNITS,
        "diagnosis": diagnosis, "findings": findings,
        "noise": _noise_rows(noise),
        "fits_made": sum(1 for e in coefficients["subspaces"] for f in e["coefficients"].values()
                         if f["status"] == "fitted"),
        "fits_total": sum(len(e["coefficients"]) for e in coefficients["subspaces"]),
    }


def _noise_rows(noise: dict | None) -> list[dict]:
    """The noise section's rows: per maneuver, each channel's sigma (display units; estimated ones marked),
    the bandwidth factors of the force and moment processes, the likelihood gain, and the calibrations."""
    rows = []
    for m in (noise or {}).get("maneuvers", []):
        chans = []
        for c, ch in m["channels"].items():
            v, unit = display(ch["sigma"], ch["unit"])
            v0, _ = display(ch.get("sigma_start"), ch["unit"])
            chans.append({"channel": c, "sigma": v, "start": v0, "unit": unit, "estimated": ch["estimated"]})
        cals = []
        for name, c in m["calibrations"].items():
            v, unit = display(c["value"], c["unit"])
            s_, _ = display(c["sigma"], c["unit"])
            cals.append({"name": name, "value": v, "sigma": s_, "unit": unit, "separable": c["separable"]})
        gain = None
        if m.get("estimated"):
            gain = m["nll_start"] - m["nll_final"]
        rows.append({"maneuver": m["maneuver"], "estimated": m["estimated"], "channels": chans,
                     "process": {g: p["bandwidth_ratio"] for g, p in m.get("process", {}).items()
                                 if p.get("bandwidth_ratio") is not None},  # the Gauss-Markov ones
                     "gain": gain, "message": m.get("message", ""), "calibrations": cals,
                     "excursions": m["excursions"]})
    return rows


def _num(x, digits: int = 4) -> str:
    """A number for the page: ``digits`` significant digits, a dash for none."""
    if x is None:
        return "–"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not np.isfinite(v):
        return "–"
    return f"{v:.{digits}g}"


def render_report(facts: dict) -> str:
    """The page's HTML for :func:`report_facts`' ``facts``."""
    import jinja2

    env = jinja2.Environment(loader=jinja2.PackageLoader("ebm", "templates"), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    env.filters["num"] = _num
    env.globals["theil_colour"] = theil_colour
    return env.get_template("report.html.j2").render(**facts)
