"""Validation metrics: the simulated flight of the identified model against the recording, per channel.

For measured ``z`` and predicted ``y`` over the samples where both exist:

* RMS error ``sqrt(mean((y - z)^2))`` in the channel's SI unit;
* Theil's inequality coefficient ``U = RMS(y - z) / (RMS(y) + RMS(z))``:
  0 for a perfect match, 1 for no relation (or opposite signs);
* ``R^2 = 1 - sum((z - y)^2) / sum((z - mean z)^2)`` (negative when the
  prediction is worse than the mean).

A simulation that left the envelope is judged on the part it flew, and the
result says where it stopped.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ChannelValidation", "ManeuverValidation", "validate", "theil"]


def theil(y: np.ndarray, z: np.ndarray) -> float:
    """Theil's inequality coefficient of prediction ``y`` against measurement ``z`` (finite pairs only)."""
    ok = np.isfinite(y) & np.isfinite(z)
    if not ok.any():
        return float("nan")
    y, z = y[ok], z[ok]
    den = np.sqrt(np.mean(y * y)) + np.sqrt(np.mean(z * z))
    return float(np.sqrt(np.mean((y - z) ** 2)) / den) if den > 0 else 0.0


@dataclass(frozen=True)
class ChannelValidation:
    """One channel: ``samples`` compared, ``rms`` [SI], ``theil``, ``r2``."""

    channel: str
    samples: int
    rms: float
    theil: float
    r2: float


@dataclass(frozen=True)
class ManeuverValidation:
    """A maneuver's validation: per-channel metrics, whether it was held out of the modeling, where the flight stopped."""

    maneuver: str
    held_out: bool
    channels: tuple[ChannelValidation, ...]
    stopped_at: float | None
    message: str

    def channel(self, name: str) -> ChannelValidation:
        for c in self.channels:
            if c.channel == name:
                return c
        raise KeyError(f"no channel '{name}' in the validation of {self.maneuver}")


def validate(sim, maneuver, held_out: bool = False) -> ManeuverValidation:
    """Compare a :class:`~ebm.simulate.Simulation` with the log ``maneuver`` channel by channel."""
    out = []
    for j, ch in enumerate(sim.channels):
        y = sim.y[:, j]
        z = np.asarray(maneuver[ch], dtype=float)
        ok = np.isfinite(y) & np.isfinite(z)
        n = int(ok.sum())
        if n == 0:
            out.append(ChannelValidation(ch, 0, float("nan"), float("nan"), float("nan")))
            continue
        e = y[ok] - z[ok]
        sst = float(np.sum((z[ok] - z[ok].mean()) ** 2))
        out.append(ChannelValidation(ch, n, float(np.sqrt(np.mean(e * e))), theil(y, z),
                                     1.0 - float(e @ e) / sst if sst > 0 else float("nan")))
    return ManeuverValidation(sim.name, held_out, tuple(out), sim.stopped_at, sim.message)
