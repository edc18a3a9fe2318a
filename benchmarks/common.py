"""What the accuracy benchmarks share: the derivatives they score, the validation of a held-out maneuver,
and the provenance written with their numbers."""
from __future__ import annotations

import subprocess
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ebm.validation import theil

ROOT = Path(__file__).resolve().parent.parent

#: (name, coefficient, variables whose derivatives add up): the derivatives of issue 19's acceptance
DERIVATIVES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("Cm_alpha", "Cm", ("alpha",)),
    ("Cm_de", "Cm", ("de",)),
    ("Cm_q+Cm_alphadot", "Cm", ("q_hat", "alpha_dot_hat")),
    ("Cl_p", "Cl", ("p_hat",)),
    ("Cl_da", "Cl", ("da",)),
    ("Cl_beta", "Cl", ("beta",)),
    ("Cn_beta", "Cn", ("beta",)),
    ("Cn_dr", "Cn", ("dr",)),
    ("Cn_r", "Cn", ("r_hat",)),
)


def validation(result, name: str) -> dict:
    """Theil U and R^2 of q, and of a_z about its measured mean (a_z sits near -g, where Theil U is small
    for any model), on maneuver ``name``'s validation flight in ``result`` (an ebm.pipeline.RunResult)."""
    sims = {s.name: s for s in result.simulations}
    vals = {v.maneuver: v for v in result.validation}
    if name not in sims:
        return {"maneuver": name, "estimated": False}
    sim, val = sims[name], vals[name]
    sh = next(s for s in result.smoothed if s.name == name)
    out = {"maneuver": name, "estimated": True, "held_out": val.held_out, "stopped_at_s": val.stopped_at,
           "message": val.message}
    for ch in ("q", "az"):
        y = sim.y[:, sim.channels.index(ch)]
        z = np.asarray(sh.maneuver[ch], dtype=float)
        ok = np.isfinite(y) & np.isfinite(z)
        zbar = float(np.mean(z[ok])) if ch == "az" else 0.0
        e = y[ok] - z[ok]
        sst = float(np.sum((z[ok] - z[ok].mean()) ** 2))
        out[ch] = {"theil": theil(y[ok] - zbar, z[ok] - zbar), "r2": 1.0 - float(e @ e) / sst,
                   "rms": float(np.sqrt(np.mean(e * e))), "about_mean": ch == "az", "samples": int(ok.sum())}
    return out


def git(*args) -> str | None:
    """``git args`` in this repository, its output; None where git or the repository is not there."""
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def provenance() -> dict:
    """The commit, whether tracked files had uncommitted changes, and the date (UTC) of a benchmark's numbers."""
    return {"commit": git("rev-parse", "HEAD") or "unknown",
            "uncommitted_changes": bool(git("status", "--porcelain", "--untracked-files=no")),
            "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}
