"""A maneuver: one recorded log as SI arrays (the in-memory form of Maneuver log v1).

The channel contract of DESIGN.md lives here: which names are canonical, which
quantity (and so which units) each accepts, and which a log must carry.
Reading and writing files is :mod:`ebm.io`'s job.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .units import SI_UNIT

__all__ = [
    "Maneuver",
    "channel_quantity",
    "is_control",
    "is_vane",
    "REQUIRED_CHANNELS",
    "DEFAULT_TRIM_SECONDS",
    "ATTITUDE_CHANNELS",
]

#: Channels every log must carry, besides at least one ``alpha_<id>`` and one ``beta_<id>``.
REQUIRED_CHANNELS: tuple[str, ...] = ("t", "ax", "ay", "az", "p", "q", "r", "V", "h", "de", "da", "dr")
#: Optional attitude reference (used only to initialise the filter).
ATTITUDE_CHANNELS: tuple[str, ...] = ("phi", "theta", "psi")
#: Length of the trim segment at the start of a log when its metadata has no ``trim_seconds`` [s].
DEFAULT_TRIM_SECONDS = 2.0

_FIXED_QUANTITY = {
    "t": "time",
    "ax": "acceleration", "ay": "acceleration", "az": "acceleration",
    "pdot": "angular_acceleration", "qdot": "angular_acceleration", "rdot": "angular_acceleration",
    "p": "angular_rate", "q": "angular_rate", "r": "angular_rate",
    "V": "speed",
    "h": "length",
    "phi": "angle", "theta": "angle", "psi": "angle",
}
_VANE_RE = re.compile(r"^(alpha|beta)_[A-Za-z0-9][A-Za-z0-9_]*$")
_CONTROL_RE = re.compile(r"^d[a-z][a-z0-9_]*$")


def is_vane(name: str) -> bool:
    """True for an air-data vane channel ``alpha_<id>`` or ``beta_<id>``."""
    return bool(_VANE_RE.match(name))


def is_control(name: str) -> bool:
    """True for a control-surface channel ``d<name>`` (de, da, dr, dsp, ...)."""
    return bool(_CONTROL_RE.match(name)) and name not in _FIXED_QUANTITY


def channel_quantity(name: str) -> str | None:
    """The quantity of a canonical channel (``'angle'``, ``'speed'``, ...), ``None`` for an extra channel."""
    if name in _FIXED_QUANTITY:
        return _FIXED_QUANTITY[name]
    if is_vane(name) or is_control(name):
        return "angle"
    return None


@dataclass(frozen=True)
class Maneuver:
    """One maneuver log in SI units.

    Attributes
    ----------
    name : str
        Maneuver name (``# maneuver:`` metadata, else the file's stem).
    t : ndarray, shape (n,)  [s]
        Sample times, strictly increasing.
    channels : mapping of str to ndarray, shape (n,)
        Every numeric channel but ``t``, in SI units (canonical ones) or in the
        unit recorded in :attr:`units` (extra ones); NaN marks a missing sample.
    units : mapping of str to str
        Unit of each channel in :attr:`channels` (SI for canonical channels;
        ``''`` for an extra channel that declared none).
    metadata : mapping of str to str
        ``# key: value`` lines.
    comments : tuple of str
        Other ``#`` lines before the header, kept verbatim.
    text : mapping of str to tuple of str
        Extra channels whose cells are not numbers, kept verbatim.
    source : str
        Where the maneuver came from (a path), for messages.
    """

    name: str
    t: np.ndarray
    channels: Mapping[str, np.ndarray]
    units: Mapping[str, str]
    metadata: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))
    comments: tuple[str, ...] = ()
    text: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: MappingProxyType({}))
    source: str = ""
    column_order: tuple[str, ...] = ()

    def __post_init__(self):
        t = np.array(self.t, dtype=float)
        if t.ndim != 1:
            raise ValueError(f"{self.name}: t must have shape (n,), got {t.shape}")
        chans = {}
        for k, v in self.channels.items():
            a = np.array(v, dtype=float)
            if a.shape != t.shape:
                raise ValueError(f"{self.name}: channel '{k}' has shape {a.shape}, expected {t.shape} like t")
            a.setflags(write=False)
            chans[k] = a
        t.setflags(write=False)
        for k, v in self.text.items():
            if len(v) != t.size:
                raise ValueError(f"{self.name}: text channel '{k}' has {len(v)} values, expected {t.size}")
        missing_units = set(chans) - set(self.units)
        if missing_units:
            raise ValueError(f"{self.name}: no unit given for channels {sorted(missing_units)}")
        for k in chans:
            q = channel_quantity(k)
            if q is not None and self.units[k] != SI_UNIT[q]:
                raise ValueError(f"{self.name}: canonical channel '{k}' must be stored in {SI_UNIT[q]}, got {self.units[k]}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "channels", MappingProxyType(chans))
        object.__setattr__(self, "units", MappingProxyType({k: self.units[k] for k in chans}))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))
        object.__setattr__(self, "text", MappingProxyType({k: tuple(v) for k, v in self.text.items()}))
        order = [c for c in self.column_order if c in chans or c in self.text]
        order += [c for c in list(chans) + list(self.text) if c not in order]
        object.__setattr__(self, "column_order", tuple(order))

    @property
    def n(self) -> int:
        """Number of samples."""
        return self.t.size

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "t":
            return self.t
        try:
            return self.channels[name]
        except KeyError:
            raise KeyError(f"{self.source or self.name}: no channel '{name}' (channels: {', '.join(self.channels)})") from None

    def __contains__(self, name: str) -> bool:
        return name == "t" or name in self.channels or name in self.text

    @property
    def trim_seconds(self) -> float:
        """Length of the trim segment [s]: ``# trim_seconds:`` metadata, else :data:`DEFAULT_TRIM_SECONDS`."""
        value = self.metadata.get("trim_seconds")
        return DEFAULT_TRIM_SECONDS if value is None else float(value)

    @property
    def vanes(self) -> tuple[str, ...]:
        """The vane channels of the log."""
        return tuple(c for c in self.channels if is_vane(c))

    @property
    def controls(self) -> tuple[str, ...]:
        """The control-surface channels of the log."""
        return tuple(c for c in self.channels if is_control(c))

    @property
    def extra_channels(self) -> tuple[str, ...]:
        """Channels that are not canonical (kept: candidate explanations for a mismatch)."""
        return tuple(c for c in self.column_order if channel_quantity(c) is None)

    def stack(self, names) -> np.ndarray:
        """The channels ``names`` as one time-first array, shape (n, len(names))."""
        return np.stack([self[c] for c in names], axis=-1)
