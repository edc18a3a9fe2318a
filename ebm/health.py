"""Filter health: normalised innovations, chi-square bounds, divergence and whiteness.

For each channel the normalised innovation squared ``nu^2 / D_ii`` of a
consistent filter is chi-square with one degree of freedom.  Summed over a
sliding window of ``window_seconds`` it is chi-square with as many degrees of
freedom as samples used; the window is *out of bounds* when the sum exceeds
the ``1 - significance`` quantile.  A channel that stays out of bounds for
longer than ``max_excursion_seconds`` means the filter has diverged (or the
data contradict the model): the run is reported as diverged, with the time
the excursion began and the channel, instead of smoothed numbers that look
fine.

Whiteness: the autocorrelation of each channel's normalised innovation at
lags 1..``whiteness_lags``; a white sequence keeps it within +-1.96/sqrt(N)
at 95 % of the lags.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from .ekf import FilterResult

__all__ = ["HealthConfig", "ChannelHealth", "Health", "assess"]


@dataclass(frozen=True)
class HealthConfig:
    """Thresholds of the health checks (defaults documented in the module)."""

    window_seconds: float = 1.0
    significance: float = 1e-3
    max_excursion_seconds: float = 2.0
    whiteness_lags: int = 10


@dataclass(frozen=True)
class ChannelHealth:
    """One channel: mean NIS (1 when consistent), innovation RMS over its predicted sigma,
    autocorrelation of the normalised innovation at lags 1.., the share of lags outside the
    95 % white-noise band, and the longest out-of-bounds excursion (start, duration [s])."""

    channel: str
    samples: int
    nis_mean: float
    rms_ratio: float
    autocorrelation: np.ndarray
    nonwhite_share: float
    longest_excursion_start: float | None
    longest_excursion_seconds: float


@dataclass(frozen=True)
class Health:
    """The verdict of a run: ``diverged`` with the ``time`` [s] and ``channel``, and per-channel details."""

    diverged: bool
    time: float | None
    channel: str | None
    message: str
    channels: tuple[ChannelHealth, ...]
    nis: np.ndarray  # (N,) total normalised innovation squared per sample
    nis_window: np.ndarray  # (N, m) per channel, summed over the trailing window

    def channel_health(self, name: str) -> ChannelHealth:
        for c in self.channels:
            if c.channel == name:
                return c
        raise KeyError(name)


def _runs(mask: np.ndarray):
    """(start, length) of each run of True in ``mask``."""
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    return list(zip(starts, ends - starts))


def assess(result: FilterResult, channels, config: HealthConfig = HealthConfig()) -> Health:
    """Health of a filter run over ``channels`` (names of the measurement vector)."""
    t = result.t
    N, m = result.innovation.shape
    dt = float(np.median(np.diff(t))) if N > 1 else 1.0
    W = max(1, int(round(config.window_seconds / dt)))
    sig = result.innovation_sigma
    e = result.innovation / sig  # normalised innovation, NaN where unused
    e2 = np.where(result.used, e * e, 0.0)
    count = result.used.astype(float)
    csum = np.cumsum(np.vstack([np.zeros((1, m)), e2]), axis=0)
    ccount = np.cumsum(np.vstack([np.zeros((1, m)), count]), axis=0)
    lo = np.maximum(np.arange(N) - W + 1, 0)
    win = csum[1:] - csum[lo]
    dof = ccount[1:] - ccount[lo]
    bound = np.where(dof > 0, stats.chi2.ppf(1.0 - config.significance, np.maximum(dof, 1)), np.inf)
    out = (win > bound) & (dof >= max(1, W // 2))
    total = np.nansum(np.where(result.used, e * e, np.nan), axis=1)
    chans = []
    worst = (0.0, None, None)
    for j, name in enumerate(channels):
        ej = e[result.used[:, j], j]
        n_used = ej.size
        if n_used > 2:
            ec = ej - ej.mean()
            denom = float(ec @ ec)
            lags = range(1, min(config.whiteness_lags, n_used - 1) + 1)
            acf = np.array([float(ec[:-k] @ ec[k:]) / denom if denom > 0 else 0.0 for k in lags])
            nonwhite = float(np.mean(np.abs(acf) > 1.96 / np.sqrt(n_used))) if acf.size else 0.0
        else:
            acf, nonwhite = np.zeros(0), 0.0
        runs = _runs(out[:, j])
        if runs:
            start, length = max(runs, key=lambda r: r[1])
            # the excursion starts where its first out-of-bounds window starts
            begin, seconds = float(t[max(start - W + 1, 0)]), float(length * dt)
        else:
            begin, seconds = None, 0.0
        if seconds > worst[0]:
            worst = (seconds, begin, name)
        chans.append(ChannelHealth(
            channel=name, samples=n_used,
            nis_mean=float(np.mean(ej**2)) if n_used else float("nan"),
            rms_ratio=float(np.sqrt(np.mean(ej**2))) if n_used else float("nan"),
            autocorrelation=acf, nonwhite_share=nonwhite,
            longest_excursion_start=begin, longest_excursion_seconds=seconds,
        ))
    diverged = worst[0] > config.max_excursion_seconds
    if diverged:
        message = (f"diverged: channel {worst[2]} left the chi-square bound at t = {worst[1]:.2f} s "
                   f"for {worst[0]:.2f} s (limit {config.max_excursion_seconds:g} s)")
    else:
        message = "healthy: no channel out of its chi-square bound for more than " f"{config.max_excursion_seconds:g} s"
    return Health(diverged, worst[1] if diverged else None, worst[2] if diverged else None, message,
                  tuple(chans), total, win)
