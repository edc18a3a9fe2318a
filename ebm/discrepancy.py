"""Where the identified model and the recording disagree: the three layers of evidence.

* **Estimation** (the filter's innovations, per maneuver and channel): the
  bias of the normalised innovation ``nu / sigma`` (a z statistic on the
  effective number of samples), its whiteness (Ljung-Box Q over
  ``lags`` lags, chi-square), the time windows where the windowed NIS
  leaves its chi-square bound, and the flight variable or unused log channel
  the innovations correlate with most (``kind`` 'correlation': a signal the
  model should have used; Bartlett's variance of a correlation between two
  autocorrelated series, ``(1 + 2 sum_k rho_x,k rho_y,k) / n``).
* **Modeling** (the equation-error residuals of the per-subspace fits): the
  lack of fit of each fit (:mod:`ebm.regression`), with the subspaces.
* **Output** (the validation flights): per maneuver and channel the Theil
  coefficient, and the windows where the simulation leaves the recording by
  more than the innovation sigma allows.

Every item carries a statistic and its p-value under the noise the model
assumes.  Autocorrelated residuals are judged on an effective sample size
``n / tau`` with ``tau = 1 + 2 sum_k rho_k`` over the positive
autocorrelations (lags 1-``lags``), so a coloured but unbiased channel is not
called biased.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = ["Evidence", "locate", "effective_factor", "normalised_innovations", "innovation_windows"]


@dataclass(frozen=True)
class Evidence:
    """One located mismatch.

    ``layer``: 'estimation', 'modeling' or 'output'; ``kind``: what was tested
    ('bias', 'colour', 'nis-window', 'lack-of-fit', 'output-error', or a
    hypothesis' signature); ``windows``: (maneuver, start [s], end [s]).
    """

    layer: str
    kind: str
    statistic: float
    p_value: float
    description: str
    maneuvers: tuple[str, ...] = ()
    channels: tuple[str, ...] = ()
    subspaces: tuple[str, ...] = ()
    windows: tuple[tuple[str, float, float], ...] = ()

    def to_dict(self) -> dict:
        return {"layer": self.layer, "kind": self.kind, "statistic": self.statistic, "p_value": self.p_value,
                "description": self.description, "maneuvers": list(self.maneuvers), "channels": list(self.channels),
                "subspaces": list(self.subspaces),
                "windows": [{"maneuver": m, "start_s": a, "end_s": b} for m, a, b in self.windows]}


def _autocorrelation(z: np.ndarray, lags: int) -> np.ndarray:
    """Autocorrelation of ``z`` at lags 1..``lags`` over the samples where both ends are finite."""
    z = z - np.nanmean(z)
    var = np.nanmean(z * z)
    out = np.zeros(lags)
    if not var > 0:
        return out
    for k in range(1, lags + 1):
        a, b = z[:-k], z[k:]
        ok = np.isfinite(a) & np.isfinite(b)
        out[k - 1] = np.mean(a[ok] * b[ok]) / var if ok.sum() > 2 else 0.0
    return out


def effective_factor(z: np.ndarray, lags: int = 10) -> float:
    """``tau = 1 + 2 sum max(rho_k, 0)``: how many samples of ``z`` count as one independent sample."""
    rho = _autocorrelation(np.asarray(z, dtype=float), lags)
    return float(1.0 + 2.0 * np.sum(np.clip(rho, 0.0, None)))


def normalised_innovations(sh) -> dict[str, np.ndarray]:
    """``nu / sigma`` per channel of a smoothed history (NaN where the channel was missing)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        z = sh.innovation / sh.innovation_sigma
    return {ch: z[:, j] for j, ch in enumerate(sh.channels)}


def innovation_windows(t: np.ndarray, z: np.ndarray, window_s: float = 1.0, significance: float = 1e-3,
                       min_seconds: float = 1.0) -> list[tuple[float, float, float]]:
    """Windows where the mean of ``z^2`` over ``window_s`` exceeds its chi-square bound: (start, end, worst mean)."""
    dt = float(np.median(np.diff(t)))
    w = max(2, int(round(window_s / dt)))
    zz = np.where(np.isfinite(z), z * z, np.nan)
    kernel = np.ones(w)
    cnt = np.convolve(np.isfinite(zz).astype(float), kernel, mode="same")
    tot = np.convolve(np.nan_to_num(zz), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = tot / cnt
    bound = stats.chi2.ppf(1.0 - significance, w) / w
    out = mean > bound
    windows = []
    k = 0
    n = t.size
    while k < n:
        if out[k]:
            j = k
            while j + 1 < n and out[j + 1]:
                j += 1
            if t[j] - t[k] >= min_seconds - 1e-9:
                windows.append((float(t[k]), float(t[j]), float(np.nanmax(mean[k:j + 1]))))
            k = j + 1
        else:
            k += 1
    return windows


@dataclass(frozen=True)
class LocateConfig:
    """Thresholds of :func:`locate`: report what is less likely than ``significance`` under the assumed noise."""

    significance: float = 1e-3
    lags: int = 10
    window_seconds: float = 1.0
    min_window_seconds: float = 1.0
    output_theil: float = 0.35
    #: a correlation is reported when significant and at least this large
    min_correlation: float = 0.3
    correlation_lags: int = 50


#: flight variables of a coefficient history the innovations are tested against
_SIGNALS = ("alpha", "beta", "V", "p_hat", "q_hat", "r_hat", "alpha_dot_hat")


def _correlations(result, config: LocateConfig) -> list[Evidence]:
    """Per maneuver and channel, the signal (flight variable, control, or a log channel the model does not
    use) most correlated with the normalised innovations, where significant and at least
    ``min_correlation``."""
    from .maneuver import channel_quantity

    histories = {h.maneuver: h for h in getattr(result, "histories", ())}
    found = []
    for sh in list(result.smoothed) + list(result.diverged):
        signals = {}
        h = histories.get(sh.name)
        if h is not None:
            signals.update({k: np.asarray(h[k], float) for k in _SIGNALS + tuple(result.aircraft.controls)
                            if k in h.data})
        m = sh.maneuver
        for c in m.channels:
            if channel_quantity(c, result.aircraft.controls) is None:  # a channel the model does not use
                signals[f"log channel '{c}'"] = np.asarray(m[c], float)
        rho_s = {k: _autocorrelation(v, config.correlation_lags) for k, v in signals.items() if np.nanstd(v) > 0}
        for ch, z in normalised_innovations(sh).items():
            rho_z = _autocorrelation(z, config.correlation_lags)
            best = None
            for k, rs in rho_s.items():
                v = signals[k]
                ok = np.isfinite(z) & np.isfinite(v)
                n = int(ok.sum())
                if n < 50:
                    continue
                r = float(np.corrcoef(z[ok], v[ok])[0, 1])
                n_eff = n / max(1.0 + 2.0 * float(np.sum(rho_z * rs)), 1.0)
                p = float(2 * stats.norm.sf(abs(r) * np.sqrt(n_eff)))
                if abs(r) >= config.min_correlation and p < config.significance and (best is None or p < best[2]):
                    best = (k, r, p, n_eff)
            if best is not None:
                k, r, p, n_eff = best
                found.append(Evidence("estimation", "correlation", r, p,
                                      f"{sh.name}: {ch} innovations follow {k} (r = {r:+.2f} on {n_eff:.0f} "
                                      f"effective samples)", (sh.name,), (ch,)))
    return found


def locate(result, config: LocateConfig = LocateConfig()) -> list[Evidence]:
    """All located mismatches of a :class:`~ebm.pipeline.RunResult`, the least likely first."""
    found: list[Evidence] = []
    for sh in list(result.smoothed) + list(result.diverged):
        for ch, z in normalised_innovations(sh).items():
            ok = np.isfinite(z)
            n = int(ok.sum())
            if n < 20:
                continue
            tau = effective_factor(z, config.lags)
            n_eff = max(n / tau, 2.0)
            mean = float(np.mean(z[ok]))
            zstat = mean * np.sqrt(n_eff) / max(float(np.std(z[ok])), 1e-12)
            p_bias = float(2 * stats.norm.sf(abs(zstat)))
            if p_bias < config.significance:
                found.append(Evidence("estimation", "bias", zstat, p_bias,
                                      f"{sh.name}: {ch} innovations have mean {mean:+.2f} sigma "
                                      f"(z = {zstat:.1f} on {n_eff:.0f} effective samples)",
                                      (sh.name,), (ch,)))
            rho = _autocorrelation(z, config.lags)
            Q = float(n * (n + 2) * np.sum(rho**2 / (n - np.arange(1, config.lags + 1))))
            p_col = float(stats.chi2.sf(Q, config.lags))
            if p_col < config.significance and np.max(np.abs(rho)) > 0.5:
                found.append(Evidence("estimation", "colour", Q, p_col,
                                      f"{sh.name}: {ch} innovations are coloured (lag-1 autocorrelation "
                                      f"{rho[0]:+.2f}; Ljung-Box Q = {Q:.0f} over {config.lags} lags)",
                                      (sh.name,), (ch,)))
            for a, b, worst in innovation_windows(sh.t, z, config.window_seconds, config.significance,
                                                  config.min_window_seconds):
                w = max(2, int(round(config.window_seconds / float(np.median(np.diff(sh.t))))))
                p = float(stats.chi2.sf(worst * w, w))
                found.append(Evidence("estimation", "nis-window", worst, p,
                                      f"{sh.name}: {ch} innovations {worst:.1f} x their predicted variance "
                                      f"from {a:.1f} to {b:.1f} s", (sh.name,), (ch,), windows=((sh.name, a, b),)))
    found += _correlations(result, config)
    for (sid, coef), fit in result.model.fits.items():
        if fit.status == "fitted" and not fit.adequate:
            ratio = fit.lack_of_fit
            dof = max(fit.n - len(fit.terms) - 1, 1)
            # residual variance ratio^2 on dof / tau degrees of freedom: chi-square of the excess
            tau = 5.0
            p = float(stats.chi2.sf(ratio**2 * dof / tau, dof / tau))
            found.append(Evidence("modeling", "lack-of-fit", ratio, p,
                                  f"{coef} in {sid}: residual {ratio:.1f} x the estimation sigma", subspaces=(sid,),
                                  channels=(coef,)))
    for v, sim in zip(result.validation, result.simulations):
        for c in v.channels:
            if c.theil > config.output_theil:
                found.append(Evidence("output", "output-error", c.theil, float("nan"),
                                      f"{v.maneuver}: simulated {c.channel} departs from the recording "
                                      f"(Theil U {c.theil:.2f})", (v.maneuver,), (c.channel,)))
    found.sort(key=lambda e: (np.nan_to_num(e.p_value, nan=1.0), -abs(e.statistic)))
    return found
