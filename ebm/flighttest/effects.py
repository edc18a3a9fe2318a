"""Concealed effects: physics the truth has and the aircraft file and default model do not.

An effect plugs into the truth simulator by name (``ebm simulate --effect
NAME[:param=value,...]``) through hooks, so it can act on the aerodynamics,
the sensors or the mass properties without editing the simulator core:

``true_aircraft(aircraft)``
    the airframe as it really is (mass properties, sensor positions, engine);
``state_names`` / ``initial_state`` / ``state_derivative``
    states of its own, integrated with the rigid body;
``separation(ctx, states)``
    the flow-separation variable used by the aerodynamics (``None``: quasi-steady);
``aero_increment(ctx, states)``
    additive coefficient increments {``'CL'``, ``'CD'``, ``'CC'``, ``'Cl'``, ``'Cm'``, ``'Cn'``};
``body_force_moment(ctx, states)``
    extra body force [N] and moment about the centre of mass [N m];
``sensor_signals(t, signals, rng)``
    the continuous sensor outputs before the presampling filter (``rng`` for an effect with a random
    part, such as a structural mode excited by turbulence);
``extra_channels(t, truth, rng)``
    channels the log gains (e.g. a thrust channel the model does not use):
    ``{name: (values at the sample times, unit)}``, noise up to the effect.

Every hook has a no-op default.  All arrays of the dynamic hooks have a
leading batch axis (one entry per maneuver simulated together).

Effects here: ``separation-lag``, ``vane-lag``, ``accel-lever-arm``,
``engine-gyro``, ``ixz-error``, ``cg-offset``, ``thrust``, ``structural-mode``, ``spoiler``.  Their default parameters are
moderate strengths.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import ClassVar

import numpy as np
from scipy import signal

from ..aircraft import Aircraft, Inertia
from ..maneuver import is_vane

__all__ = ["Effect", "EFFECTS", "make_effect", "parse_effect_spec", "AeroContext"]


class AeroContext:
    """Flight condition handed to the dynamic hooks; arrays of shape (B,).

    Attributes: ``t`` [s], ``alpha``, ``beta`` [rad] (beta = asin(v/V)), ``V`` [m/s],
    ``rho`` [kg/m^3], ``qbar`` [Pa], ``p_hat q_hat r_hat``, ``controls`` {name: [rad]},
    ``alpha_dot`` [rad/s] (None before the forces are known), ``aircraft`` (true), ``aero``.
    """

    __slots__ = ("t", "alpha", "beta", "V", "rho", "qbar", "p_hat", "q_hat", "r_hat", "controls", "alpha_dot", "aircraft", "aero")

    def __init__(self, **kw):
        for k in self.__slots__:
            setattr(self, k, kw.get(k))


class Effect:
    """Base class of a concealed effect; subclasses set ``name``, ``acts_on``, ``defaults``."""

    name: ClassVar[str] = ""
    acts_on: ClassVar[str] = ""  # 'aerodynamics', 'sensors', 'mass properties', ...
    description: ClassVar[str] = ""
    defaults: ClassVar[Mapping[str, float]] = {}
    units: ClassVar[Mapping[str, str]] = {}

    def __init__(self, **params):
        unknown = set(params) - set(self.defaults)
        if unknown:
            known = ", ".join(f"{k} [{self.units.get(k, '-')}]" for k in self.defaults) or "none"
            raise ValueError(f"effect '{self.name}' has no parameter {', '.join(sorted(unknown))} (parameters: {known})")
        self.params = {**self.defaults, **{k: float(v) for k, v in params.items()}}

    def __repr__(self):
        return f"{self.name}:" + ",".join(f"{k}={v:g}" for k, v in self.params.items())

    def to_dict(self) -> dict:
        return {"name": self.name, "acts_on": self.acts_on, "params": dict(self.params), "units": dict(self.units)}

    # hooks -------------------------------------------------------------
    def true_aircraft(self, aircraft: Aircraft) -> Aircraft:
        return aircraft

    @property
    def state_names(self) -> tuple[str, ...]:
        return ()

    def initial_state(self, ctx: AeroContext) -> np.ndarray:
        return np.zeros(np.shape(ctx.alpha) + (len(self.state_names),))

    def state_derivative(self, ctx: AeroContext, states: np.ndarray) -> np.ndarray:
        return np.zeros_like(states)

    def separation(self, ctx: AeroContext, states: np.ndarray):
        return None

    def aero_increment(self, ctx: AeroContext, states: np.ndarray) -> dict:
        return {}

    def body_force_moment(self, ctx: AeroContext, states: np.ndarray):
        return None

    def sensor_signals(self, t: np.ndarray, signals: dict, rng: np.random.Generator | None = None) -> dict:
        return signals

    def extra_channels(self, t: np.ndarray, truth: Mapping[str, np.ndarray], rng: np.random.Generator) -> dict:
        return {}


class SeparationLag(Effect):
    """Flow-separation lag (dynamic stall hysteresis), Goman-Khrabrov:
    ``tau1 x_dot + x = x0(alpha - tau2 alpha_dot)`` with tau1, tau2 in units of c/V."""

    name = "separation-lag"
    acts_on = "aerodynamics"
    description = "flow separation lags alpha (dynamic-stall hysteresis in lift, drag and pitching moment)"
    defaults = {"tau1": 15.0, "tau2": 4.0}
    units = {"tau1": "c/V", "tau2": "c/V"}

    @property
    def state_names(self):
        return ("x",)

    def initial_state(self, ctx):
        return ctx.aero.separation_static(ctx.alpha, ctx.beta)[..., None]

    def separation(self, ctx, states):
        return states[..., 0]

    def state_derivative(self, ctx, states):
        tc = ctx.aircraft.chord / ctx.V  # [s] per c/V
        x0 = ctx.aero.separation_static(ctx.alpha - self.params["tau2"] * tc * ctx.alpha_dot, ctx.beta)
        return ((x0 - states[..., 0]) / (self.params["tau1"] * tc))[..., None]


def _first_order_lag(t: np.ndarray, x: np.ndarray, tau: float) -> np.ndarray:
    """``tau y' + y = x`` on the uniform grid ``t``, exact for piecewise-linear input, settled at x[0]."""
    dt = t[1] - t[0]
    b, a, _ = signal.cont2discrete(([1.0], [tau, 1.0]), dt, method="foh")
    b = np.ravel(b)
    zi = signal.lfilter_zi(b, a) * x[0]
    return signal.lfilter(b, a, x, zi=zi)[0]


class VaneLag(Effect):
    """First-order lag of the air-data vanes (pneumatic or mechanical), time constant ``tau`` [s]."""

    name = "vane-lag"
    acts_on = "sensors"
    description = "alpha and beta vanes respond with a first-order lag"
    defaults = {"tau": 0.08}
    units = {"tau": "s"}

    def sensor_signals(self, t, signals, rng=None):
        out = dict(signals)
        for k, v in signals.items():
            if is_vane(k):
                out[k] = _first_order_lag(t, v, self.params["tau"])
        return out


class AccelLeverArm(Effect):
    """The accelerometer cluster sits elsewhere than the aircraft file says (offset [m])."""

    name = "accel-lever-arm"
    acts_on = "sensors"
    description = "accelerometer position differs from the aircraft file"
    defaults = {"dx": 0.5, "dy": 0.0, "dz": 0.3}
    units = {"dx": "m", "dy": "m", "dz": "m"}

    def true_aircraft(self, aircraft):
        s = aircraft.sensors
        pos = tuple(np.add(s.accelerometer_position, [self.params["dx"], self.params["dy"], self.params["dz"]]).tolist())
        return aircraft.replace(sensors=dataclasses.replace(s, accelerometer_position=pos))


class EngineGyro(Effect):
    """Rotating engine and propeller: angular momentum ``H`` [kg m^2/s] along +x_b the file leaves out."""

    name = "engine-gyro"
    acts_on = "mass properties"
    description = "engine/propeller angular momentum (gyroscopic C3, C7, C10 terms)"
    defaults = {"H": 1200.0}
    units = {"H": "kg m^2/s"}

    def true_aircraft(self, aircraft):
        H = np.add(aircraft.engine_angular_momentum, [self.params["H"], 0.0, 0.0])
        return aircraft.replace(engine_angular_momentum=tuple(H.tolist()))


class IxzError(Effect):
    """The true product of inertia differs from the file's by ``dIxz`` [kg m^2]."""

    name = "ixz-error"
    acts_on = "mass properties"
    description = "product of inertia Ixz differs from the aircraft file"
    defaults = {"dIxz": 150.0}
    units = {"dIxz": "kg m^2"}

    def true_aircraft(self, aircraft):
        I = aircraft.inertia
        return aircraft.replace(inertia=Inertia(I.Ixx, I.Iyy, I.Izz, I.Ixz + self.params["dIxz"]))


class CgOffset(Effect):
    """The true centre of mass lies ``(dx, 0, dz)`` [m] from the file's.

    Every position measured from the centre of mass (sensors, moment
    reference) shifts by ``-d``; the inertia about the true centre of mass
    follows the parallel-axis theorem.
    """

    name = "cg-offset"
    acts_on = "mass properties"
    description = "centre of mass differs from the aircraft file"
    defaults = {"dx": -0.08, "dz": 0.0}
    units = {"dx": "m", "dz": "m"}

    def true_aircraft(self, aircraft):
        d = np.array([self.params["dx"], 0.0, self.params["dz"]])
        s = aircraft.sensors

        def shift(p):
            return tuple((np.asarray(p) - d).tolist())

        sensors = dataclasses.replace(
            s,
            accelerometer_position=shift(s.accelerometer_position),
            airspeed_position=shift(s.airspeed_position),
            vanes=tuple(dataclasses.replace(v, position=shift(v.position)) for v in s.vanes),
        )
        I = aircraft.inertia.matrix - aircraft.mass * (d @ d * np.eye(3) - np.outer(d, d))
        inertia = Inertia(I[0, 0], I[1, 1], I[2, 2], -I[0, 2])
        return aircraft.replace(sensors=sensors, aero_reference=shift(aircraft.aero_reference), inertia=inertia)


class UnmodeledThrust(Effect):
    """A propulsive force the aircraft file knows nothing of (a sustainer engine), logged as the extra channel
    ``thrust [N]``: ``T(t) = T_max (1 + tanh(3 sin(2 pi t / period))) / 2`` along +x_b through the centre of
    mass, the throttle switching between idle and full every half period.  The log records T with 1 %
    of T_max noise."""

    name = "thrust"
    acts_on = "external force"
    description = "an engine thrust the model does not use, logged in a channel it does not know"
    defaults = {"T_max": 300.0, "period": 8.0}
    units = {"T_max": "N", "period": "s"}

    def thrust(self, t):
        return self.params["T_max"] * 0.5 * (1.0 + np.tanh(3.0 * np.sin(2.0 * np.pi * np.asarray(t) / self.params["period"])))

    def body_force_moment(self, ctx, states):
        T = self.thrust(ctx.t) * np.ones_like(ctx.alpha)
        zero = np.zeros_like(T)
        return np.stack([T, zero, zero], axis=-1), np.stack([zero, zero, zero], axis=-1)

    def extra_channels(self, t, truth, rng):
        return {"thrust": (self.thrust(t) + rng.normal(0.0, 0.01 * self.params["T_max"], np.shape(t)), "N")}


class StructuralMode(Effect):
    """A lightly damped structural mode (wing bending) excited by turbulence, seen by the accelerometer.

    The accelerometer's z reading gains the modal acceleration ``a(t)``: white noise through the
    second-order band-pass ``2 zeta w s / (s^2 + 2 zeta w s + w^2)``, ``w = 2 pi f``, scaled to the RMS
    ``rms`` [m/s^2], and ``x_share`` of it in x.  A rigid-body model cannot produce an oscillation at
    ``f``; the filter partly absorbs it into the force states."""

    name = "structural-mode"
    acts_on = "sensors"
    description = "a lightly damped structural mode (wing bending) in the accelerometers"
    defaults = {"f": 3.2, "zeta": 0.04, "rms": 0.2, "x_share": 0.0}
    units = {"f": "Hz", "zeta": "-", "rms": "m/s^2", "x_share": "-"}

    def modal_acceleration(self, t, rng) -> np.ndarray:
        z = self.params["zeta"]
        dt = float(t[1] - t[0])
        w = 2.0 / dt * np.tan(np.pi * self.params["f"] * dt)  # pre-warped: the digital peak lands on f
        b, a, _ = signal.cont2discrete(([2.0 * z * w, 0.0], [1.0, 2.0 * z * w, w * w]), dt, method="bilinear")
        n_settle = int(np.ceil(10.0 / (z * w * dt)))  # start the record with the mode already in its steady state
        x = signal.lfilter(np.ravel(b), a, rng.normal(0.0, 1.0, t.size + n_settle))[n_settle:]
        return x * (self.params["rms"] / max(float(np.std(x)), 1e-300))

    def sensor_signals(self, t, signals, rng=None):
        rng = rng if rng is not None else np.random.default_rng(0)
        a = self.modal_acceleration(np.asarray(t, float), rng)
        out = dict(signals)
        out["az"] = signals["az"] + a
        if self.params["x_share"]:
            out["ax"] = signals["ax"] + self.params["x_share"] * a
        return out


class Spoiler(Effect):
    """An airbrake the log does not record, opened in steps: from ``start`` [s] for ``duration`` [s] every
    ``period`` [s], it adds ``dCL``, ``dCD`` and ``dCm`` while open.  No log channel follows it (the
    library's ``step-input`` hypothesis stands for it)."""

    name = "spoiler"
    acts_on = "aerodynamics"
    description = "an unlogged airbrake opened in steps (lift, drag and pitching moment increments)"
    defaults = {"dCL": -0.12, "dCD": 0.04, "dCm": -0.015, "start": 5.0, "duration": 4.0, "period": 12.0}
    units = {"dCL": "-", "dCD": "-", "dCm": "-", "start": "s", "duration": "s", "period": "s"}

    def open_at(self, t) -> np.ndarray:
        """1 where the airbrake is open at the times ``t`` [s], else 0."""
        t = np.asarray(t, float)
        p = self.params
        return ((t >= p["start"]) & (np.mod(t - p["start"], p["period"]) < p["duration"])).astype(float)

    def aero_increment(self, ctx, states):
        s = self.open_at(ctx.t) * np.ones_like(ctx.alpha)
        return {"CL": self.params["dCL"] * s, "CD": self.params["dCD"] * s, "Cm": self.params["dCm"] * s}


#: Effects by name.
EFFECTS: dict[str, type[Effect]] = {
    cls.name: cls
    for cls in (SeparationLag, VaneLag, AccelLeverArm, EngineGyro, IxzError, CgOffset, UnmodeledThrust, StructuralMode,
                Spoiler)
}


def make_effect(name: str, **params) -> Effect:
    """The effect called ``name`` with ``params`` (defaults for the rest)."""
    try:
        cls = EFFECTS[name]
    except KeyError:
        raise ValueError(f"unknown effect '{name}' (effects: {', '.join(EFFECTS)})") from None
    return cls(**params)


def parse_effect_spec(spec: str) -> Effect:
    """``NAME[:param=value,...]`` -> the effect, e.g. ``separation-lag:tau1=20,tau2=5``."""
    name, _, rest = spec.partition(":")
    params = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq:
            raise ValueError(f"effect parameter '{item}' in '{spec}' must be written param=value")
        try:
            params[key.strip()] = float(value)
        except ValueError:
            raise ValueError(f"effect parameter {key.strip()} = '{value}' in '{spec}' is not a number") from None
    return make_effect(name.strip(), **params)
