"""The aircraft: mass properties, geometry, sensors and tuning (Aircraft file v1 of DESIGN.md).

:func:`aircraft_from_dict` validates a parsed Aircraft file and returns a
frozen :class:`Aircraft`; :func:`aircraft_to_dict` writes one back with every
default made explicit.  Reading the JSON file itself is ``ebm.io``'s job.
Built-in aircraft are in :mod:`ebm.builtin_aircraft`.

Aircraft file v1 (SI units, body axes x forward, y right, z down; positions
from the centre of mass)::

    name                      str, required
    mass                      [kg] > 0, required
    inertia                   {Ixx, Iyy, Izz, Ixz} [kg m^2], required; Ixz = integral x z dm
    wing_area, span, chord    [m^2], [m], [m] > 0, required
    aero_reference            [m] (3,), default [0, 0, 0]: moment reference point of
                              the identified moment coefficients
    engine_angular_momentum   [kg m^2/s] (3,), default [0, 0, 0] (no rotating parts)
    engines                   optional list (extension) of {name, position (3,) [m], direction (3,)
                              the thrust line (normalised; default [1, 0, 0]), thrust_channel: the
                              log channel of its thrust [N]}: thrust is taken out of the measured
                              forces and moments before the aerodynamic coefficients are formed,
                              and put back in the validation flight
    controls                  list of control names, default ["de", "da", "dr"];
                              must hold de, da, dr; others named d<name>
    sensors                   required:
      accelerometer           {position (3,) required, sigma [m/s^2]}
      angular_accelerometer   {sigma [rad/s^2]}            optional: present when installed
      gyro                    {sigma [rad/s]}              optional
      airspeed                {position (3,) required, sigma [m/s]}
      vanes                   {alpha_<id>|beta_<id>: {kind: alpha|beta, position (3,), sigma [rad]}},
                              at least one alpha and one beta vane
      altimeter               {sigma [m]}                  optional
      attitude                {sigma [rad]}                optional (extension): noise of the
                              phi/theta/psi attitude reference, when the filter uses it
                              Every sigma may be "auto", which is also what a sensor without
                              one gets (extension): the filter estimates it from the
                              recording (:mod:`ebm.noise`)
    filter                    optional tuning overrides, see :data:`FILTER_KEYS`
    subspaces                 {alpha_edges_deg, beta_edges_deg, fold_sideslip}, default Table 1
    version                   optional, must be 1 (extension: lets a file say its format)
    notes                     optional {key: text} (extension: provenance of the values)

Unknown keys are an error, not ignored, so that a misspelt key cannot
silently fall back to a default.
"""
from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from .frozen import FrozenMap
from typing import Any

import numpy as np

from .maneuver import channel_quantity, is_vane
from .states import SENSOR_CALIBRATIONS, StateLayout

__all__ = [
    "Aircraft",
    "AircraftError",
    "Inertia",
    "Engine",
    "Vane",
    "Sensors",
    "SubspaceConfig",
    "aircraft_from_dict",
    "aircraft_to_dict",
    "for_maneuver",
    "MASS_METADATA",
    "compatibility_config",
    "DEFAULT_SIGMA",
    "TABLE1_ALPHA_EDGES_DEG",
    "TABLE1_BETA_EDGES_DEG",
    "FILTER_KEYS",
    "CALIBRATION_GROUPS",
]

#: Table 1 of the paper: angle-of-attack band edges [deg] (columns 1..10).
TABLE1_ALPHA_EDGES_DEG: tuple[float, ...] = (-2, 2, 5, 8, 11, 14, 17, 20, 23, 26, 30)
#: Table 1 of the paper: sideslip band edges [deg] (rows A..E), ERRATA.md.
TABLE1_BETA_EDGES_DEG: tuple[float, ...] = (0, 2, 5, 8, 12, 17)

#: Default sensor noise standard deviations (SI) when a file gives none.
#: The values are the placeholders of reference/aircraft.md ("Sensors") and the
#: DESIGN.md example; Ref. 3 of the paper, which had the real ones, was not found.
DEFAULT_SIGMA: Mapping[str, float] = FrozenMap(
    {
        "accelerometer": 0.3 * 0.3048,  # 0.3 ft/s^2 [m/s^2]
        "angular_accelerometer": 0.05,  # [rad/s^2] DESIGN.md example
        "gyro": 0.003,  # [rad/s]
        "airspeed": 0.5 * 0.3048,  # 0.5 ft/s [m/s]
        "vane": math.radians(0.25),  # 0.25 deg [rad]
        "altimeter": 1.0,  # [m] DESIGN.md example
        "attitude": math.radians(0.2),  # 0.2 deg [rad] (reference/aircraft.md sigma_attitude)
    }
)

#: Keys of the optional ``filter`` section (their use is the estimator's; validated here):
#: ``initial_sigma`` {state: sigma} and ``process_noise`` {state: spectral density}
#: override the defaults per state name, ``measurement_sigma`` {channel: sigma}
#: overrides a sensor's sigma, ``rk4_substeps`` (int >= 1) sets the propagation
#: substeps per sample, ``trim_seconds`` (> 0) the default trim segment length,
#: ``use_attitude_reference`` (bool, default false) makes the filter measure phi, theta, psi;
#: ``health_window_seconds`` (1), ``divergence_seconds`` (2) and ``divergence_share`` (0.25) set the
#: divergence check (:mod:`ebm.health`);
#: ``estimate_noise`` ("auto", true or false; :mod:`ebm.noise`) whether the filter estimates the noise
#: from the recording: "auto" the sigmas marked auto (or not given) and, when there are any, the
#: intensities of the force and moment processes; true every sigma (the given ones as starting
#: values) and the intensities; false none (an auto sigma then takes the white-noise level of its
#: channel's samples); ``noise_iterations`` (int >= 1, default 20) the most filter and smoother
#: passes of that estimation; ``calibrations`` (a list; default none, the paper's nine) further sensor
#: calibrations the filter estimates as random constants, by group (:data:`CALIBRATION_GROUPS`) or by
#: state name (:data:`ebm.states.SENSOR_CALIBRATIONS`); ``compatibility`` (false by default; true, or an
#: object of :class:`ebm.compatibility.CompatibilityConfig` fields: ``estimate``, ``per_maneuver``,
#: ``values``, ``max_iterations``, ``window``) runs the data compatibility check over a run's maneuvers
#: first and estimates them on its corrected logs (:mod:`ebm.compatibility`).
FILTER_KEYS: tuple[str, ...] = (
    "initial_sigma", "process_noise", "measurement_sigma", "rk4_substeps", "trim_seconds", "use_attitude_reference",
    "health_window_seconds", "divergence_seconds", "divergence_share", "estimate_noise", "noise_iterations",
    "calibrations", "compatibility",
)

#: The keys of ``filter.compatibility`` as an object (the fields of ebm.compatibility.CompatibilityConfig a file sets)
COMPATIBILITY_KEYS: tuple[str, ...] = ("estimate", "per_maneuver", "values", "max_iterations", "window")

#: Groups of further sensor calibrations (``filter.calibrations``) and their states.
CALIBRATION_GROUPS: Mapping[str, tuple[str, ...]] = FrozenMap({
    "accelerometer_bias": ("ax_bias", "ay_bias", "az_bias"),
    "angular_accelerometer_bias": ("pdot_bias", "qdot_bias", "rdot_bias"),
    "airspeed_bias": ("V_bias",),
    "airspeed_scale": ("V_scale",),
    "attitude_bias": ("phi_bias", "theta_bias"),
})

_CONTROL_RE = re.compile(r"^d[a-z][a-z0-9_]*$")


class AircraftError(ValueError):
    """An Aircraft file that is not valid; the message names the key and the value."""


@dataclass(frozen=True)
class Inertia:
    """Inertia about the centre of mass, body axes [kg m^2]; ``Ixz`` = integral of x z dm."""

    Ixx: float
    Iyy: float
    Izz: float
    Ixz: float = 0.0

    @property
    def matrix(self) -> np.ndarray:
        """The inertia tensor, shape (3, 3), with -Ixz off the diagonal (symmetric airframe)."""
        return np.array([[self.Ixx, 0.0, -self.Ixz], [0.0, self.Iyy, 0.0], [-self.Ixz, 0.0, self.Izz]])

    @property
    def gamma(self) -> float:
        """``Ixx Izz - Ixz^2`` [kg^2 m^4] (the paper's I^2)."""
        return self.Ixx * self.Izz - self.Ixz**2


@dataclass(frozen=True)
class Vane:
    """An air-data vane: ``kind`` 'alpha' or 'beta', ``position`` [m] from the centre of mass, ``sigma`` [rad]."""

    name: str
    kind: str
    position: tuple[float, float, float]
    sigma: float


@dataclass(frozen=True)
class Engine:
    """An engine: ``position`` [m] from the centre of mass, ``direction`` the unit vector of its thrust line
    (body axes), ``thrust_channel`` the log channel of its thrust [N]."""

    name: str
    position: tuple[float, float, float]
    direction: tuple[float, float, float]
    thrust_channel: str


@dataclass(frozen=True)
class Sensors:
    """Sensor installation and noise (Eqs. 9-18); positions [m] from the centre of mass."""

    accelerometer_position: tuple[float, float, float]
    airspeed_position: tuple[float, float, float]
    vanes: tuple[Vane, ...]
    accelerometer_sigma: float = DEFAULT_SIGMA["accelerometer"]
    #: ``None`` when the aircraft has no angular accelerometers (the file has no such section)
    angular_accelerometer_sigma: float | None = None
    gyro_sigma: float = DEFAULT_SIGMA["gyro"]
    airspeed_sigma: float = DEFAULT_SIGMA["airspeed"]
    altimeter_sigma: float = DEFAULT_SIGMA["altimeter"]
    attitude_sigma: float = DEFAULT_SIGMA["attitude"]
    #: the sensors whose sigma is "auto" (or not given): ``accelerometer``, ``angular_accelerometer``,
    #: ``gyro``, ``airspeed``, ``altimeter``, ``attitude`` or a vane's name; their sigma field holds
    #: the default, which the filter replaces by the recording's own (:mod:`ebm.noise`)
    auto_sigma: tuple[str, ...] = ()

    def sensor_of(self, channel: str) -> str:
        """The sensor (a key of :attr:`auto_sigma`) that measures ``channel``."""
        return sensor_of(channel)

    @property
    def angular_accelerometer_sigma_or_default(self) -> float:
        """The angular accelerometers' sigma, or the default for a log that has them when the file does not."""
        s = self.angular_accelerometer_sigma
        return DEFAULT_SIGMA["angular_accelerometer"] if s is None else s

    def vane(self, name: str) -> Vane:
        """The vane called ``name``."""
        for v in self.vanes:
            if v.name == name:
                return v
        raise KeyError(f"no vane named '{name}' (vanes: {', '.join(v.name for v in self.vanes)})")


@dataclass(frozen=True)
class SubspaceConfig:
    """The alpha/beta grid of Table 1 (band edges in degrees)."""

    alpha_edges_deg: tuple[float, ...] = TABLE1_ALPHA_EDGES_DEG
    beta_edges_deg: tuple[float, ...] = TABLE1_BETA_EDGES_DEG
    fold_sideslip: bool = True


@dataclass(frozen=True)
class Aircraft:
    """Everything the estimator and modeler need to know about an airframe and its sensors.

    SI units throughout: mass [kg], inertia [kg m^2], areas [m^2], lengths [m],
    angular momentum [kg m^2/s].
    """

    name: str
    mass: float
    inertia: Inertia
    wing_area: float
    span: float
    chord: float
    sensors: Sensors
    aero_reference: tuple[float, float, float] = (0.0, 0.0, 0.0)
    engine_angular_momentum: tuple[float, float, float] = (0.0, 0.0, 0.0)
    controls: tuple[str, ...] = ("de", "da", "dr")
    engines: tuple[Engine, ...] = ()
    filter: Mapping[str, Any] = field(default_factory=lambda: FrozenMap({}))
    subspaces: SubspaceConfig = SubspaceConfig()
    notes: Mapping[str, str] = field(default_factory=lambda: FrozenMap({}))

    @property
    def layout(self) -> StateLayout:
        """The estimation state layout for this aircraft's vanes (38 states with the paper's three) and the
        further calibrations its ``filter.calibrations`` asks for."""
        return StateLayout(vanes=tuple(v.name for v in self.sensors.vanes), sensor_cal=tuple(self.filter.get("calibrations", ())))

    def replace(self, **changes) -> "Aircraft":
        """A copy with ``changes`` applied (as ``dataclasses.replace``), validated again."""
        changed = dataclasses.replace(self, **changes)
        return aircraft_from_dict(aircraft_to_dict(changed), source=f"{self.name} (modified)")


# ---------------------------------------------------------------------------
# validation


def json_like(value: Any) -> str:
    """Short printable form of a JSON value for error messages."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _keys(source: str, d: Any, path: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()) -> dict:
    where = path or "the file"
    if not isinstance(d, Mapping):
        raise AircraftError(f"{source}: {where} must be a JSON object, got {type(d).__name__} {json_like(d)}")
    for k in d:
        if k not in allowed:
            close = [a for a in allowed if a.lower() == str(k).lower() or _similar(str(k), a)]
            hint = f"; did you mean '{close[0]}'?" if close else f"; allowed: {', '.join(allowed)}"
            raise AircraftError(f"{source}: unknown key '{_join(path, k)}'{hint}")
    for k in required:
        if k not in d:
            raise AircraftError(f"{source}: missing required key '{_join(path, k)}'")
    return dict(d)


def _similar(a: str, b: str) -> bool:
    """True when ``a`` is one edit (substitution, insertion, deletion, swap) away from ``b``."""
    if a == b:
        return False
    if abs(len(a) - len(b)) > 1:
        return False
    if len(a) == len(b):
        diff = [i for i in range(len(a)) if a[i] != b[i]]
        return len(diff) == 1 or (len(diff) == 2 and a[diff[0]] == b[diff[1]] and a[diff[1]] == b[diff[0]])
    short, long_ = (a, b) if len(a) < len(b) else (b, a)
    return any(long_[:i] + long_[i + 1 :] == short for i in range(len(long_)))


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else str(key)


def _number(source: str, value: Any, key: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise AircraftError(f"{source}: {key} = {json_like(value)}: must be a number")
    x = float(value)
    if not math.isfinite(x):
        raise AircraftError(f"{source}: {key} = {value!r}: must be finite")
    if positive and x <= 0:
        raise AircraftError(f"{source}: {key} = {value!r}: must be > 0")
    if nonnegative and x < 0:
        raise AircraftError(f"{source}: {key} = {value!r}: must be >= 0")
    return x


def _vector3(source: str, value: Any, key: str) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise AircraftError(f"{source}: {key} = {json_like(value)}: must be a list of 3 numbers [x, y, z] in metres")
    return tuple(_number(source, v, f"{key}[{i}]") for i, v in enumerate(value))  # type: ignore[return-value]


def ixz_limit(I: Inertia) -> float:
    """The largest |Ixz| [kg m^2] a rigid body with these diagonal moments can have: Cauchy-Schwarz on
    ``int x^2 dm`` and ``int z^2 dm``, both from the diagonal."""
    x2 = max((I.Iyy + I.Izz - I.Ixx) / 2.0, 0.0)
    z2 = max((I.Ixx + I.Iyy - I.Izz) / 2.0, 0.0)
    return math.sqrt(x2 * z2)


def _check_inertia(source: str, I: Inertia) -> None:
    rel = 1e-6  # tolerance for rounding in published values
    A, B, C, E = I.Ixx, I.Iyy, I.Izz, I.Ixz
    if A * C - E * E <= 0:
        raise AircraftError(
            f"{source}: inertia.Ixz = {E!r}: inertia matrix is not positive definite "
            f"(Ixx Izz - Ixz^2 = {A * C - E * E:.6g} kg^2 m^4 must be > 0)"
        )
    for lhs_names, lhs, rhs_name, rhs in (
        (("Ixx", "Iyy"), A + B, "Izz", C),
        (("Iyy", "Izz"), B + C, "Ixx", A),
        (("Ixx", "Izz"), A + C, "Iyy", B),
    ):
        if lhs < rhs * (1 - rel):
            raise AircraftError(
                f"{source}: inertia.{rhs_name} = {rhs!r}: violates the triangle inequality of a rigid body "
                f"({lhs_names[0]} + {lhs_names[1]} = {lhs:.6g} must be >= {rhs_name} = {rhs:.6g} kg m^2)"
            )
    limit = ixz_limit(I)
    if E * E > limit * limit * (1 + rel) + 1e-12:
        raise AircraftError(
            f"{source}: inertia.Ixz = {E!r}: too large for the diagonal moments "
            f"(|Ixz| must be <= sqrt(int x^2 dm * int z^2 dm) = {limit:.6g} kg m^2)"
        )


#: the measurement channels of each sensor section (the vanes are their own channels)
_SENSOR_CHANNELS: Mapping[str, tuple[str, ...]] = FrozenMap({
    "accelerometer": ("ax", "ay", "az"), "angular_accelerometer": ("pdot", "qdot", "rdot"),
    "gyro": ("p", "q", "r"), "airspeed": ("V",), "altimeter": ("h",), "attitude": ("phi", "theta", "psi"),
})


def sensor_of(channel: str) -> str:
    """The sensor section of the aircraft file ("accelerometer", "gyro", ...) that measures ``channel``; a vane's
    own name for a vane."""
    for sensor, chans in _SENSOR_CHANNELS.items():
        if channel in chans:
            return sensor
    return channel


def _sigma(source: str, d: dict, path: str, default: float, auto: list, name: str) -> float:
    """The section's sigma, or ``default`` with ``name`` appended to ``auto`` where it is "auto" or not given."""
    value = d.get("sigma", "auto")
    if value == "auto":
        auto.append(name)
        return default
    if isinstance(value, str):
        raise AircraftError(f"{source}: {path}.sigma = {json_like(value)}: must be a number > 0 or \"auto\"")
    return _number(source, value, f"{path}.sigma", positive=True)


def _sensors(source: str, d: Any) -> Sensors:
    d = _keys(
        source,
        d,
        "sensors",
        ("accelerometer", "angular_accelerometer", "gyro", "airspeed", "vanes", "altimeter", "attitude"),
        ("accelerometer", "airspeed", "vanes"),
    )
    acc = _keys(source, d["accelerometer"], "sensors.accelerometer", ("position", "sigma"), ("position",))
    asp = _keys(source, d["airspeed"], "sensors.airspeed", ("position", "sigma"), ("position",))
    angacc = None
    if "angular_accelerometer" in d:
        angacc = _keys(source, d["angular_accelerometer"], "sensors.angular_accelerometer", ("sigma",))
    gyro = _keys(source, d.get("gyro", {}), "sensors.gyro", ("sigma",))
    alt = _keys(source, d.get("altimeter", {}), "sensors.altimeter", ("sigma",))
    att = _keys(source, d.get("attitude", {}), "sensors.attitude", ("sigma",))
    vanes_d = d["vanes"]
    if not isinstance(vanes_d, Mapping) or not vanes_d:
        raise AircraftError(f"{source}: sensors.vanes = {json_like(vanes_d)}: must be an object of named vanes")
    vanes, auto = [], []
    for name, vd in vanes_d.items():
        path = f"sensors.vanes.{name}"
        vd = _keys(source, vd, path, ("kind", "position", "sigma"), ("kind", "position"))
        kind = vd["kind"]
        if kind not in ("alpha", "beta"):
            raise AircraftError(f"{source}: {path}.kind = {json_like(kind)}: must be 'alpha' or 'beta'")
        if not is_vane(str(name)) or not str(name).startswith(kind + "_"):
            raise AircraftError(
                f"{source}: {path}: a {kind} vane must be named '{kind}_<id>' (its log channel), got '{name}'"
            )
        vanes.append(Vane(str(name), kind, _vector3(source, vd["position"], f"{path}.position"),
                          _sigma(source, vd, path, DEFAULT_SIGMA["vane"], auto, str(name))))
    for kind in ("alpha", "beta"):
        if not any(v.kind == kind for v in vanes):
            raise AircraftError(f"{source}: sensors.vanes: needs at least one {kind} vane (kind: '{kind}')")
    sigma = {
        key: _sigma(source, sec, f"sensors.{key}", DEFAULT_SIGMA[key], auto, key)
        for key, sec in (("accelerometer", acc), ("gyro", gyro), ("airspeed", asp), ("altimeter", alt), ("attitude", att))
    }
    if angacc is None:
        auto.append("angular_accelerometer")  # none declared: a log's pdot, qdot, rdot get their sigma from the data
        angacc_sigma = None
    else:
        angacc_sigma = _sigma(source, angacc, "sensors.angular_accelerometer", DEFAULT_SIGMA["angular_accelerometer"],
                              auto, "angular_accelerometer")
    return Sensors(
        accelerometer_position=_vector3(source, acc["position"], "sensors.accelerometer.position"),
        airspeed_position=_vector3(source, asp["position"], "sensors.airspeed.position"),
        vanes=tuple(vanes),
        accelerometer_sigma=sigma["accelerometer"],
        angular_accelerometer_sigma=angacc_sigma,
        gyro_sigma=sigma["gyro"],
        airspeed_sigma=sigma["airspeed"],
        altimeter_sigma=sigma["altimeter"],
        attitude_sigma=sigma["attitude"],
        auto_sigma=tuple(auto),
    )


def _edges(source: str, value: Any, key: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) < 2:
        raise AircraftError(f"{source}: {key} = {json_like(value)}: must be a list of at least 2 band edges in degrees")
    edges = tuple(_number(source, v, f"{key}[{i}]") for i, v in enumerate(value))
    for i in range(1, len(edges)):
        if edges[i] <= edges[i - 1]:
            raise AircraftError(f"{source}: {key}[{i}] = {edges[i]!r}: band edges must increase (previous {edges[i - 1]!r})")
    return edges


def _subspaces(source: str, d: Any) -> SubspaceConfig:
    d = _keys(source, d, "subspaces", ("alpha_edges_deg", "beta_edges_deg", "fold_sideslip"))
    fold = d.get("fold_sideslip", True)
    if not isinstance(fold, bool):
        raise AircraftError(f"{source}: subspaces.fold_sideslip = {json_like(fold)}: must be true or false")
    a = _edges(source, d.get("alpha_edges_deg", TABLE1_ALPHA_EDGES_DEG), "subspaces.alpha_edges_deg")
    b = _edges(source, d.get("beta_edges_deg", TABLE1_BETA_EDGES_DEG), "subspaces.beta_edges_deg")
    if fold and b[0] < 0:
        raise AircraftError(f"{source}: subspaces.beta_edges_deg[0] = {b[0]!r}: with fold_sideslip the first edge must be >= 0")
    return SubspaceConfig(a, b, fold)


def _filter(source: str, d: Any, layout: StateLayout) -> Mapping[str, Any]:
    d = _keys(source, d, "filter", FILTER_KEYS)
    out: dict[str, Any] = {}
    for key in ("initial_sigma", "process_noise"):
        if key in d:
            m = _keys(source, d[key], f"filter.{key}", layout.names)
            out[key] = FrozenMap({k: _number(source, v, f"filter.{key}.{k}", nonnegative=True) for k, v in m.items()})
    if "measurement_sigma" in d:
        channels = ("ax", "ay", "az", "pdot", "qdot", "rdot", "p", "q", "r", "V", *layout.vanes, "h", "phi", "theta", "psi")
        m = _keys(source, d["measurement_sigma"], "filter.measurement_sigma", channels)
        out["measurement_sigma"] = FrozenMap(
            {str(k): _number(source, v, f"filter.measurement_sigma.{k}", positive=True) for k, v in m.items()}
        )
    if "rk4_substeps" in d:
        n = d["rk4_substeps"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise AircraftError(f"{source}: filter.rk4_substeps = {json_like(n)}: must be an integer >= 1")
        out["rk4_substeps"] = n
    for key in ("trim_seconds", "health_window_seconds", "divergence_seconds"):
        if key in d:
            out[key] = _number(source, d[key], f"filter.{key}", positive=True)
    if "divergence_share" in d:
        v = _number(source, d["divergence_share"], "filter.divergence_share", positive=True)
        if v > 1:
            raise AircraftError(f"{source}: filter.divergence_share = {d['divergence_share']!r}: must be in (0, 1]")
        out["divergence_share"] = v
    if "use_attitude_reference" in d:
        if not isinstance(d["use_attitude_reference"], bool):
            raise AircraftError(f"{source}: filter.use_attitude_reference = {json_like(d['use_attitude_reference'])}: must be true or false")
        out["use_attitude_reference"] = d["use_attitude_reference"]
    if "estimate_noise" in d:
        v = d["estimate_noise"]
        if v not in ("auto", True, False) or (not isinstance(v, bool) and v != "auto"):
            raise AircraftError(f"{source}: filter.estimate_noise = {json_like(v)}: must be \"auto\", true or false")
        out["estimate_noise"] = v
    if "calibrations" in d:
        out["calibrations"] = layout.sensor_cal  # parsed before the layout (_calibrations)
    if "compatibility" in d:
        out["compatibility"] = _compatibility(source, d["compatibility"])
    if "noise_iterations" in d:
        n = d["noise_iterations"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise AircraftError(f"{source}: filter.noise_iterations = {json_like(n)}: must be an integer >= 1")
        out["noise_iterations"] = n
    return FrozenMap(out)


def _engines(source: str, value: Any, controls: tuple[str, ...]) -> tuple[Engine, ...]:
    if not isinstance(value, (list, tuple)):
        raise AircraftError(f"{source}: engines = {json_like(value)}: must be a list of engines "
                            "({name, position, direction, thrust_channel})")
    out = []
    for k, e in enumerate(value):
        path = f"engines[{k}]"
        e = _keys(source, e, path, ("name", "position", "direction", "thrust_channel"), ("name", "position", "thrust_channel"))
        name, channel = e["name"], e["thrust_channel"]
        if not isinstance(name, str) or not name.strip():
            raise AircraftError(f"{source}: {path}.name = {json_like(name)}: must be a non-empty string")
        if not isinstance(channel, str) or not re.match(r"^[A-Za-z][A-Za-z0-9_]*$", channel):
            raise AircraftError(f"{source}: {path}.thrust_channel = {json_like(channel)}: must be a log channel name")
        if channel in controls or channel_quantity(channel, controls) is not None:
            raise AircraftError(f"{source}: {path}.thrust_channel = {json_like(channel)}: a canonical channel or a "
                                "control cannot be a thrust; name an extra channel of the logs (e.g. thrust_left)")
        direction = np.array(_vector3(source, e.get("direction", [1.0, 0.0, 0.0]), f"{path}.direction"))
        norm = float(np.linalg.norm(direction))
        if norm == 0.0:
            raise AircraftError(f"{source}: {path}.direction = {json_like(e['direction'])}: must not be zero")
        out.append(Engine(name.strip(), _vector3(source, e["position"], f"{path}.position"),
                          tuple(float(v) for v in direction / norm), channel))
    names = [e.name for e in out]
    if len(set(names)) != len(names):
        raise AircraftError(f"{source}: engines: names repeat ({', '.join(names)})")
    return tuple(out)


def _compatibility(source: str, value: Any):
    """``filter.compatibility``: False, or the :class:`ebm.compatibility.CompatibilityConfig` keyword
    arguments (a FrozenMap; ``{}`` for true), checked by building the config."""
    if value is False:
        return False
    if value is True:
        value = {}
    d = _keys(source, value, "filter.compatibility", COMPATIBILITY_KEYS)
    kw = dict(d)
    for k in ("estimate", "per_maneuver"):
        if k in kw:
            if not isinstance(kw[k], (list, tuple)):
                raise AircraftError(f"{source}: filter.compatibility.{k} = {json_like(kw[k])}: must be a list of names")
            kw[k] = tuple(kw[k])
    if "window" in kw:
        if not isinstance(kw["window"], (list, tuple)):
            raise AircraftError(f"{source}: filter.compatibility.window = {json_like(kw['window'])}: must be [start, stop]")
        kw["window"] = tuple(kw["window"])
    from .compatibility import CompatibilityConfig, CompatibilityError  # imports this module

    try:
        CompatibilityConfig(**kw)
    except CompatibilityError as e:
        raise AircraftError(f"{source}: filter.compatibility: {e}") from None
    return FrozenMap(kw)


def compatibility_config(aircraft: Aircraft):
    """The :class:`ebm.compatibility.CompatibilityConfig` the aircraft file's ``filter.compatibility`` asks for,
    or None where it asks for none."""
    kw = aircraft.filter.get("compatibility", False)
    if kw is False:
        return None
    from .compatibility import CompatibilityConfig

    return CompatibilityConfig(**dict(kw))


def _calibrations(source: str, v: Any) -> tuple[str, ...]:
    """``filter.calibrations``: the state names it asks for (groups expanded), in the order of
    :data:`ebm.states.SENSOR_CALIBRATIONS`."""
    if not isinstance(v, (list, tuple)) or not all(isinstance(c, str) for c in v):
        raise AircraftError(f"{source}: filter.calibrations = {json_like(v)}: must be a list of calibration names")
    states = []
    for c in v:
        if c in CALIBRATION_GROUPS:
            states.extend(CALIBRATION_GROUPS[c])
        elif c in SENSOR_CALIBRATIONS:
            states.append(c)
        else:
            hint = ("; the gyro biases b_p, b_q, b_r are always estimated" if c in ("gyro_bias", "p_bias", "q_bias", "r_bias")
                    else "; the filter cannot estimate the scale factors of accelerometers and gyros (ebm.states): "
                         "the data compatibility check does" if "scale" in c else "")
            raise AircraftError(f"{source}: filter.calibrations: unknown calibration '{c}'{hint} (groups: "
                                f"{', '.join(CALIBRATION_GROUPS)}; or state names such as ax_bias, V_scale)")
    return tuple(x for x in SENSOR_CALIBRATIONS if x in states)


def aircraft_from_dict(d: Any, source: str = "aircraft file") -> Aircraft:
    """Validate a parsed Aircraft file v1 and build the :class:`Aircraft`.

    Parameters
    ----------
    d : dict
        The parsed JSON object.
    source : str
        What to call the file in error messages (usually its path).

    Raises
    ------
    AircraftError
        Unknown or missing keys, wrong types, non-positive mass or geometry, an
        inertia matrix that is not positive definite or violates the triangle
        inequalities; the message names the key and the value.
    """
    d = _keys(
        source,
        d,
        "",
        (
            "version", "name", "mass", "inertia", "wing_area", "span", "chord", "aero_reference",
            "engine_angular_momentum", "controls", "engines", "sensors", "filter", "subspaces", "notes",
        ),
        ("name", "mass", "inertia", "wing_area", "span", "chord", "sensors"),
    )
    if "version" in d and (isinstance(d["version"], bool) or d["version"] != 1):
        raise AircraftError(f"{source}: version = {json_like(d['version'])}: this is Aircraft file v1 (version 1)")
    name = d["name"]
    if not isinstance(name, str) or not name.strip():
        raise AircraftError(f"{source}: name = {json_like(name)}: must be a non-empty string")
    inertia_d = _keys(source, d["inertia"], "inertia", ("Ixx", "Iyy", "Izz", "Ixz"), ("Ixx", "Iyy", "Izz", "Ixz"))
    inertia = Inertia(
        Ixx=_number(source, inertia_d["Ixx"], "inertia.Ixx", positive=True),
        Iyy=_number(source, inertia_d["Iyy"], "inertia.Iyy", positive=True),
        Izz=_number(source, inertia_d["Izz"], "inertia.Izz", positive=True),
        Ixz=_number(source, inertia_d["Ixz"], "inertia.Ixz"),
    )
    _check_inertia(source, inertia)
    controls = d.get("controls", ["de", "da", "dr"])
    if not isinstance(controls, (list, tuple)) or not all(isinstance(c, str) for c in controls):
        raise AircraftError(f"{source}: controls = {json_like(controls)}: must be a list of control names")
    for c in controls:
        if not _CONTROL_RE.match(c):
            raise AircraftError(f"{source}: controls = {json_like(controls)}: '{c}' is not a control name (d<name>, e.g. dsp)")
    if len(set(controls)) != len(controls):
        raise AircraftError(f"{source}: controls = {json_like(controls)}: names repeat")
    for c in ("de", "da", "dr"):
        if c not in controls:
            raise AircraftError(f"{source}: controls = {json_like(controls)}: must include '{c}'")
    sensors = _sensors(source, d["sensors"])
    notes = d.get("notes", {})
    if not isinstance(notes, Mapping) or not all(isinstance(v, str) for v in notes.values()):
        raise AircraftError(f"{source}: notes = {json_like(notes)}: must be an object of text values")
    raw_filter = d.get("filter", {})
    calibrations = (_calibrations(source, raw_filter["calibrations"])
                    if isinstance(raw_filter, Mapping) and "calibrations" in raw_filter else ())
    layout = StateLayout(vanes=tuple(v.name for v in sensors.vanes), sensor_cal=calibrations)
    return Aircraft(
        name=name.strip(),
        mass=_number(source, d["mass"], "mass", positive=True),
        inertia=inertia,
        wing_area=_number(source, d["wing_area"], "wing_area", positive=True),
        span=_number(source, d["span"], "span", positive=True),
        chord=_number(source, d["chord"], "chord", positive=True),
        sensors=sensors,
        aero_reference=_vector3(source, d.get("aero_reference", [0.0, 0.0, 0.0]), "aero_reference"),
        engine_angular_momentum=_vector3(source, d.get("engine_angular_momentum", [0.0, 0.0, 0.0]), "engine_angular_momentum"),
        engines=_engines(source, d.get("engines", []), tuple(controls)),
        controls=tuple(controls),
        subspaces=_subspaces(source, d.get("subspaces", {})),
        notes=FrozenMap(dict(notes)),
        filter=_filter(source, raw_filter, layout),
    )


def _plain(v):
    """A (nested) mapping as plain dicts and lists, for JSON."""
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


#: Log metadata that change an aircraft's mass properties for one maneuver (:func:`for_maneuver`), SI units.
MASS_METADATA: tuple[str, ...] = ("mass", "Ixx", "Iyy", "Izz", "Ixz", "cg")


def for_maneuver(aircraft: Aircraft, metadata: Mapping[str, str], source: str = "log") -> Aircraft:
    """``aircraft`` with the mass properties a log's metadata give (:data:`MASS_METADATA`): ``mass`` [kg],
    ``Ixx``, ``Iyy``, ``Izz``, ``Ixz`` [kg m^2] (about the log's centre of mass), and ``cg``, "x, y, z" [m], the
    log's centre of mass relative to the aircraft file's (body axes), which moves every position the file
    gives from its centre of mass (sensors, engines, the moment reference) by minus that offset.  Campaigns
    span flights and fuel states: each maneuver is estimated with its own.  Without such metadata,
    ``aircraft`` itself.

    Raises
    ------
    AircraftError
        A value that is not a number (or 3 numbers for ``cg``), or mass properties that are not physical;
        the message names the log and the key.
    """
    given = {k: metadata[k] for k in MASS_METADATA if k in metadata}
    if not given:
        return aircraft
    where = f"{source}: metadata"

    def number(key):
        try:
            v = float(given[key])
        except ValueError:
            raise AircraftError(f"{where} {key} = {given[key]!r}: must be a number (SI units)") from None
        if not math.isfinite(v):
            raise AircraftError(f"{where} {key} = {given[key]!r}: must be finite")
        return v

    d = aircraft_to_dict(aircraft)
    if "mass" in given:
        d["mass"] = number("mass")
    for k in ("Ixx", "Iyy", "Izz", "Ixz"):
        if k in given:
            d["inertia"][k] = number(k)
    if "cg" in given:
        parts = [p for p in re.split(r"[,\s]+", given["cg"].strip().strip("[]")) if p]
        try:
            offset = np.array([float(p) for p in parts])
        except ValueError:
            offset = np.array([])
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise AircraftError(f"{where} cg = {given['cg']!r}: must be three numbers 'x, y, z' [m], the centre of "
                                "mass relative to the aircraft file's")

        def moved(r):
            return [float(v) for v in np.asarray(r, dtype=float) - offset]

        sens = d["sensors"]
        sens["accelerometer"]["position"] = moved(sens["accelerometer"]["position"])
        sens["airspeed"]["position"] = moved(sens["airspeed"]["position"])
        for v in sens["vanes"].values():
            v["position"] = moved(v["position"])
        for e in d.get("engines", []):
            e["position"] = moved(e["position"])
        d["aero_reference"] = moved(d["aero_reference"])
    return aircraft_from_dict(d, source=f"{source} (metadata {', '.join(given)})")


def aircraft_to_dict(ac: Aircraft) -> dict:
    """The Aircraft file v1 object of ``ac`` (every default explicit; JSON-serialisable)."""
    s = ac.sensors

    def sig(name, value):
        return "auto" if name in s.auto_sigma else value

    sensors = {
        "accelerometer": {"position": list(s.accelerometer_position), "sigma": sig("accelerometer", s.accelerometer_sigma)},
        "gyro": {"sigma": sig("gyro", s.gyro_sigma)},
        "airspeed": {"position": list(s.airspeed_position), "sigma": sig("airspeed", s.airspeed_sigma)},
        "vanes": {v.name: {"kind": v.kind, "position": list(v.position), "sigma": sig(v.name, v.sigma)} for v in s.vanes},
        "altimeter": {"sigma": sig("altimeter", s.altimeter_sigma)},
        "attitude": {"sigma": sig("attitude", s.attitude_sigma)},
    }
    if s.angular_accelerometer_sigma is not None:
        sensors["angular_accelerometer"] = {"sigma": sig("angular_accelerometer", s.angular_accelerometer_sigma)}
    out = {
        "version": 1,
        "name": ac.name,
        "mass": ac.mass,
        "inertia": {"Ixx": ac.inertia.Ixx, "Iyy": ac.inertia.Iyy, "Izz": ac.inertia.Izz, "Ixz": ac.inertia.Ixz},
        "wing_area": ac.wing_area,
        "span": ac.span,
        "chord": ac.chord,
        "aero_reference": list(ac.aero_reference),
        "engine_angular_momentum": list(ac.engine_angular_momentum),
        **({"engines": [{"name": e.name, "position": list(e.position), "direction": list(e.direction),
                         "thrust_channel": e.thrust_channel} for e in ac.engines]} if ac.engines else {}),
        "controls": list(ac.controls),
        "sensors": sensors,
        "filter": {k: (_plain(v) if isinstance(v, Mapping) else v) for k, v in ac.filter.items()},
        "subspaces": {
            "alpha_edges_deg": list(ac.subspaces.alpha_edges_deg),
            "beta_edges_deg": list(ac.subspaces.beta_edges_deg),
            "fold_sideslip": ac.subspaces.fold_sideslip,
        },
    }
    if ac.notes:
        out["notes"] = dict(ac.notes)
    return out
