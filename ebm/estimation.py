"""Step one of EBM: estimate the states, forces and moments of a maneuver (paper, "Aircraft State Estimation").

``estimate(maneuver, aircraft)`` builds the 38-state model of :mod:`ebm.dynamics`
and :mod:`ebm.measurements` for the sensors the log carries, takes the initial
condition from the trim segment, runs the extended Kalman-Bucy filter
(:mod:`ebm.ekf`) and the modified Bryson-Frazier smoother
(:mod:`ebm.smoother`), and checks the filter's health (:mod:`ebm.health`).

Initial condition (paper: "computed using the trim data preceding each
maneuver"), from the means over the first ``trim_seconds`` (log metadata,
else the aircraft file's ``filter.trim_seconds``, else 2 s):

* u, v, w from the airspeed and the vanes: alpha = atan(w/u) and the vane
  beta = atan(v/u), so u = V / sqrt(1 + tan^2 alpha + tan^2 beta);
* p, q, r from the gyros;
* attitude from ``phi theta psi`` when the log has them, else from the
  direction of gravity in the accelerometers (in steady flight f = -g_b):
  theta = asin(a_x / |a|), phi = atan2(-a_y, -a_z), psi = 0;
* z from the altimeter (the straight line through the trim samples, at the
  first sample: a glider descends through its trim segment);
* X, Y, Z from the mean accelerations; L, M, N from the angular
  accelerometers when present (inverting Eq. 2), else zero; their
  derivatives zero;
* calibration states zero.

Tuning (:class:`Tuning`), the same for all maneuvers as in the paper but for the noise a sensor's
``"auto"`` sigma leaves to each maneuver's own log:

* ``P0`` diagonal with the standard deviations of :data:`DEFAULT_INITIAL_SIGMA`;
* ``R`` diagonal, the aircraft file's sensor sigmas squared (``filter.measurement_sigma`` per channel
  over them); a sensor whose sigma is ``"auto"`` (or not given) has its channels' noise estimated from
  the maneuver itself, with the Gauss-Markov and model-noise densities (:mod:`ebm.noise`,
  :func:`noise_plan`);
* ``Q`` diagonal.  The Gauss-Markov blocks get their noise on the second
  derivative with spectral density ``sigma^2 dt (2 pi f_b)^6``: for a triple
  integrator measured with noise sigma every dt this makes the filter's
  bandwidth ``f_b`` (``force_bandwidth_hz``, ``moment_bandwidth_hz``); sigma is
  the accelerometer's for X, Y, Z and the angular accelerometer's for L, M, N.
  Kinetic and kinematic states get small densities for model error
  (:data:`DEFAULT_MODEL_NOISE`); the calibrations none (random constants, Eq. 7).

The filter and smoother run compiled (:mod:`ebm.fastfilter`, the same numbers within 1e-9 at a
fraction of the time) wherever that supports the model, which is every model this module builds
(it falls back otherwise, e.g. for a layout with extra states); ``Tuning(reference_filter=True)``
(or ``tuning_for(aircraft, reference_filter=True)``) runs the reference :func:`ebm.ekf.ekf` and
:func:`ebm.smoother.mbf_smoother` instead.

Every default can be overridden per state name in the aircraft file's
``filter`` section (``initial_sigma``, ``process_noise``, ``measurement_sigma``, ``rk4_substeps``,
``trim_seconds``; the noise estimation's ``estimate_noise`` and ``noise_iterations``; the health
check's ``health_window_seconds``, ``divergence_seconds`` and ``divergence_share``).

The paper's filter measures no attitude.  With ``use_attitude_reference``
(``filter`` section, default false) a log's ``phi theta psi`` are measured
too, with the aircraft file's ``sensors.attitude.sigma``; phi and psi are
skipped where the logged pitch exceeds :data:`ATTITUDE_GATE_DEG` (they are
undefined at the vertical).  Without a heading or attitude reference the
heading is unobservable, and in straight flight a yaw-gyro bias trades
against the bank angle (g dphi = V db_r).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from .frozen import FrozenMap

import numpy as np

from . import dynamics, measurements
from .aircraft import Aircraft, sensor_of
from .ekf import EKFModel, FilterError, FilterResult, ekf
from .frames import quat_from_euler
from .health import Health, HealthConfig, assess
from .maneuver import DEFAULT_TRIM_SECONDS, Maneuver
from .noise import NoiseConfig, NoiseEstimate, estimate_noise, process_indices, white_noise_sigma
from .smoother import SmootherResult, mbf_smoother
from .states import GM_QUANTITIES, StateLayout, sensor_calibration, state_unit

__all__ = [
    "Tuning", "SmoothedHistory", "EstimationError", "EstimationProblem", "estimate", "estimation_problem",
    "initial_state", "tuning_for", "filter_and_smooth", "noise_plan", "noise_tuning", "Calibration", "SEPARABLE_RATIO",
    "DEFAULT_INITIAL_SIGMA", "DEFAULT_MODEL_NOISE", "ATTITUDE_GATE_DEG",
]

#: Pitch beyond which a measured phi and psi are not used [deg].
ATTITUDE_GATE_DEG = 70.0

#: Standard deviations of the diagonal P0 (SI), by state name or group.
DEFAULT_INITIAL_SIGMA: Mapping[str, float] = FrozenMap({
    "u": 1.0, "v": 1.0, "w": 1.0,  # [m/s]
    "p": 0.01, "q": 0.01, "r": 0.01,  # [rad/s]
    "q0": 0.02, "q1": 0.02, "q2": 0.02, "q3": 0.02,  # ~2 deg of attitude
    "z": 5.0,  # [m]
    "force": 0.5, "force_dot": 3.0, "force_ddot": 20.0,  # X, Y, Z [m/s^2], [m/s^3], [m/s^4]
    "moment": 0.2, "moment_dot": 2.0, "moment_ddot": 10.0,  # L, M, N [rad/s^2], ...
    "gyro_bias": 0.0035,  # [rad/s] 0.2 deg/s: rate gyros calibrated before flight
    "vane_scale": 0.05,  # [-]
    "vane_bias": 0.02,  # [rad]
    # the further sensor calibrations (filter.calibrations; ebm.states.SENSOR_CALIBRATIONS)
    "accelerometer_bias": 0.2,  # [m/s^2] 0.02 g
    "angular_accelerometer_bias": 0.05,  # [rad/s^2]
    "airspeed_bias": 1.0,  # [m/s]
    "airspeed_scale": 0.05,  # [-]
    "attitude_bias": 0.01,  # [rad] 0.6 deg
})

#: Process-noise spectral densities of the non-Gauss-Markov states (model error), SI per second.
DEFAULT_MODEL_NOISE: Mapping[str, float] = FrozenMap({
    "u": 1e-3, "v": 1e-3, "w": 1e-3,
    "p": 1e-6, "q": 1e-6, "r": 1e-6,
    "q0": 1e-8, "q1": 1e-8, "q2": 1e-8, "q3": 1e-8,
    "z": 1e-2,
})


class EstimationError(ValueError):
    """A maneuver that cannot be estimated (wrong channels, too few samples, the filter failing numerically)."""


@dataclass(frozen=True)
class Tuning:
    """Filter tuning: P0 standard deviations and Q densities per state name, RK4 substeps, trim length.

    ``force_bandwidth_hz`` and ``moment_bandwidth_hz`` set the Gauss-Markov noise (module docstring).
    ``reference_filter`` runs the reference filter and smoother instead of the compiled ones
    (:mod:`ebm.fastfilter`; the same estimates within 1e-9, the full matrices with ``keep_filter``).
    """

    initial_sigma: Mapping[str, float] = field(default_factory=dict)
    process_noise: Mapping[str, float] = field(default_factory=dict)
    #: measurement-noise sigmas by channel (SI) over the aircraft file's, e.g. the recording's own
    measurement_sigma: Mapping[str, float] = field(default_factory=dict)
    #: "auto", True or False: the aircraft file's ``filter.estimate_noise`` (:mod:`ebm.noise`)
    estimate_noise: str | bool = "auto"
    noise: NoiseConfig = NoiseConfig()
    rk4_substeps: int = 2
    trim_seconds: float | None = None
    force_bandwidth_hz: float = 4.0
    moment_bandwidth_hz: float = 4.0
    use_attitude_reference: bool = False
    health: HealthConfig = HealthConfig()
    reference_filter: bool = False


def tuning_for(aircraft: Aircraft, **changes) -> Tuning:
    """The default tuning with the aircraft file's ``filter`` overrides (and ``changes``) applied."""
    f = aircraft.filter
    t = Tuning(
        initial_sigma=dict(f.get("initial_sigma", {})),
        process_noise=dict(f.get("process_noise", {})),
        rk4_substeps=int(f.get("rk4_substeps", Tuning.rk4_substeps)),
        trim_seconds=f.get("trim_seconds"),
        use_attitude_reference=bool(f.get("use_attitude_reference", False)),
        estimate_noise=f.get("estimate_noise", "auto"),
        noise=NoiseConfig(max_iterations=int(f.get("noise_iterations", NoiseConfig.max_iterations))),
        health=replace(
            HealthConfig(),
            **{k: f[key] for key, k in (("health_window_seconds", "window_seconds"), ("divergence_seconds", "max_excursion_seconds"),
                                        ("divergence_share", "max_excursion_share"))
               if key in f},
        ),
    )
    return replace(t, **changes)


def _group(name: str) -> str:
    if name in GM_QUANTITIES:
        return "force" if name in "XYZ" else "moment"
    for suffix in ("_ddot", "_dot"):
        if name.endswith(suffix) and name[: -len(suffix)] in GM_QUANTITIES:
            base = name[: -len(suffix)]
            return ("force" if base in "XYZ" else "moment") + suffix
    cal = sensor_calibration(name)
    if cal is not None:
        return f"{sensor_of(cal[0])}_{cal[1]}"
    if name.startswith("b_"):
        return "gyro_bias"
    if name.endswith("_scale"):
        return "vane_scale"
    if name.endswith("_bias"):
        return "vane_bias"
    return name


def _P0(layout: StateLayout, tuning: Tuning) -> np.ndarray:
    sig = np.array([tuning.initial_sigma.get(n, DEFAULT_INITIAL_SIGMA.get(n, DEFAULT_INITIAL_SIGMA.get(_group(n), 0.0)))
                    for n in layout.names])
    return np.diag(sig**2)


def _Q(layout: StateLayout, aircraft: Aircraft, tuning: Tuning, dt: float) -> np.ndarray:
    s = aircraft.sensors

    override = {**aircraft.filter.get("measurement_sigma", {}), **tuning.measurement_sigma}  # as measurement_model

    def sensor_sigma(channels, default):
        """The RMS sigma of those of a sensor's channels the tuning or the file's ``filter.measurement_sigma``
        gives, else ``default``."""
        given = [override[c] for c in channels if c in override]
        return float(np.sqrt(np.mean(np.square(given)))) if given else default

    sigma_force = sensor_sigma(("ax", "ay", "az"), s.accelerometer_sigma)
    sigma_moment = sensor_sigma(("pdot", "qdot", "rdot"), s.angular_accelerometer_sigma_or_default)
    q = np.zeros(layout.n)
    for i, n in enumerate(layout.names):
        if n in tuning.process_noise:
            q[i] = tuning.process_noise[n]
        elif n in DEFAULT_MODEL_NOISE:
            q[i] = DEFAULT_MODEL_NOISE[n]
        elif _group(n) in ("force_ddot", "moment_ddot"):
            force = _group(n) == "force_ddot"
            sigma = sigma_force if force else sigma_moment
            f_b = tuning.force_bandwidth_hz if force else tuning.moment_bandwidth_hz
            q[i] = sigma**2 * dt * (2.0 * np.pi * f_b) ** 6
    return np.diag(q)


def _trim_mask(maneuver: Maneuver, tuning: Tuning) -> np.ndarray:
    if "trim_seconds" in maneuver.metadata:
        T = maneuver.trim_seconds
    elif tuning.trim_seconds is not None:
        T = tuning.trim_seconds
    else:
        T = DEFAULT_TRIM_SECONDS
    mask = maneuver.t < maneuver.t[0] + T
    mask[0] = True
    return mask


def _value_at_start(t: np.ndarray, y: np.ndarray) -> float:
    """The straight line through the finite samples, at t[0] (a glide descends through its trim segment)."""
    ok = np.isfinite(y)
    if ok.sum() < 3:
        return float(np.nanmean(y))
    slope, intercept = np.polyfit(t[ok] - t[0], y[ok], 1)
    return float(intercept)


def initial_state(maneuver: Maneuver, aircraft: Aircraft, layout: StateLayout, tuning: Tuning = Tuning()) -> np.ndarray:
    """The initial state from the trim segment (module docstring), in ``layout``.

    A channel with no finite sample in the trim segment falls back to its mean
    over the whole log.

    Raises
    ------
    EstimationError
        A channel the initial condition needs has no finite sample at all.
    """
    S = layout
    trim = _trim_mask(maneuver, tuning)

    def samples(ch):
        v = maneuver[ch]
        part = v[trim]
        if np.isfinite(part).any():
            return part[np.isfinite(part)]
        if np.isfinite(v).any():
            return v[np.isfinite(v)]
        raise EstimationError(f"{maneuver.name}: channel '{ch}' has no value; the initial condition needs it")

    def mean(ch):
        return float(np.mean(samples(ch)))

    def circular_mean(ch):
        return float(np.angle(np.mean(np.exp(1j * samples(ch)))))

    x = np.zeros(S.n)
    vanes = [v for v in aircraft.sensors.vanes if v.name in maneuver and np.isfinite(maneuver[v.name]).any()]
    alpha = np.mean([mean(v.name) for v in vanes if v.kind == "alpha"])
    beta = np.mean([mean(v.name) for v in vanes if v.kind == "beta"])
    V = mean("V")
    u = V / np.sqrt(1.0 + np.tan(alpha) ** 2 + np.tan(beta) ** 2)
    x[S.VEL] = [u, u * np.tan(beta), u * np.tan(alpha)]
    x[S.RATES] = [mean(c) for c in ("p", "q", "r")]
    acc = np.array([mean(c) for c in ("ax", "ay", "az")])
    if all(c in maneuver and np.isfinite(maneuver[c]).any() for c in ("phi", "theta", "psi")):
        phi, theta, psi = circular_mean("phi"), mean("theta"), circular_mean("psi")
    else:
        g = np.linalg.norm(acc)
        theta = float(np.arcsin(np.clip(acc[0] / g, -1.0, 1.0)))
        phi = float(np.arctan2(-acc[1], -acc[2]))
        psi = 0.0
    x[S.QUAT] = quat_from_euler(phi, theta, psi)
    h = maneuver["h"]
    x[S.ZPOS] = -_value_at_start(maneuver.t[trim], h[trim]) if np.isfinite(h[trim]).any() else -mean("h")
    x[S.FORCES] = acc
    if all(c in maneuver and np.isfinite(maneuver[c]).any() for c in ("pdot", "qdot", "rdot")):
        params = dynamics.DynamicsParams.from_aircraft(aircraft, layout)
        x[S.MOMENTS] = dynamics.specific_moments_from_rates(x[S.RATES], [mean(c) for c in ("pdot", "qdot", "rdot")], params)
    return x


@dataclass(frozen=True)
class SmoothedHistory:
    """The estimates of one maneuver (time first).

    Attributes
    ----------
    name : maneuver name
    t : (N,) [s]
    layout : the state layout (names of the columns of ``x``)
    channels : the measurement channels used
    x, sigma : (N, n)  smoothed states and standard deviations (MBF, Eqs. 35-36)
    x_filter, sigma_filter : (N, n)  filtered states x_k(+) and standard deviations
    innovation, innovation_sigma : (N, m)  z - h(x(-)) and sqrt(diag D)
    health : the filter's health verdict
    maneuver : the input log (controls, extra channels)
    dropped_channels : measurement channels of the log without a single value (not used)
    noise : the noise estimated from the recording (:mod:`ebm.noise`), or None where none was
    measurement_sigma : {channel: sigma} the filter ran with (SI)
    """

    name: str
    t: np.ndarray
    layout: StateLayout
    channels: tuple[str, ...]
    x: np.ndarray
    sigma: np.ndarray
    x_filter: np.ndarray
    sigma_filter: np.ndarray
    innovation: np.ndarray
    innovation_sigma: np.ndarray
    health: Health
    maneuver: Maneuver
    dropped_channels: tuple[str, ...] = ()
    filter_result: FilterResult | None = None
    smoother_result: SmootherResult | None = None
    noise: NoiseEstimate | None = None
    measurement_sigma: Mapping[str, float] = field(default_factory=lambda: FrozenMap({}))
    #: the prior (P0) standard deviation of each calibration state
    calibration_prior: Mapping[str, float] = field(default_factory=lambda: FrozenMap({}))

    def state(self, name: str) -> np.ndarray:
        """Smoothed history of the state called ``name``, shape (N,)."""
        return self.x[:, self.layout.index(name)]

    @property
    def calibration(self) -> dict[str, tuple[float, float]]:
        """Smoothed calibration constants {name: (value, sigma)} (random constants: the same at every sample)."""
        S = self.layout
        idx = range(S.n)[S.CAL]
        return {S.names[i]: (float(self.x[0, i]), float(self.sigma[0, i])) for i in idx}

    def calibrations(self) -> tuple["Calibration", ...]:
        """Every calibration state with its value, standard error, prior sigma and whether the data separate it
        (:class:`Calibration`)."""
        out = []
        for name, (value, sigma) in self.calibration.items():
            prior = float(self.calibration_prior.get(name, float("nan")))
            out.append(Calibration(name, value, sigma, prior, state_unit(name),
                                   bool(sigma <= SEPARABLE_RATIO * prior) if np.isfinite(prior) and prior > 0 else True))
        return tuple(out)


#: A calibration the data separate from the states: its smoothed sigma at most this share of its prior's
#: (the recording has taken away at least three quarters of its variance)
SEPARABLE_RATIO = 0.5


@dataclass(frozen=True)
class Calibration:
    """A calibration constant as the smoother estimated it: ``value`` and ``sigma`` (SI, ``unit``), the prior
    sigma it started from, and ``separable``: whether the data determined it (sigma at most
    :data:`SEPARABLE_RATIO` of the prior's); where they did not, its value is the prior's with noise and
    says nothing about the sensor."""

    name: str
    value: float
    sigma: float
    prior_sigma: float
    unit: str
    separable: bool


def _normalize_quaternion(layout: StateLayout):
    qs = layout.QUAT

    def normalize(x):
        x = x.copy()
        x[qs] /= np.linalg.norm(x[qs])  # Eq. (22)
        return x

    normalize.quaternion = (qs.start, qs.stop)  # what it normalises, for ebm.fastfilter
    return normalize


@dataclass(frozen=True)
class EstimationProblem:
    """What the filter of one maneuver is given: the model (:class:`~ebm.ekf.EKFModel`), the sample
    times ``t`` (N,) [s], the measurements ``z`` (N, m) in SI (NaN where a channel is missing or gated),
    the prior ``x0`` (n,), ``P0`` (n, n) at the first sample, the state layout and the channels of ``z``;
    ``measurement_model`` is the model behind ``model``'s callbacks (what :mod:`ebm.fastfilter` compiles;
    None where the callbacks are someone else's)."""

    model: EKFModel
    t: np.ndarray
    z: np.ndarray
    x0: np.ndarray
    P0: np.ndarray
    layout: StateLayout
    channels: tuple[str, ...]
    dropped_channels: tuple[str, ...] = ()
    measurement_model: measurements.MeasurementModel | None = None


def _filter_channels(maneuver: Maneuver, aircraft: Aircraft, tuning: Tuning) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The measurement channels the filter uses on ``maneuver`` and those it leaves out for having no finite
    sample (a channel without a single value carries no information: left out, and said so)."""
    try:
        available = measurements.measurement_channels(aircraft, maneuver.channels, attitude=tuning.use_attitude_reference)
    except ValueError as e:
        raise EstimationError(f"{maneuver.name}: {e}") from None
    channels = tuple(c for c in available if np.isfinite(maneuver[c]).any())
    return channels, tuple(c for c in available if c not in channels)


def estimation_problem(maneuver: Maneuver, aircraft: Aircraft, tuning: Tuning | None = None) -> EstimationProblem:
    """The filter's model, measurements and prior for ``maneuver`` (module docstring); :func:`estimate`
    runs the filter and smoother on it.

    Raises
    ------
    EstimationError
        A vane the aircraft file does not declare, or a channel the initial condition needs without a value.
    """
    tuning = tuning_for(aircraft) if tuning is None else tuning
    dt = float(np.median(np.diff(maneuver.t))) if maneuver.n > 1 else 0.0
    channels, dropped = _filter_channels(maneuver, aircraft, tuning)
    layout = aircraft.layout
    mm = measurements.measurement_model(aircraft, channels, layout, sigma=tuning.measurement_sigma)
    dp = mm.dynamics
    x0 = initial_state(maneuver, aircraft, layout, tuning)
    model = EKFModel(
        f=lambda x: dynamics.f(0.0, x, None, dp),
        F=lambda x: dynamics.jacobian(0.0, x, None, dp),
        h=lambda x: measurements.h(0.0, x, None, mm),
        H=lambda x: measurements.jacobian(0.0, x, None, mm),
        Q=_Q(layout, aircraft, tuning, dt),
        R=np.diag(mm.sigma**2),
        normalize=_normalize_quaternion(layout),
        substeps=tuning.rk4_substeps,
        wrapped=np.array([c in measurements.WRAPPED_CHANNELS for c in channels]),
    )
    z = maneuver.stack(channels)
    if "phi" in channels or "psi" in channels:
        theta = maneuver["theta"] if "theta" in maneuver else np.full(maneuver.n, np.nan)
        near_vertical = ~(np.abs(theta) <= np.radians(ATTITUDE_GATE_DEG))  # an unknown pitch counts as vertical
        for c in ("phi", "psi"):
            if c in channels:
                z[near_vertical, channels.index(c)] = np.nan
    return EstimationProblem(model, maneuver.t, z, x0, _P0(layout, tuning), layout, channels, dropped, mm)


def filter_and_smooth(problem: EstimationProblem, reference: bool = False,
                      adjoints: bool = False, supported: bool = False) -> tuple[FilterResult, SmootherResult]:
    """Filter and smooth ``problem``: compiled (:mod:`ebm.fastfilter`) where it supports the model and
    ``reference`` is false, else :func:`~ebm.ekf.ekf` and :func:`~ebm.smoother.mbf_smoother` (with the
    adjoint variables kept when ``adjoints``, for :func:`ebm.noise.statistics`).  ``supported`` says the
    compiled filter was found to support this problem's model already (its noise alone changed since), so
    that the check is not made again.

    Raises
    ------
    FilterError
        The filter failed numerically (the message gives the time).
    """
    if not reference:
        from . import fastfilter  # imported (numba with it) when first needed, not with this module

        if supported or fastfilter.unsupported_reason(problem) is None:
            return fastfilter.filter_and_smooth(problem, check=False)
    fr = ekf(problem.model, problem.t, problem.z, problem.x0, problem.P0)
    return fr, mbf_smoother(fr, problem.model.normalize, adjoints=adjoints)


def estimate(maneuver: Maneuver, aircraft: Aircraft, tuning: Tuning | None = None, keep_filter: bool = False) -> SmoothedHistory:
    """Filter and smooth one maneuver (module docstring).

    ``keep_filter`` keeps the :class:`~ebm.ekf.FilterResult` and :class:`~ebm.smoother.SmootherResult`
    (the compiled filter's lean ones: states, variances, innovations, D's diagonal and log det, NIS;
    the reference's full matrices with ``tuning.reference_filter``).

    Raises
    ------
    EstimationError
        Too few samples, a vane the aircraft file does not declare, or a filter
        that fails numerically (with the time).  A filter that runs but whose
        innovations leave their bounds is not an error: ``health.diverged`` says so.
    """
    tuning = tuning_for(aircraft) if tuning is None else tuning
    dt = float(np.median(np.diff(maneuver.t))) if maneuver.n > 1 else 0.0
    trim = _trim_mask(maneuver, tuning)
    window = max(1, int(round(tuning.health.window_seconds / dt))) if dt > 0 else 1
    after_trim = int(np.count_nonzero(~trim))
    if after_trim < window:
        raise EstimationError(
            f"{maneuver.name}: {after_trim} samples after the {maneuver.t[trim][-1] - maneuver.t[0] + dt:g} s trim segment; "
            f"at least {window} ({tuning.health.window_seconds:g} s) are needed to estimate and judge the filter"
        )
    start, estimated = noise_plan(maneuver, aircraft, tuning)
    problem = estimation_problem(maneuver, aircraft, replace(tuning, measurement_sigma={**start, **tuning.measurement_sigma}))
    layout, channels = problem.layout, problem.channels
    # the process densities are estimated with the measurement noise, but those the tuning gives
    blocks = np.array([bool(estimated) and layout.names[i] not in tuning.process_noise for i in process_indices(problem)])
    noise = None
    try:
        if estimated or blocks.any():
            problem, fr, sm, noise = estimate_noise(
                problem, [c in estimated for c in channels], tuning.noise, estimate_blocks=blocks,
                reference=tuning.reference_filter)
        else:
            fr, sm = filter_and_smooth(problem, reference=tuning.reference_filter)
    except FilterError as e:
        raise EstimationError(f"{maneuver.name}: the filter failed: {e}") from None
    health = assess(fr, channels, tuning.health)
    return SmoothedHistory(
        name=maneuver.name, t=maneuver.t, layout=layout, channels=channels,
        x=sm.x, sigma=sm.sigma, x_filter=fr.x_post,
        sigma_filter=fr.sigma_post,
        innovation=fr.innovation, innovation_sigma=fr.innovation_sigma, health=health, maneuver=maneuver,
        dropped_channels=problem.dropped_channels,
        filter_result=fr if keep_filter else None, smoother_result=sm if keep_filter else None,
        noise=noise, measurement_sigma=FrozenMap(dict(zip(channels, np.sqrt(np.diag(problem.model.R)).tolist()))),
        calibration_prior=FrozenMap({layout.names[i]: float(np.sqrt(problem.P0[i, i])) for i in range(layout.n)[layout.CAL]}),
    )


def noise_plan(maneuver: Maneuver, aircraft: Aircraft, tuning: Tuning) -> tuple[dict[str, float], tuple[str, ...]]:
    """What :func:`estimate` does about the noise of ``maneuver`` (:mod:`ebm.noise`): the starting sigma of
    every channel whose sensor's sigma is "auto" (the white-noise level of its samples, or the default
    where they show none) and the channels whose sigma is estimated; with them the process densities of
    :func:`ebm.noise.process_indices` are (the Gauss-Markov forces and moments, u v w z, any random-walk
    calibration; but those the tuning's ``process_noise`` names).

    A channel the tuning's ``measurement_sigma`` or the file's ``filter.measurement_sigma`` gives is not
    "auto".  ``estimate_noise`` "auto" estimates the auto channels and, when there are any, the
    densities; True every channel and the densities; False nothing.
    """
    s = aircraft.sensors
    given = set(aircraft.filter.get("measurement_sigma", {})) | set(tuning.measurement_sigma)
    channels, _ = _filter_channels(maneuver, aircraft, tuning)
    auto = [c for c in channels if s.sensor_of(c) in s.auto_sigma and c not in given]
    start = {}
    for c in auto:
        sigma = white_noise_sigma(maneuver[c])
        if np.isfinite(sigma) and sigma > 0:
            start[c] = sigma
    mode = tuning.estimate_noise
    if mode is True:
        estimated = tuple(channels)
    elif mode == "auto":
        estimated = tuple(auto)
    else:
        estimated = ()
    return start, estimated


def noise_tuning(tuning: Tuning, sh: SmoothedHistory) -> Tuning:
    """``tuning`` with the noise ``sh`` was estimated with, fixed (no estimation): to run its filter again
    (an augmented model, another inertia) on the same noise."""
    process = dict(tuning.process_noise)
    if sh.noise is not None:
        process.update(zip(sh.noise.process_states, sh.noise.q.tolist()))
    return replace(tuning, measurement_sigma={**tuning.measurement_sigma, **sh.measurement_sigma},
                   process_noise=process, estimate_noise=False)
