"""Filter health: normalised innovations, chi-square bounds, divergence and whiteness.

For each channel the normalised innovation squared ``nu^2 / D_ii`` of a
consistent filter is chi-square with one degree of freedom.  Summed over a
sliding window of ``window_seconds`` it is chi-square with as many degrees of
freedom as samples used; the window is *out of bounds* when the sum exceeds
the ``1 - significance`` quantile.  An *excursion* is a run of out-of-bounds
windows; its duration is net of the window length (a single outlier makes an
excursion of one sample).

Real recordings leave their bounds for a while where the data and the model
briefly disagree (a stall's buffet, a static-pressure error at high angle of
attack, a gust) and come back; a filter that has diverged, or data that
contradict the model throughout, do not.  The verdict tells the two apart:

* *diverged* (the run is refused): a channel is out of bounds for more than
  ``max_excursion_share`` (25 %) of the record in excursions longer than
  ``max_excursion_seconds`` (2 s), or one such excursion lasts to the end of the
  record (the filter never came back).  The report names the channel and the
  time the evidence became significant, instead of smoothed numbers that look
  fine.
* *outside its bounds* (kept, with a warning): a channel has excursions longer
  than ``max_excursion_seconds`` but is not diverged; every such window is
  listed (channel, start, duration) in :attr:`Health.excursions` and the
  message, so a user sees where the estimates are less trustworthy.

The total normalised innovation squared per sample, ``nu^T D^-1 nu`` over the
used channels, is chi-square with as many degrees of freedom as channels.

Whiteness: the autocorrelation of each channel's normalised innovation at
lags 1..``whiteness_lags`` samples, from the pairs of samples both present;
a white sequence keeps it within +-1.96/sqrt(pairs) at 95 % of the lags.
An autocorrelation beyond ``whiteness_warning`` (0.5) at any lag is more
than a filter that over-tracks white noise can produce (its lag-1 value tends
to -0.5): the innovations carry structure the model misses, or the filter
lags the data.  That is reported as a warning, not as divergence.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from .ekf import FilterResult

__all__ = ["HealthConfig", "ChannelHealth", "Excursion", "Health", "assess", "autocorrelation"]


@dataclass(frozen=True)
class HealthConfig:
    """Thresholds of the health checks (defaults documented in the module)."""

    window_seconds: float = 1.0
    significance: float = 1e-3
    max_excursion_seconds: float = 2.0
    max_excursion_share: float = 0.25
    whiteness_lags: int = 10
    whiteness_warning: float = 0.5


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
    #: seconds out of bounds in excursions longer than ``max_excursion_seconds``, and their share of the record
    long_excursion_seconds: float = 0.0
    long_excursion_share: float = 0.0


@dataclass(frozen=True)
class Excursion:
    """A window where a channel stayed out of its chi-square bound longer than ``max_excursion_seconds``:
    from ``start`` [s] for ``seconds`` (net of the window length)."""

    channel: str
    start: float
    seconds: float


@dataclass(frozen=True)
class Health:
    """The verdict of a run: ``diverged`` with the ``time`` [s] and ``channel``, and per-channel details.

    ``excursions`` are the long excursions of a run that is kept (not diverged): the windows where
    its estimates are less trustworthy (module docstring).
    """

    diverged: bool
    time: float | None
    channel: str | None
    message: str
    channels: tuple[ChannelHealth, ...]
    nis: np.ndarray  # (N,) total normalised innovation squared per sample (NaN: no channel used)
    nis_window: np.ndarray  # (N, m) per channel, summed over the trailing window
    nonwhite_channels: tuple[str, ...] = ()  # channels whose innovations are far from white
    excursions: tuple[Excursion, ...] = ()
    max_excursion_seconds: float = 2.0  # the length an excursion must exceed to be listed [s]

    @property
    def outside_bounds(self) -> bool:
        """Kept, but with windows outside the bounds (:attr:`excursions`)."""
        return not self.diverged and bool(self.excursions)

    @property
    def excursion_text(self) -> str:
        """The listed excursions in words ('outside its bounds for more than 2 s in p from t = ...'); '' without."""
        return _excursion_text(self.excursions, self.max_excursion_seconds)

    def channel_health(self, name: str) -> ChannelHealth:
        for c in self.channels:
            if c.channel == name:
                return c
        raise KeyError(name)


def _excursion_text(excursions, max_seconds: float) -> str:
    if not excursions:
        return ""
    return (f"outside its bounds for more than {max_seconds:g} s in "
            + "; ".join(f"{e.channel} from t = {e.start:.2f} s for {e.seconds:.2f} s" for e in excursions)
            + " (estimates there less trustworthy)")


def _runs(mask: np.ndarray):
    """(start, length) of each run of True in ``mask``."""
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    return list(zip(starts, ends - starts))


def autocorrelation(e: np.ndarray, lags: int) -> tuple[np.ndarray, np.ndarray]:
    """Autocorrelation of ``e`` (N,) at lags 1..``lags`` samples over the pairs both finite; and the pair counts.

    Missing samples (NaN) keep their place in time, so a lag is a time lag.
    """
    ok = np.isfinite(e)
    ec = np.where(ok, e - (np.mean(e[ok]) if ok.any() else 0.0), 0.0)
    rho, pairs = np.zeros(lags), np.zeros(lags, dtype=int)
    for k in range(1, lags + 1):
        both = ok[:-k] & ok[k:]
        n = int(both.sum())
        pairs[k - 1] = n
        if n > 1:
            a, b = ec[:-k][both], ec[k:][both]
            den = np.sqrt(float(a @ a) * float(b @ b))
            rho[k - 1] = float(a @ b) / den if den > 0 else 0.0
    return rho, pairs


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
    chans = []
    worst = (0.0, None, None)
    nonwhite_channels = []
    long_runs = []  # (channel, start time, seconds, reaches the end)
    duration = float(t[-1] - t[0] + dt) if N else 0.0
    L = config.whiteness_lags
    for j, name in enumerate(channels):
        ej = np.where(result.used[:, j], e[:, j], np.nan)
        n_used = int(result.used[:, j].sum())
        acf, pairs = autocorrelation(ej, min(L, max(N - 1, 1)))
        valid = pairs > 1
        nonwhite = float(np.mean(np.abs(acf[valid]) > 1.96 / np.sqrt(pairs[valid]))) if valid.any() else 0.0
        if acf.size and np.max(np.abs(acf)) > config.whiteness_warning:
            nonwhite_channels.append(name)
        runs = _runs(out[:, j])
        # the evidence is significant from the first out-of-bounds window's last sample; a run of
        # windows lasts W - 1 samples longer than the bad data it contains
        timed = [(float(t[start]), float(max(length - W + 1, 1) * dt), start + length >= N) for start, length in runs]
        if timed:
            begin, seconds, _ = max(timed, key=lambda r: r[1])
        else:
            begin, seconds = None, 0.0
        long_ = [r for r in timed if r[1] > config.max_excursion_seconds]
        long_seconds = float(sum(r[1] for r in long_))
        share = long_seconds / duration if duration > 0 else 0.0
        long_runs.extend((name, *r) for r in long_)
        if share > config.max_excursion_share or any(r[2] for r in long_):
            key = max(long_, key=lambda r: r[1])
            if worst[1] is None or share > worst[0]:
                worst = (share, key[0], name, key[1], long_seconds)
        used_e = ej[np.isfinite(ej)]
        chans.append(ChannelHealth(
            channel=name, samples=n_used,
            nis_mean=float(np.mean(used_e**2)) if n_used else float("nan"),
            rms_ratio=float(np.sqrt(np.mean(used_e**2))) if n_used else float("nan"),
            autocorrelation=acf, nonwhite_share=nonwhite,
            longest_excursion_start=begin, longest_excursion_seconds=seconds,
            long_excursion_seconds=long_seconds, long_excursion_share=share,
        ))
    diverged = worst[1] is not None
    limit = f"{config.max_excursion_seconds:g} s"
    if diverged:
        _, begin, name, seconds, total = worst
        ch = next(c for c in chans if c.channel == name)
        ends = any(r[0] == name and r[3] and r[1] == begin for r in long_runs)
        why = ("and never came back" if ends else
               f"({total:.1f} s out of bounds in all, {100 * ch.long_excursion_share:.0f} % of the record; "
               f"limit {100 * config.max_excursion_share:g} %)")
        message = (f"diverged: channel {name} left the chi-square bound at t = {begin:.2f} s "
                   f"for {seconds:.2f} s {why}")
        excursions = ()
    else:
        excursions = tuple(Excursion(c, b, s) for c, b, s, _ in sorted(long_runs, key=lambda r: r[1]))
        if excursions:
            message = "healthy but " + _excursion_text(excursions, config.max_excursion_seconds)
        else:
            message = f"healthy: no channel out of its chi-square bound for more than {limit}"
    if nonwhite_channels:
        message += f"; innovations far from white in {', '.join(nonwhite_channels)}"
    return Health(diverged, worst[1] if diverged else None, worst[2] if diverged else None, message,
                  tuple(chans), result.nis.copy(), win, tuple(nonwhite_channels), excursions,
                  config.max_excursion_seconds)
