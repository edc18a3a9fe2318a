"""A maneuver: one recorded log as SI arrays (the in-memory form of Maneuver log v1).

The channel contract of DESIGN.md lives here: which names are canonical, which
quantity (and so which units) each accepts, and which a log must carry.
Reading and writing files is :mod:`ebm.io`'s job.
"""
from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from .frozen import FrozenMap

import numpy as np

from .units import SI_UNIT

__all__ = [
    "Maneuver",
    "channel_quantity",
    "is_control",
    "is_vane",
    "BASE_CONTROLS",
    "REQUIRED_CHANNELS",
    "DEFAULT_TRIM_SECONDS",
    "ATTITUDE_CHANNELS",
]

#: Channels every log must carry, besides at least one ``alpha_<id>`` and one ``beta_<id>``.
REQUIRED_CHANNELS: tuple[str, ...] = ("t", "ax", "ay", "az", "p", "q", "r", "V", "h", "de", "da", "dr")
#: Optional attitude reference (initialises the filter; measured when the aircraft file's filter asks).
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
#: Names that look like vanes but are derived quantities (kept as extra channels).
_NOT_VANES = frozenset({"alpha_dot", "beta_dot", "alpha_ddot", "beta_ddot"})
#: The controls every log carries; others (dsp, df, ...) are controls only when the aircraft file lists them.
BASE_CONTROLS: tuple[str, ...] = ("de", "da", "dr")


def is_vane(name: str) -> bool:
    """True for an air-data vane channel ``alpha_<id>`` or ``beta_<id>`` (not ``alpha_dot``)."""
    return bool(_VANE_RE.match(name)) and name not in _NOT_VANES


def is_control(name: str, controls=BASE_CONTROLS) -> bool:
    """True when ``name`` is one of ``controls`` (the aircraft file's list; de, da, dr by default)."""
    return name in controls


def channel_quantity(name: str, controls=BASE_CONTROLS) -> str | None:
    """The quantity of a canonical channel (``'angle'``, ``'speed'``, ...), ``None`` for an extra channel.

    ``controls`` are the control channels the aircraft file declares: a
    ``d<name>`` channel it does not list (say ``drag``) is an extra channel.
    """
    if name in _FIXED_QUANTITY:
        return _FIXED_QUANTITY[name]
    if is_vane(name) or name in controls:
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
    column_order : tuple of str
        Channel order of the file (numeric and text channels), kept when written again.
    control_names : tuple of str
        The controls the log was read with (the aircraft file's list); other
        ``d<name>`` channels are extra channels.
    """

    name: str
    t: np.ndarray
    channels: Mapping[str, np.ndarray]
    units: Mapping[str, str]
    metadata: Mapping[str, str] = field(default_factory=lambda: FrozenMap({}))
    comments: tuple[str, ...] = ()
    text: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: FrozenMap({}))
    source: str = ""
    column_order: tuple[str, ...] = ()
    control_names: tuple[str, ...] = BASE_CONTROLS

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
            q = channel_quantity(k, self.control_names)
            if q is not None and self.units[k] != SI_UNIT[q]:
                raise ValueError(f"{self.name}: canonical channel '{k}' must be stored in {SI_UNIT[q]}, got {self.units[k]}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "channels", FrozenMap(chans))
        object.__setattr__(self, "units", FrozenMap({k: self.units[k] for k in chans}))
        object.__setattr__(self, "metadata", FrozenMap(dict(self.metadata)))
        object.__setattr__(self, "text", FrozenMap({k: tuple(v) for k, v in self.text.items()}))
        object.__setattr__(self, "control_names", tuple(self.control_names))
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
        return tuple(c for c in self.channels if c in self.control_names)

    @property
    def extra_channels(self) -> tuple[str, ...]:
        """Channels that are not canonical (kept: candidate explanations for a mismatch)."""
        return tuple(c for c in self.column_order if channel_quantity(c, self.control_names) is None)

    def stack(self, names) -> np.ndarray:
        """The channels ``names`` as one time-first array, shape (n, len(names))."""
        return np.stack([self[c] for c in names], axis=-1)
