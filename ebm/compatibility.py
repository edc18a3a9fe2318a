"""The data compatibility check (flight path reconstruction): sensor errors from the kinematics alone.

Before any aerodynamics, the recorded accelerations and rates must integrate into the recorded airspeed,
vanes, attitude and altitude.  Where they do not, the sensors carry errors: biases and scale factors of
the accelerometers and rate gyros, air-data biases and scale factors, time shifts between channels.
:func:`check_compatibility` estimates them by output error (maximum likelihood), as Jategaonkar,
*Flight Vehicle System Identification* (2nd ed., AIAA 2015), ch. 10, and Klein & Morelli, *Aircraft
System Identification* (AIAA 2006), ch. 10, do; :meth:`CompatibilityResult.corrected` returns a log
with the separable corrections applied, for :func:`ebm.estimation.estimate` to run on.

Model (flat earth, air-relative velocity, body axes x forward, y right, z down)
--------------------------------------------------------------------------------
States ``x = (u, v, w, phi, theta, psi, h)`` per maneuver.  Inputs: the accelerometers and rate gyros,
corrected by the input model ``a_m = (1 + s) a + b`` (so ``a = (a_m - b) / (1 + s)``; the same for
``p q r``), the accelerometers delayed by ``tau_a`` (``a(t) = a_m(t + tau_a)``), and transferred from
their position ``r_a`` to the centre of mass (Jategaonkar Eq. 10.8)::

    a_cg = a - (omega_dot x r_a + omega x (omega x r_a))

``omega_dot`` is the log's ``pdot qdot rdot`` (delayed by their own ``tau``) where the log has them and
``angular_acceleration`` allows it, else the Savitzky-Golay derivative (cubic, over
``derivative_seconds``) of the measured rates divided by ``1 + s`` of each gyro (the derivative of the
corrected rates; a bias drops out).  State equations (Eq. 10.11)::

    u_dot     = a_x - g sin(theta)            + r v - q w
    v_dot     = a_y + g sin(phi) cos(theta)   + p w - r u
    w_dot     = a_z + g cos(phi) cos(theta)   + q u - p v
    phi_dot   = p + (q sin(phi) + r cos(phi)) tan(theta)
    theta_dot = q cos(phi) - r sin(phi)
    psi_dot   = (q sin(phi) + r cos(phi)) / cos(theta)
    h_dot     = u sin(theta) - v sin(phi) cos(theta) - w cos(phi) cos(theta) - W_d

integrated by 4th-order Runge-Kutta from sample to sample with the inputs interpolated linearly (the
midpoint input is the mean of the two samples, as the book's ``ruku4``).  A gap of more than 1.5 sample
intervals and at most ``bridge_seconds`` is crossed in steps of at most one interval with the inputs
interpolated across it; a longer one splits the maneuver into segments with their own initial states
(the recording holds no inputs to integrate across it).  NaN outputs are left out of the residuals;
NaN inputs in a fit window are refused.  The
Euler-angle kinematics are singular at theta = +-90 deg: a window that pitches beyond
:data:`MAX_PITCH_DEG` is refused.

A constant wind does not enter the air-relative kinematics (``d/dt v_air = f + g_b - omega x v_air``
whatever the constant wind), so its north and east components leave every output here unchanged and
cannot be estimated without ground-speed or position measurements, which Maneuver log v1 does not carry;
only its down component ``W_d`` (a steady vertical air-mass motion) enters, through ``h_dot`` (group
``wind``, one per maneuver).

Outputs (Eqs. 10.12-10.13, each sensor at its position from the aircraft file):
``V = (1 + s_V) |v + omega x r_V| + b_V``; each alpha vane ``(1 + s) atan2(w1, u1) + b`` and each beta
vane ``(1 + s) atan2(v1, u1) + b`` with ``(u1, v1, w1) = v + omega x r_vane``; ``phi theta psi`` and
``h``.  The psi residual is wrapped to (-pi, pi].  A channel delayed by ``tau`` reads
``z(t) = y(t - tau)``: the residual at a sample ``t_k`` is ``z(t_k) - y(t_k - tau)`` with the model
output interpolated linearly.  This is the comparison of ``z(t + tau)`` with ``y(t)`` of the books with
the interpolation moved onto the smooth model: interpolating noisy samples at a fraction ``f`` of an
interval scales their noise variance by ``(1 - f)^2 + f^2`` and would pull every estimated shift
towards half a sample.  A channel with a time shift is compared only at samples at least
``max_time_shift`` from the ends of the window.  The gyros are the time reference (no shift).

Estimation
----------
Parameters (each selectable by group or by name, :data:`PARAMETER_GROUPS`): biases and scale factors
of ``ax ay az p q r``, the time shift of the accelerometers and of the angular accelerometers; bias and
scale of ``V`` and of every vane; a time shift of every output channel; ``W_d`` per maneuver; the
initial states of every maneuver (always estimated; psi0 only where psi is measured).  Several
maneuvers are fitted together: calibrations common to all, unless ``per_maneuver`` names their group
(a gyro re-zeroed before each run), initial states and wind per maneuver.

Output error, maximum likelihood with the noise covariance ``R`` diagonal and unknown: each output is
weighted by ``1/sigma^2``; ``sigma`` starts from the aircraft file's sensor sigma and is re-estimated
from the residuals (their RMS) at every iteration, the textbook's relaxation (Jategaonkar Eq. 4.15).
The step is Levenberg-Marquardt on the Gauss-Newton normal equations with a forward-difference
sensitivity matrix; the simulations of all maneuvers and all perturbed parameters run as one batch.
Converged when the relative change of the likelihood cost is below ``cost_tolerance`` or every
parameter moved by less than ``step_tolerance`` of its standard error.

Accuracy.  The Cramer-Rao bound ``M^-1`` (``M = sum S^T R^-1 S``) assumes white residuals.  In a
kinematic reconstruction the inputs' own noise is integrated into the outputs (an attitude random walk
from the gyro noise, a velocity random walk from the accelerometers'), and the estimates err by
several times that bound.  The standard errors are the sandwich ``M^-1 Omega M^-1`` with ``Omega`` the
sum of

* Morelli & Klein's term for coloured residuals ("Accuracy of aerodynamic model parameters estimated
  from flight test data", J. Guidance, Control, and Dynamics 20(1), 1997):
  ``sum_i sum_j S_i^T R^-1 R_vv(i - j) R^-1 S_j``, ``R_vv`` the residuals' auto- and
  cross-correlations of each maneuver over every lag (computed by FFT), and
* the propagation of the inputs' white noise through the linearised kinematics:
  ``(S^T R^-1 J_u) Q_u (S^T R^-1 J_u)^T``, ``Q_u`` the accelerometers' and gyros' (and logged angular
  accelerometers') noise variance from each recording (second differences,
  :func:`ebm.noise.white_noise_sigma`), computed backwards as adjoints.

Morelli & Klein's correction is preferred over an effective-sample-size inflation because it weighs the
residual spectrum by each parameter's own sensitivity spectrum.  It cannot see all of an integrated
error, though: the residuals are what the fit leaves, and the fit removes from them the part of a random
walk that lies along the parameters' own sensitivities (a bias and an initial condition absorb a
random walk's trend), which is the part that errs the estimates.  The input term supplies it.  The
residuals still hold the rest of the propagated input noise, which the sum then counts twice: the
standard errors err on the large side by that much.  ``Parameter.cramer_rao`` keeps the white-residual
bound.  The derivative of the rates (where ``omega_dot`` is derived) and the time shifts are taken as
noise-free in the input term.

A parameter is *not separable* where its standard error exceeds :data:`SEPARABLE_RATIO` of the
plausible magnitude of its kind (:data:`PLAUSIBLE`: the data would not resolve an error of plausible
size at two standard errors), or where it correlates beyond ``correlation_limit`` (0.95) with an
estimated parameter that fails that test (the reason names it): their split is then not determined,
and applying the one without the other would be wrong.  Correlation between two parameters that are
each resolved is listed (:attr:`Parameter.correlated`) but does not make them inseparable: the
standard errors already carry it, and :meth:`CompatibilityResult.corrected` applies both (an
accelerometer's scale factor and bias correlate near 1 wherever it reads about -g, and both are
still determined to a few per cent of their plausible size by maneuvers that vary the load factor).
Initial states are nuisance parameters: never applied, never a reason.
:meth:`CompatibilityResult.corrected` applies only the separable parameters.
"""
from __future__ import annotations

import dataclasses
import enum
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, signal

from .aircraft import Aircraft
from .frozen import FrozenMap
from .maneuver import Maneuver, is_vane
from .threads import one_blas_thread
from .units import G0

__all__ = [
    "DEFAULT_GROUPS",
    "INPUT_CHANNELS",
    "MAX_PITCH_DEG",
    "PARAMETER_GROUPS",
    "PLAUSIBLE",
    "SEPARABLE_RATIO",
    "STATE_NAMES",
    "CompatibilityConfig",
    "CompatibilityError",
    "CompatibilityResult",
    "FitStatus",
    "ManeuverFit",
    "Parameter",
    "check_compatibility",
    "parameter_names",
]

#: Kinematic states, in vector order.
STATE_NAMES: tuple[str, ...] = ("u", "v", "w", "phi", "theta", "psi", "h")
#: Input channels every log must carry (accelerometers, rate gyros).
INPUT_CHANNELS: tuple[str, ...] = ("ax", "ay", "az", "p", "q", "r")
#: Output channels every log must carry, besides at least one alpha vane.
REQUIRED_OUTPUTS: tuple[str, ...] = ("V", "phi", "theta", "h")
#: Largest pitch attitude [deg] a fit window may reach (the Euler kinematics are singular at 90 deg).
MAX_PITCH_DEG = 80.0
#: A parameter is separable when its standard error is at most this share of its plausible magnitude.
SEPARABLE_RATIO = 0.5

_ANGULAR_ACCELERATIONS = ("pdot", "qdot", "rdot")
_ATTITUDE = ("phi", "theta", "psi")

#: Parameter groups and their members; ``<vane>`` stands for each vane of the logs.
PARAMETER_GROUPS: Mapping[str, tuple[str, ...]] = FrozenMap({
    "accelerometer_bias": ("ax_bias", "ay_bias", "az_bias"),
    "accelerometer_scale": ("ax_scale", "ay_scale", "az_scale"),
    "gyro_bias": ("p_bias", "q_bias", "r_bias"),
    "gyro_scale": ("p_scale", "q_scale", "r_scale"),
    "accelerometer_time_shift": ("accelerometer_time_shift",),
    "angular_accelerometer_time_shift": ("angular_accelerometer_time_shift",),
    "airspeed_bias": ("V_bias",),
    "airspeed_scale": ("V_scale",),
    "vane_bias": ("<vane>_bias",),
    "vane_scale": ("<vane>_scale",),
    "airspeed_time_shift": ("V_time_shift",),
    "vane_time_shift": ("<vane>_time_shift",),
    "altimeter_time_shift": ("h_time_shift",),
    "attitude_time_shift": ("phi_time_shift", "theta_time_shift", "psi_time_shift"),
    "wind": ("wind_down",),
})

#: The groups estimated by default: attitude is the reference (no shift), no wind, no input shifts.
DEFAULT_GROUPS: tuple[str, ...] = (
    "accelerometer_bias", "gyro_bias", "accelerometer_scale", "gyro_scale", "vane_scale", "vane_bias",
    "airspeed_bias", "airspeed_time_shift", "vane_time_shift", "altimeter_time_shift",
)

#: Plausible magnitude of each kind of parameter (SI), the yardstick of separability.
PLAUSIBLE: Mapping[str, float] = FrozenMap({
    "accelerometer_bias": 0.2,  # [m/s^2] 0.02 g, as ebm.estimation's prior
    "accelerometer_scale": 0.05,  # [-] "several percent"
    "gyro_bias": math.radians(0.5),  # [rad/s]
    "gyro_scale": 0.05,  # [-]
    "accelerometer_time_shift": 0.1,  # [s]
    "angular_accelerometer_time_shift": 0.1,  # [s]
    "airspeed_bias": 1.0,  # [m/s], as ebm.estimation's prior
    "airspeed_scale": 0.05,  # [-]
    "vane_bias": math.radians(1.0),  # [rad]
    "vane_scale": 0.1,  # [-] vane upwash factors of several percent to 10 % and more
    "airspeed_time_shift": 0.1,  # [s]
    "vane_time_shift": 0.1,  # [s]
    "altimeter_time_shift": 0.1,  # [s]; pressure lines delay more, but so does the signal change slowly
    "attitude_time_shift": 0.1,  # [s]
    "wind": 1.0,  # [m/s] vertical air-mass motion
})

_STATE_UNITS = ("m/s", "m/s", "m/s", "rad", "rad", "rad", "m")


class CompatibilityError(ValueError):
    """A log, an aircraft or a configuration the compatibility check cannot use; the message says which."""


class FitStatus(enum.Enum):
    """How the iterations ended."""

    CONVERGED = "converged"  # the cost or the parameters stopped changing within the tolerances
    MAX_ITERATIONS = "max_iterations"  # max_iterations reached first; the estimates are the last accepted ones
    STALLED = "stalled"  # no Levenberg-Marquardt step lowered the cost; the estimates are the last accepted ones


@dataclass(frozen=True)
class CompatibilityConfig:
    """What the compatibility check estimates and how (every field validated on construction).

    Parameters
    ----------
    estimate : tuple of str
        Parameter groups (:data:`PARAMETER_GROUPS`) or single parameters (``'ax_bias'``,
        ``'alpha_r_scale'``) to estimate; default :data:`DEFAULT_GROUPS`.  Initial states are always
        estimated.
    per_maneuver : tuple of str
        Groups or parameters among ``estimate`` estimated separately for every maneuver instead of once
        for all (default none: one instrumentation, common calibrations).
    values : mapping of str to float
        Values (SI) of parameters by name: the fixed value of one not estimated (default 0: no error),
        the starting value of one estimated.
    max_iterations : int
        Most Levenberg-Marquardt iterations (default 30).
    cost_tolerance : float
        Convergence: relative change of the likelihood cost (the mean change of the residual
        variances) below this (default 1e-6).
    step_tolerance : float
        Convergence: every parameter moved by less than this share of its standard error (1e-3).
    window : (float, float or None)
        Fit window [s] from the first sample of each log: (start, stop); stop ``None`` = to the end.
    windows : mapping of str to (float, float or None)
        Per-maneuver windows by maneuver name, overriding ``window``.
    bridge_seconds : float
        Longest gap between samples [s] integrated across with the inputs interpolated (0.2); a longer gap
        splits the maneuver into segments, each with its own initial states (the book's multiple time
        segments), its calibrations shared; a segment of fewer than 20 samples is left out.
    angular_acceleration : {'auto', 'log', 'derivative'}
        Source of ``omega_dot`` for the accelerometer lever arm: the log's ``pdot qdot rdot``
        ('log'; 'auto' where all three are present) or the derivative of the corrected rates.
    derivative_seconds : float
        Savitzky-Golay window of that derivative [s] (0.5: with the cubic fit, the bandwidth of the
        textbook's smoothing and 8th-order differentiator, ``ndiff_pqr``: half gain near 3 Hz).
    g : float
        Gravity [m/s^2] (standard gravity by default).
    max_time_shift : float
        Bound on every time shift [s] (0.5); shifted channels are compared only this far inside the window.
    correlation_limit : float
        |correlation| with a parameter that fails the standard-error test beyond which a parameter is not
        separable either (0.95).
    separable_ratio : float
        Standard error / plausible magnitude beyond which a parameter is not separable (:data:`SEPARABLE_RATIO`).
    plausible : mapping of str to float
        Plausible magnitudes by group overriding :data:`PLAUSIBLE`.
    """

    estimate: tuple[str, ...] = DEFAULT_GROUPS
    per_maneuver: tuple[str, ...] = ()
    values: Mapping[str, float] = field(default_factory=lambda: FrozenMap({}))
    max_iterations: int = 30
    cost_tolerance: float = 1e-6
    step_tolerance: float = 1e-3
    window: tuple[float, float | None] = (0.0, None)
    windows: Mapping[str, tuple[float, float | None]] = field(default_factory=lambda: FrozenMap({}))
    bridge_seconds: float = 0.2
    angular_acceleration: str = "auto"
    derivative_seconds: float = 0.5
    g: float = G0
    max_time_shift: float = 0.5
    correlation_limit: float = 0.95
    separable_ratio: float = SEPARABLE_RATIO
    plausible: Mapping[str, float] = field(default_factory=lambda: FrozenMap({}))

    def __post_init__(self):
        for name in ("estimate", "per_maneuver"):
            value = getattr(self, name)
            if isinstance(value, str) or not all(isinstance(v, str) for v in value):
                raise CompatibilityError(f"{name} = {value!r}: must be a tuple of group or parameter names")
            object.__setattr__(self, name, tuple(value))
            for v in value:
                _check_name(v, f"{name}")
        for v in self.per_maneuver:
            if v not in self.estimate and not any(_selected(v, set(_members(g))) for g in self.estimate
                                                  if g in PARAMETER_GROUPS):
                raise CompatibilityError(f"per_maneuver names '{v}', which estimate does not")
            if v in ("wind", "wind_down"):
                raise CompatibilityError("per_maneuver: the wind is always estimated per maneuver")
        values = dict(self.values)
        for k, v in values.items():
            _check_name(k.rsplit(".", 1)[-1], "values", groups=False)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise CompatibilityError(f"values['{k}'] = {v!r}: must be a finite number")
        object.__setattr__(self, "values", FrozenMap({k: float(v) for k, v in values.items()}))
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int) or self.max_iterations < 1:
            raise CompatibilityError(f"max_iterations = {self.max_iterations!r}: must be an integer >= 1")
        for name in ("cost_tolerance", "step_tolerance", "derivative_seconds", "g", "max_time_shift", "separable_ratio",
                     "bridge_seconds"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):
                raise CompatibilityError(f"{name} = {v!r}: must be a finite number > 0")
        if not 0 < self.correlation_limit < 1:
            raise CompatibilityError(f"correlation_limit = {self.correlation_limit!r}: must be in (0, 1)")
        if self.angular_acceleration not in ("auto", "log", "derivative"):
            raise CompatibilityError(f"angular_acceleration = {self.angular_acceleration!r}: must be 'auto', 'log' or 'derivative'")
        object.__setattr__(self, "window", _check_window(self.window, "window"))
        object.__setattr__(self, "windows", FrozenMap({str(k): _check_window(v, f"windows['{k}']") for k, v in self.windows.items()}))
        plausible = dict(self.plausible)
        for k, v in plausible.items():
            if k not in PLAUSIBLE:
                raise CompatibilityError(f"plausible: unknown group '{k}' (groups: {', '.join(PLAUSIBLE)})")
            if not (isinstance(v, (int, float)) and v > 0):
                raise CompatibilityError(f"plausible['{k}'] = {v!r}: must be a number > 0")
        object.__setattr__(self, "plausible", FrozenMap(plausible))

    def plausible_of(self, group: str) -> float:
        """The plausible magnitude of a parameter of ``group`` (SI)."""
        return float(self.plausible.get(group, PLAUSIBLE[group]))


def _check_window(w, what):
    if not isinstance(w, (tuple, list)) or len(w) != 2:
        raise CompatibilityError(f"{what} = {w!r}: must be (start, stop) in seconds, stop None for the end")
    start, stop = w
    if not isinstance(start, (int, float)) or start < 0 or (stop is not None and (not isinstance(stop, (int, float)) or stop <= start)):
        raise CompatibilityError(f"{what} = {w!r}: need 0 <= start < stop [s]")
    return (float(start), None if stop is None else float(stop))


def _members(group: str) -> tuple[str, ...]:
    return PARAMETER_GROUPS[group]


def _group_of(quantity: str) -> str:
    """The group of a parameter name (``'alpha_r_scale'`` -> ``'vane_scale'``); '' for an initial state."""
    if quantity.endswith("0") and quantity[:-1] in STATE_NAMES:
        return ""
    for g, members in PARAMETER_GROUPS.items():
        if quantity in members:
            return g
    for kind in ("bias", "scale", "time_shift"):
        if quantity.endswith("_" + kind) and is_vane(quantity[: -len(kind) - 1]):
            return f"vane_{kind}"
    raise KeyError(quantity)


def _check_name(name: str, what: str, groups: bool = True) -> None:
    if groups and name in PARAMETER_GROUPS:
        return
    try:
        _group_of(name)
    except KeyError:
        raise CompatibilityError(
            f"{what}: unknown parameter or group '{name}' (groups: {', '.join(PARAMETER_GROUPS)}; parameters such as "
            f"ax_bias, p_scale, V_time_shift, alpha_r_scale, u0)") from None


def parameter_names(config: CompatibilityConfig, vanes: Sequence[str]) -> tuple[str, ...]:
    """The parameters (without maneuver prefix) that ``config`` estimates for logs with ``vanes``."""
    out = []
    for item in config.estimate:
        members = _members(item) if item in PARAMETER_GROUPS else (item,)
        for m in members:
            expanded = [m.replace("<vane>", v) for v in vanes] if "<vane>" in m else [m]
            out.extend(e for e in expanded if e not in out)
    return tuple(out)


# ---------------------------------------------------------------------------
# results


@dataclass(frozen=True)
class Parameter:
    """One parameter of the check.

    Attributes
    ----------
    name : str
        ``'<quantity>'`` for a common parameter, ``'<maneuver>.<quantity>'`` for one per maneuver,
        ``'<maneuver>[k].<state>0'`` for the initial states of the k-th segment of a maneuver split at gaps.
    quantity : str
        The parameter without maneuver (``'ax_bias'``, ``'u0'``).
    maneuver : str or None
        The maneuver of a per-maneuver parameter.
    value : float
        Estimate (SI, ``unit``); a fixed parameter's given value.
    standard_error : float
        Standard error from the sandwich of the module docstring (coloured residuals and the propagated
        input noise); 0 for a fixed one, inf where the data hold no information on it.
    cramer_rao : float
        The white-residual Cramer-Rao bound (smaller than ``standard_error`` where the residuals are coloured).
    separable : bool
        Whether the data separate it (see the module docstring); False for a fixed parameter.
    reason : str
        Why it is not separable ('' when it is).
    correlated : tuple of (str, float)
        The estimated parameters it correlates with beyond ``correlation_limit``, and the coefficients
        (listed whether or not they make it inseparable).
    unit : str
    estimated : bool
        Estimated (True) or held at its given value.
    """

    name: str
    quantity: str
    maneuver: str | None
    value: float
    standard_error: float
    cramer_rao: float
    separable: bool
    reason: str
    correlated: tuple[tuple[str, float], ...]
    unit: str
    estimated: bool

    @property
    def initial_state(self) -> bool:
        """An initial state of a segment (``u0`` ...): a nuisance parameter, never reported as a calibration."""
        return self.quantity.endswith("0") and self.quantity[:-1] in STATE_NAMES

    @property
    def applied(self) -> bool:
        """Whether :meth:`CompatibilityResult.corrected` takes it out of the logs: a sensor error (not an initial
        state or the wind) with a nonzero value, separable where it was estimated."""
        return not _is_state(self.quantity) and self.value != 0.0 and (self.separable or not self.estimated)


@dataclass(frozen=True)
class ManeuverFit:
    """The reconstruction of one segment of a maneuver (the whole fit window where it has no long gap).

    Attributes
    ----------
    name : str
        The maneuver's name, or ``'<maneuver>[k]'`` for its k-th segment where gaps split it.
    maneuver : str
    t : ndarray, shape (n,)  [s]
        Sample times.
    channels : tuple of str
        Output channels (columns of ``measured`` and ``predicted``).
    measured : ndarray, shape (n, n_y)
        The logged outputs (SI; NaN where missing).
    predicted : ndarray, shape (n, n_y)
        The model's outputs as the sensors would read them (calibrated and delayed).
    used : ndarray of bool, shape (n, n_y)
        Samples in the residuals.
    states : ndarray, shape (n, 7)
        ``u v w [m/s], phi theta psi [rad], h [m]`` at ``t`` (psi unwrapped).
    angular_acceleration : str
        Where ``omega_dot`` came from: 'log' or 'derivative'.
    """

    name: str
    maneuver: str
    t: np.ndarray
    channels: tuple[str, ...]
    measured: np.ndarray
    predicted: np.ndarray
    used: np.ndarray
    states: np.ndarray
    angular_acceleration: str

    @property
    def residuals(self) -> np.ndarray:
        """``measured - predicted`` (psi wrapped), NaN where not used, shape (n, n_y)."""
        e = self.measured - self.predicted
        for j, c in enumerate(self.channels):
            if c == "psi":
                e[:, j] = _wrap(e[:, j])
        return np.where(self.used, e, np.nan)


@dataclass(frozen=True)
class CompatibilityResult:
    """What :func:`check_compatibility` found.

    Attributes
    ----------
    parameters : mapping of str to Parameter
        Every parameter, estimated and fixed, by name.
    names : tuple of str
        The estimated parameters, in the order of ``covariance`` and ``correlation``.
    covariance : ndarray, shape (n_p, n_p)
        Parameter covariance (coloured-residual corrected; inf on the diagonal where not identifiable).
    correlation : ndarray, shape (n_p, n_p)
        Correlation coefficients (NaN for a parameter without information).
    channels : tuple of str
        Output channels fitted.
    sigma : mapping of str to float
        Final noise standard deviation per channel (the residual RMS; SI).
    rms : mapping of str to float
        Residual RMS per channel over all maneuvers (SI).
    maneuver_rms : mapping of str to mapping of str to float
        Residual RMS per maneuver and channel.
    fits : tuple of ManeuverFit
        One per segment (one per maneuver without long gaps).
    iterations : int
    cost_history : tuple of float
        Likelihood cost ``1/2 sum_j N_j ln(sigma_j^2)`` at each iteration (lower is better).
    status : FitStatus
    message : str
    notes : tuple of str
        What the check did with the data besides fitting: where each maneuver's ``omega_dot`` came from,
        maneuvers split at gaps, samples left out.
    config : CompatibilityConfig
    """

    parameters: Mapping[str, Parameter]
    names: tuple[str, ...]
    covariance: np.ndarray
    correlation: np.ndarray
    channels: tuple[str, ...]
    sigma: Mapping[str, float]
    rms: Mapping[str, float]
    maneuver_rms: Mapping[str, Mapping[str, float]]
    fits: tuple[ManeuverFit, ...]
    iterations: int
    cost_history: tuple[float, ...]
    status: FitStatus
    message: str
    notes: tuple[str, ...]
    config: CompatibilityConfig

    @property
    def success(self) -> bool:
        """True when the iterations converged."""
        return self.status is FitStatus.CONVERGED

    @property
    def maneuvers(self) -> tuple[str, ...]:
        """Names of the maneuvers fitted."""
        return tuple(dict.fromkeys(f.maneuver for f in self.fits))

    def parameter(self, quantity: str, maneuver: str | None = None) -> Parameter:
        """The parameter ``quantity`` (common, or of ``maneuver`` where it is estimated per maneuver)."""
        if quantity in self.parameters:
            return self.parameters[quantity]
        if maneuver is not None and f"{maneuver}.{quantity}" in self.parameters:
            return self.parameters[f"{maneuver}.{quantity}"]
        where = f" of maneuver '{maneuver}'" if maneuver else ""
        raise KeyError(f"no parameter '{quantity}'{where} (parameters: {', '.join(self.parameters)})")

    def value(self, quantity: str, maneuver: str | None = None) -> float:
        """The value of :meth:`parameter` (SI)."""
        return self.parameter(quantity, maneuver).value

    def corrected(self, maneuver: Maneuver, apply: Sequence[str] | None = None) -> Maneuver:
        """``maneuver`` with the estimated sensor errors removed: the log the filter should see.

        Inputs ``a = (a_m - b) / (1 + s)`` for ``ax ay az p q r``; outputs ``(z - b) / (1 + s)`` for
        ``V`` and the vanes; every channel with a time shift ``tau`` read at ``t + tau`` (linear
        interpolation, NaN past the end of the log; psi unwrapped first).  Only separable estimates are
        applied, and fixed parameters with a nonzero given value; units stay SI.  The metadata gain a
        line ``compatibility`` saying what was applied (and what was not, for want of separability).

        Parameters
        ----------
        maneuver : Maneuver
            A log of the instrumentation that was checked; for calibrations estimated per maneuver, one
            of the maneuvers fitted (matched by name).
        apply : sequence of str, optional
            Apply only these parameters or groups (names without maneuver prefix); default all.

        Raises
        ------
        CompatibilityError
            Per-maneuver calibrations and a maneuver that was not fitted.
        """
        only = None
        if apply is not None:
            only = set()
            for a in apply:
                _check_name(a, "apply")
                only.update(_members(a) if a in PARAMETER_GROUPS else (a,))
        values, applied, skipped = {}, [], []
        for p in self.parameters.values():
            if _is_state(p.quantity):
                continue
            if p.maneuver is not None and p.maneuver != maneuver.name:
                continue
            if only is not None and not _selected(p.quantity, only):
                continue
            if p.estimated and not p.separable:
                skipped.append(p.quantity)
                continue
            if p.value == 0.0:
                continue
            values[p.quantity] = p.value
            applied.append(p)
        per = {p.quantity for p in self.parameters.values() if p.maneuver is not None and not _is_state(p.quantity)}
        if per and maneuver.name not in self.maneuvers:
            raise CompatibilityError(
                f"{maneuver.name}: calibrations {', '.join(sorted(per))} were estimated per maneuver, and this maneuver "
                f"was not among those checked ({', '.join(self.maneuvers)})")
        channels = dict(maneuver.channels)
        t = maneuver.t
        for c in list(channels):
            z = np.array(channels[c], dtype=float)
            b, s = values.get(f"{c}_bias", 0.0), values.get(f"{c}_scale", 0.0)
            if b or s:
                z = (z - b) / (1.0 + s)
            tau = values.get(f"{c}_time_shift", 0.0)
            if c in ("ax", "ay", "az"):
                tau = values.get("accelerometer_time_shift", 0.0)
            elif c in _ANGULAR_ACCELERATIONS:
                tau = values.get("angular_accelerometer_time_shift", 0.0)
            if tau:
                z = _shift(t, z, tau, wrap=c in ("phi", "psi"))
            channels[c] = z
        def fmt(p):
            return f"{p.quantity}={p.value:.6g} {p.unit}".rstrip() + ("" if p.estimated else " (given)")
        line = "ebm.compatibility applied " + (", ".join(fmt(p) for p in applied) if applied else "nothing")
        if skipped:
            line += "; not separable, not applied: " + ", ".join(skipped)
        meta = dict(maneuver.metadata)
        meta["compatibility"] = f"{meta['compatibility']}; {line}" if "compatibility" in meta else line
        return dataclasses.replace(maneuver, channels=channels, metadata=meta)

    def summary(self) -> str:
        """A plain-text table of the estimates and the residuals."""
        segments = f" ({len(self.fits)} segments)" if len(self.fits) != len(self.maneuvers) else ""
        head = (f"data compatibility check: {len(self.maneuvers)} maneuvers{segments}, {self.status.value} after "
                f"{self.iterations} iterations ({self.message})")
        lines = [head, *self.notes,
                 f"{'parameter':<36} {'value':>13} {'std error':>11} {'unit':<7} separable"]
        for p in self.parameters.values():
            if not p.estimated:
                continue
            note = ("yes" if p.separable else "no: " + p.reason)
            if p.separable and p.correlated:
                note += " (correlation " + ", ".join(f"{v:+.3f} with {n}" for n, v in p.correlated) + ")"
            lines.append(f"{p.name:<36} {p.value:>13.6g} {p.standard_error:>11.3g} {p.unit:<7} {note}")
        lines.append("residual RMS: " + ", ".join(f"{c} {v:.4g}" for c, v in self.rms.items()))
        return "\n".join(lines)


def _is_state(q: str) -> bool:
    """True for an initial state (``u0`` ...) or the wind: per-maneuver quantities that are not sensor errors."""
    return q == "wind_down" or (q.endswith("0") and q[:-1] in STATE_NAMES)


def _selected(quantity: str, only: set) -> bool:
    """Whether ``quantity`` is one of ``only`` (names, or group members with ``<vane>`` for any vane)."""
    if quantity in only:
        return True
    for m in only:
        if "<vane>" in m:
            suffix = m.replace("<vane>", "")
            if quantity.endswith(suffix) and is_vane(quantity[: -len(suffix)]):
                return True
    return False


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def _shift(t, z, tau, wrap=False):
    """``z`` read at ``t + tau`` (linear interpolation over the finite samples; NaN outside the log)."""
    ok = np.isfinite(z)
    if ok.sum() < 2:
        return z
    zz = np.unwrap(z[ok]) if wrap else z[ok]
    out = np.interp(t + tau, t[ok], zz, left=np.nan, right=np.nan)
    return _wrap(out) if wrap else out


# ---------------------------------------------------------------------------
# the problem: data of every maneuver, parameter layout


@dataclass
class _Layout:
    """Every parameter (estimated or fixed) of one check."""

    names: list  # full names
    quantities: list
    maneuver: list  # the segment (initial states) or maneuver (per-maneuver calibrations, wind) name, or None
    dynamic: np.ndarray  # bool: changes the integration (inputs, initial states, wind)
    free: np.ndarray  # bool
    lower: np.ndarray
    upper: np.ndarray
    plausible: np.ndarray  # NaN for initial states
    units: list
    index: np.ndarray  # (B, n_quantities) -> parameter index for each maneuver
    quantity_column: dict  # quantity -> column of index


class _Problem:
    """The stacked, padded data of all maneuvers and the batched model."""

    def __init__(self, maneuvers: Sequence[Maneuver], aircraft: Aircraft, config: CompatibilityConfig):
        self.config = config
        self.aircraft = aircraft
        names = [m.name for m in maneuvers]
        if len(set(names)) != len(names):
            raise CompatibilityError(f"maneuver names repeat ({', '.join(names)}): each needs its own initial states")
        s = aircraft.sensors
        declared = {v.name: v for v in s.vanes}
        vanes = []
        for m in maneuvers:
            for c in m.vanes:
                if c not in declared:
                    raise CompatibilityError(
                        f"{m.name}: channel '{c}' is a vane the aircraft file '{aircraft.name}' does not declare "
                        f"(declared vanes: {', '.join(declared)}); its position is needed")
                if c not in vanes:
                    vanes.append(c)
        vanes = [v.name for v in s.vanes if v.name in vanes]
        self.vanes = vanes
        channels = ["V"] + vanes + [c for c in _ATTITUDE if any(c in m for m in maneuvers)] + ["h"]
        self.channels = tuple(channels)
        sigma0 = {"V": s.airspeed_sigma, "h": s.altimeter_sigma, "phi": s.attitude_sigma,
                  "theta": s.attitude_sigma, "psi": s.attitude_sigma}
        sigma0.update({v: declared[v].sigma for v in vanes})
        sigma0.update({k: v for k, v in aircraft.filter.get("measurement_sigma", {}).items() if k in sigma0})
        self.sigma0 = np.array([sigma0[c] for c in channels])
        self.r_acc = np.asarray(s.accelerometer_position, dtype=float)
        self.r_V = np.asarray(s.airspeed_position, dtype=float)
        self.r_vane = {v: np.asarray(declared[v].position, dtype=float) for v in vanes}
        self.kind = {v: declared[v].kind for v in vanes}
        self.maneuver_names = names
        self.notes = []
        self._prepare(maneuvers)
        self._stack()
        self.B = len(self.per)
        self.names = [p["name"] for p in self.per]  # segment names
        self.segment_of = np.array([p["maneuver_index"] for p in self.per])
        self.layout = self._build_layout()

    # -- data ------------------------------------------------------------
    def _prepare(self, maneuvers):
        cfg = self.config
        per = []
        for mi, m in enumerate(maneuvers):
            for c in INPUT_CHANNELS + REQUIRED_OUTPUTS:
                if c not in m.channels:
                    raise CompatibilityError(
                        f"{m.name}: no channel '{c}' (the compatibility check needs the accelerometers ax ay az, the rate "
                        f"gyros p q r, V, the attitude reference phi theta, h and at least one alpha vane)")
            if not any(c.startswith("alpha_") for c in m.vanes):
                raise CompatibilityError(f"{m.name}: no alpha vane (alpha_<id>); the check needs at least one")
            start, stop = cfg.windows.get(m.name, cfg.window)
            t_all = m.t
            t0 = t_all[0]
            sel = (t_all >= t0 + start - 1e-9) & ((t_all <= t0 + stop + 1e-9) if stop is not None else True)
            idx = np.flatnonzero(sel)
            if idx.size < 20:
                raise CompatibilityError(f"{m.name}: the fit window ({start}, {stop}) s holds {idx.size} samples; need 20 or more")
            t = t_all[idx]
            src = cfg.angular_acceleration
            has_log = all(c in m.channels for c in _ANGULAR_ACCELERATIONS)
            if src == "log" and not has_log:
                raise CompatibilityError(f"{m.name}: angular_acceleration='log' and the log has no "
                                         f"{' '.join(c for c in _ANGULAR_ACCELERATIONS if c not in m.channels)}")
            source = "log" if (src == "log" or (src == "auto" and has_log)) else "derivative"
            self.notes.append(f"{m.name}: omega_dot of the accelerometer lever arm from " + (
                "the log's pdot qdot rdot" if source == "log" else
                f"the derivative of the corrected rates (cubic Savitzky-Golay over {cfg.derivative_seconds:g} s)"))
            needed = INPUT_CHANNELS + (_ANGULAR_ACCELERATIONS if source == "log" else ())
            for c in needed:
                bad = ~np.isfinite(m[c][idx])
                if bad.any():
                    k = int(np.flatnonzero(bad)[0])
                    raise CompatibilityError(
                        f"{m.name}: input channel '{c}' has {int(bad.sum())} NaN samples in the fit window (first at "
                        f"t = {t[k]:.3f} s); the kinematics cannot be integrated through them: fill the gap or "
                        f"choose a window without it")
            theta = m["theta"][idx]
            if np.nanmax(np.abs(theta)) > math.radians(MAX_PITCH_DEG):
                k = int(np.nanargmax(np.abs(theta)))
                raise CompatibilityError(
                    f"{m.name}: pitch reaches {math.degrees(theta[k]):.1f} deg at t = {t[k]:.2f} s; the Euler-angle "
                    f"kinematics are singular at +-90 deg (limit {MAX_PITCH_DEG:g} deg): choose a window that avoids it")
            dt = float(np.median(np.diff(t)))
            cuts = np.flatnonzero(np.diff(t) > cfg.bridge_seconds + 1e-9) + 1
            pieces = np.split(np.arange(idx.size), cuts)
            for piece in pieces:
                if piece.size < 20:
                    self.notes.append(f"{m.name}: the {piece.size} samples from t = {t[piece[0]]:.2f} s to "
                                      f"{t[piece[-1]]:.2f} s between gaps are left out (fewer than 20)")
            pieces = [piece for piece in pieces if piece.size >= 20]
            if len(pieces) > 1:
                self.notes.append(f"{m.name}: split at {len(pieces) - 1} gap(s) longer than bridge_seconds into "
                                  f"{len(pieces)} segments, each with its own initial states")
            for k, piece in enumerate(pieces):
                name = m.name if len(pieces) == 1 else f"{m.name}[{k + 1}]"
                per.append(self._segment(m, mi, name, idx[piece], source, dt))
        self.per = per

    def _segment(self, m, mi, name, idx, source, dt):
        """The data of one segment (samples ``idx`` of maneuver ``m``) without a gap beyond ``bridge_seconds``."""
        cfg = self.config
        ny = len(self.channels)
        t = m.t[idx]
        acc = np.stack([m[c][idx] for c in ("ax", "ay", "az")], -1)
        rates = np.stack([m[c][idx] for c in ("p", "q", "r")], -1)
        if source == "log":
            angacc = np.stack([m[c][idx] for c in _ANGULAR_ACCELERATIONS], -1)
        else:
            n_win = max(5, round(cfg.derivative_seconds / dt) | 1)
            n_win = min(n_win, t.size if t.size % 2 else t.size - 1)
            angacc = signal.savgol_filter(rates, n_win, 3, deriv=1, delta=dt, axis=0, mode="interp")
        # integration nodes: the samples, and fill points across the gaps it bridges
        nodes = [t[0]]
        for a, b in itertools.pairwise(t):
            if b - a > 1.5 * dt:
                k = math.ceil((b - a) / dt - 1e-9)
                nodes.extend(a + (b - a) * np.arange(1, k) / k)
            nodes.append(b)
        nodes = np.asarray(nodes)
        node_of_sample = np.searchsorted(nodes, t)
        z = np.full((t.size, ny), np.nan)
        for j, c in enumerate(self.channels):
            if c in m.channels:
                z[:, j] = m[c][idx]
        return {"t": t, "nodes": nodes, "node_of_sample": node_of_sample, "acc": acc, "rates": rates, "angacc": angacc,
                "source": source, "z": z, "dt": dt, "maneuver": m, "idx": idx, "name": name, "maneuver_index": mi}

    def _stack(self):
        """Pad the segments to common lengths and stack them (the batch axis)."""
        per = self.per
        ny = len(self.channels)
        B = len(per)
        N = max(p["nodes"].size for p in per)
        S = max(p["t"].size for p in per)
        self.N, self.S = N, S
        H = 2 * N - 1
        self.t_nodes = np.zeros((B, N))
        self.h = np.zeros((B, N - 1))
        self.t_half = np.zeros((B, H))
        self.t_samples = np.zeros((B, S))
        self.node_of_sample = np.zeros((B, S), dtype=int)
        self.z = np.zeros((B, S, ny))
        self.present = np.zeros((B, S, ny), dtype=bool)
        self.acc_half = np.zeros((B, H, 3))
        self.rates_half = np.zeros((B, H, 3))
        self.angacc_half = np.zeros((B, H, 3))
        self.derived = np.array([p["source"] == "derivative" for p in per])
        for b, p in enumerate(per):
            n = p["nodes"].size
            tn = np.concatenate([p["nodes"], np.full(N - n, p["nodes"][-1])])
            self.t_nodes[b] = tn
            self.h[b] = np.diff(tn)
            th = np.empty(H)
            th[0::2] = tn
            th[1::2] = 0.5 * (tn[:-1] + tn[1:])
            self.t_half[b] = th
            ns = p["t"].size
            self.t_samples[b, :ns] = p["t"]
            self.t_samples[b, ns:] = p["t"][-1]
            self.node_of_sample[b, :ns] = p["node_of_sample"]
            self.node_of_sample[b, ns:] = n - 1
            zz = p["z"]
            ok = np.isfinite(zz)
            self.present[b, :ns] = ok
            self.z[b, :ns] = np.where(ok, zz, 0.0)
            for name, arr in (("acc", self.acc_half), ("rates", self.rates_half), ("angacc", self.angacc_half)):
                src = p[name]
                arr[b] = np.stack([np.interp(th, p["t"], src[:, k]) for k in range(3)], -1)
        self.n_samples = np.array([p["t"].size for p in per])

    # -- parameters ------------------------------------------------------
    def _build_layout(self) -> _Layout:
        cfg = self.config
        estimated = set(parameter_names(cfg, self.vanes))
        per_groups = set()
        for item in cfg.per_maneuver:
            per_groups.update(m.replace("<vane>", v) for m in (_members(item) if item in PARAMETER_GROUPS else (item,))
                              for v in (self.vanes if "<vane>" in m else [""]))
        quantities = [f"{c}_{k}" for k in ("bias", "scale") for c in INPUT_CHANNELS]
        quantities += ["accelerometer_time_shift", "angular_accelerometer_time_shift", "V_bias", "V_scale"]
        quantities += [f"{v}_{k}" for v in self.vanes for k in ("bias", "scale")]
        quantities += [f"{c}_time_shift" for c in self.channels]
        unknown = [q for q in estimated if q not in quantities and q != "wind_down"]
        if unknown:
            raise CompatibilityError(f"estimate names {', '.join(sorted(unknown))}, which the logs do not have "
                                     f"(vanes: {', '.join(self.vanes)}; outputs: {', '.join(self.channels)})")
        unknown = [q for q in cfg.values if q.split(".")[-1] not in quantities and not _is_state(q.split(".")[-1])]
        if unknown:
            raise CompatibilityError(f"values names {', '.join(sorted(unknown))}, which these logs do not have")
        if "angular_accelerometer_time_shift" in estimated and not any(p["source"] == "log" for p in self.per):
            raise CompatibilityError("angular_accelerometer_time_shift: no log's angular accelerations are used "
                                     "(angular_acceleration is 'derivative' or the logs lack pdot qdot rdot)")
        names, qs, man, dyn, free, lo, hi, pl, units = [], [], [], [], [], [], [], [], []
        B = self.B
        col = {}
        index_rows = {}

        def add(q, owner, is_free, dynamic, lower, upper, plausible, unit):
            names.append(q if owner is None else f"{owner}.{q}")
            qs.append(q)
            man.append(owner)
            free.append(is_free)
            dyn.append(dynamic)
            lo.append(lower)
            hi.append(upper)
            pl.append(plausible)
            units.append(unit)
            return len(names) - 1

        for q in quantities + ["wind_down"] + [f"{s}0" for s in STATE_NAMES]:
            col[q] = len(col)
            group = _group_of(q)
            is_free = q in estimated
            if _is_state(q) and q != "wind_down":
                is_free = not (q == "psi0" and "psi" not in self.channels)
            dynamic = (q.rsplit("_", 1)[0] in INPUT_CHANNELS or _is_state(q)
                       or q in ("accelerometer_time_shift", "angular_accelerometer_time_shift"))
            if q.endswith("_time_shift"):
                lower, upper, unit = -cfg.max_time_shift, cfg.max_time_shift, "s"
            elif q.endswith("_scale"):
                lower, upper, unit = -0.5, 0.5, "-"
            else:
                lower, upper = -np.inf, np.inf
                unit = _unit_of(q)
            plausible = cfg.plausible_of(group) if group else np.nan
            if _is_state(q) and q != "wind_down":  # per segment
                index_rows[q] = [add(q, self.names[b], is_free, dynamic, lower, upper, plausible, unit) for b in range(B)]
            elif q in per_groups or q == "wind_down":  # per maneuver, shared by its segments
                own = [add(q, n, is_free, dynamic, lower, upper, plausible, unit) for n in self.maneuver_names]
                index_rows[q] = [own[self.segment_of[b]] for b in range(B)]
            else:
                index_rows[q] = [add(q, None, is_free, dynamic, lower, upper, plausible, unit)] * B
        index = np.array([[index_rows[q][b] for q in col] for b in range(B)], dtype=int)
        return _Layout(names, qs, man, np.array(dyn), np.array(free), np.array(lo), np.array(hi), np.array(pl),
                       units, index, col)

    def start_values(self) -> np.ndarray:
        """Starting parameter vector: given values, zero calibrations, initial states from the first samples."""
        L = self.layout
        cfg = self.config
        theta = np.zeros(len(L.names))
        for i, q in enumerate(L.quantities):
            full = L.names[i]
            if full in cfg.values:
                theta[i] = cfg.values[full]
            elif q in cfg.values:
                theta[i] = cfg.values[q]
        for b, p in enumerate(self.per):
            cal = {q: theta[L.index[b, L.quantity_column[q]]] for q in L.quantity_column}
            z = p["z"]
            first = {}
            for j, c in enumerate(self.channels):
                ok = np.flatnonzero(np.isfinite(z[:, j]))
                first[c] = z[ok[0], j] if ok.size else np.nan
            V = (first["V"] - cal["V_bias"]) / (1.0 + cal["V_scale"])
            alphas = [(first[v] - cal[f"{v}_bias"]) / (1 + cal[f"{v}_scale"]) for v in self.vanes
                      if self.kind[v] == "alpha" and np.isfinite(first[v])]
            betas = [(first[v] - cal[f"{v}_bias"]) / (1 + cal[f"{v}_scale"]) for v in self.vanes
                     if self.kind[v] == "beta" and np.isfinite(first[v])]
            al = float(np.mean(alphas)) if alphas else 0.0
            be = float(np.mean(betas)) if betas else 0.0
            ta, tb = math.tan(al), math.tan(be)
            u = V / math.sqrt(1.0 + ta * ta + tb * tb)
            omega = (p["rates"][0] - [cal[f"{c}_bias"] for c in "pqr"]) / (1.0 + np.array([cal[f"{c}_scale"] for c in "pqr"]))
            vel = np.array([u, u * tb, u * ta]) - np.cross(omega, self.r_V)
            x0 = {"u": vel[0], "v": vel[1], "w": vel[2], "phi": first["phi"], "theta": first["theta"],
                  "psi": first.get("psi", 0.0) if np.isfinite(first.get("psi", np.nan)) else 0.0, "h": first["h"]}
            for s in STATE_NAMES:
                i = L.index[b, L.quantity_column[f"{s}0"]]
                name = L.names[i]
                theta[i] = cfg.values.get(name, cfg.values.get(f"{s}0", x0[s]))
        return theta

    def quantity(self, thetas, m_runs, q):
        """Values of quantity ``q`` for runs with parameter vectors ``thetas`` (R, n) on maneuvers ``m_runs``."""
        L = self.layout
        return thetas[np.arange(len(m_runs)), L.index[m_runs, L.quantity_column[q]]]

    # -- model -----------------------------------------------------------
    def integrate(self, thetas: np.ndarray, m_runs: np.ndarray):
        """States (R, N, 7), corrected rates (R, N, 3) and specific force at the c.g. (R, N, 3) at the nodes of the runs."""
        g = self.config.g
        Q = lambda q: self.quantity(thetas, m_runs, q)
        b_a = np.stack([Q(f"{c}_bias") for c in ("ax", "ay", "az")], -1)[:, None, :]
        s_a = np.stack([Q(f"{c}_scale") for c in ("ax", "ay", "az")], -1)[:, None, :]
        b_w = np.stack([Q(f"{c}_bias") for c in "pqr"], -1)[:, None, :]
        s_w = np.stack([Q(f"{c}_scale") for c in "pqr"], -1)[:, None, :]
        tau_a = Q("accelerometer_time_shift")
        tau_w = Q("angular_accelerometer_time_shift")
        acc = self._shifted_input("acc", m_runs, tau_a)
        angacc = self._shifted_input("angacc", m_runs, np.where(self.derived[m_runs], 0.0, tau_w))
        rates = self.rates_half[m_runs]
        acc = (acc - b_a) / (1.0 + s_a)  # input model a_m = (1 + s) a + b
        rates = (rates - b_w) / (1.0 + s_w)
        angacc = np.where(self.derived[m_runs][:, None, None], angacc / (1.0 + s_w), angacc)
        r = self.r_acc
        a_cg = acc - (np.cross(angacc, r) + np.cross(rates, np.cross(rates, r)))  # Eq. (10.8)
        wd = Q("wind_down")
        x0 = np.stack([Q(f"{s}0") for s in STATE_NAMES], -1)  # (R, 7)
        X = _rk4_compiled(x0, np.ascontiguousarray(a_cg), np.ascontiguousarray(rates), self.h[m_runs], g, wd)
        return X, rates[:, 0::2, :], a_cg[:, 0::2, :]

    def _shifted_input(self, which, m_runs, tau):
        base = getattr(self, f"{which}_half")
        out = base[m_runs]
        if not np.any(tau):
            return out
        out = out.copy()
        for i, (b, ti) in enumerate(zip(m_runs, tau)):
            if ti == 0.0:
                continue
            p = self.per[b]
            src = p[which]
            th = self.t_half[b] + ti
            out[i] = np.stack([np.interp(th, p["t"], src[:, k]) for k in range(3)], -1)
        return out

    def node_outputs(self, X, omega, thetas, m_runs):
        """Model outputs at the nodes (R, N, ny), calibrated, not delayed (Eqs. 10.12-10.13)."""
        Q = lambda q: self.quantity(thetas, m_runs, q)
        Y = np.empty(X.shape[:2] + (len(self.channels),))
        vel = X[..., 0:3]
        for j, c in enumerate(self.channels):
            if c == "V":
                v1 = vel + np.cross(omega, self.r_V)  # Eq. (10.13) at the probe
                Y[..., j] = (1.0 + Q("V_scale"))[:, None] * np.linalg.norm(v1, axis=-1) + Q("V_bias")[:, None]
            elif c in self.r_vane:
                v1 = vel + np.cross(omega, self.r_vane[c])
                num = v1[..., 2] if self.kind[c] == "alpha" else v1[..., 1]
                Y[..., j] = (1.0 + Q(f"{c}_scale"))[:, None] * np.arctan2(num, v1[..., 0]) + Q(f"{c}_bias")[:, None]
            else:
                Y[..., j] = X[..., STATE_NAMES.index(c)]
        return Y

    def outputs(self, X, omega, thetas, m_runs):
        """Model outputs at the sample times (R, S, ny), calibrated and delayed."""
        Q = lambda q: self.quantity(thetas, m_runs, q)
        Y = self.node_outputs(X, omega, thetas, m_runs)
        nodes = self.node_of_sample[m_runs]  # (R, S)
        out = np.take_along_axis(Y, nodes[..., None], axis=1)
        for j, c in enumerate(self.channels):
            tau = Q(f"{c}_time_shift")
            if not np.any(tau):
                continue
            for i in np.flatnonzero(tau):
                b = m_runs[i]
                out[i, :, j] = np.interp(self.t_samples[b] - tau[i], self.t_nodes[b], Y[i, :, j])
        return out

    def residuals(self, Y, m_runs):
        """``z - y`` (R, S, ny), psi wrapped, zero where not used."""
        E = self.z[m_runs] - Y
        for j, c in enumerate(self.channels):
            if c == "psi":
                E[..., j] = _wrap(E[..., j])
        return np.where(self.used[m_runs], E, 0.0)

    def input_noise_information(self, b, theta, X, omega, acc_cg, G):
        """The propagated input noise term ``(S^T W J_u) Q_u (S^T W J_u)^T`` of maneuver ``b`` (n_p, n_p).

        ``X`` (N, 7), ``omega`` (N, 3) and ``acc_cg`` (N, 3) the run at the nodes; ``G`` (S, n_y, n_p) the
        weighted sensitivities ``R^-1 dy/dtheta`` at the samples (zero where not used).  The inputs' white
        noise (``Q_u``, from the recording: :func:`ebm.noise.white_noise_sigma` of each input channel in the
        window) enters the states through the linearised RK4 step (the trapezoid weights ``h/2`` of each
        sample on the steps either side) and the outputs through ``omega x r``; the sums over the samples
        run backwards as adjoints ``Lambda_k = H_k^T G_k + Phi_k^T Lambda_{k+1}``.
        """
        from .noise import white_noise_sigma

        p = self.per[b]
        n = p["nodes"].size
        th1 = theta[None, :]
        mb = np.array([b])
        val = lambda q: float(self.quantity(th1, mb, q)[0])
        inv_sa = 1.0 / (1.0 + np.array([val(f"{c}_scale") for c in ("ax", "ay", "az")]))
        inv_sw = 1.0 / (1.0 + np.array([val(f"{c}_scale") for c in "pqr"]))
        log_angacc = p["source"] == "log"
        names = list(INPUT_CHANNELS) + (list(_ANGULAR_ACCELERATIONS) if log_angacc else [])
        m = p["maneuver"]
        q_in = np.array([white_noise_sigma(m[c][p["idx"]]) for c in names])
        q_in = np.nan_to_num(q_in, nan=0.0) ** 2
        g, wd = self.config.g, val("wind_down")
        x, w, a = X[:n].T, omega[:n].T, acc_cg[:n].T
        eps_x = np.array([1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6, 1e-3])
        A = np.empty((n, 7, 7))
        for j in range(7):
            dx = np.zeros((7, 1))
            dx[j] = eps_x[j]
            A[:, :, j] = ((_f(x + dx, a, w, g, wd) - _f(x - dx, a, w, g, wd)) / (2 * eps_x[j])).T
        Bf = np.empty((n, 7, 6))
        for j in range(6):
            e = 1e-4 if j < 3 else 1e-6
            da = np.zeros((3, 1))
            da[j % 3] = e
            if j < 3:
                Bf[:, :, j] = ((_f(x, a + da, w, g, wd) - _f(x, a - da, w, g, wd)) / (2 * e)).T
            else:
                Bf[:, :, j] = ((_f(x, a, w + da, g, wd) - _f(x, a, w - da, g, wd)) / (2 * e)).T
        # from the measured inputs: a_cg = (a_m - b)/(1 + s) - omega_dot x r - omega x (omega x r)
        r = self.r_acc
        om = omega[:n]
        lever = -((om @ r)[:, None, None] * np.eye(3) + om[:, :, None] * r[None, None, :]
                  - 2.0 * r[None, :, None] * om[:, None, :])  # d a_cg / d omega
        n_in = len(names)
        Jin = np.zeros((n, 6, n_in))
        Jin[:, 0:3, 0:3] = np.diag(inv_sa)
        Jin[:, 0:3, 3:6] = lever * inv_sw[None, None, :]
        Jin[:, 3:6, 3:6] = np.diag(inv_sw)
        if log_angacc:
            rx, ry, rz = r
            Jin[:, 0:3, 6:9] = np.array([[0.0, -rz, ry], [rz, 0.0, -rx], [-ry, rx, 0.0]])  # r x omega_dot
        Bm = Bf @ Jin  # (n, 7, n_in)
        hs = self.h[b, : n - 1]
        Ab = 0.5 * (A[:-1] + A[1:]) * hs[:, None, None]
        Ab2 = Ab @ Ab
        Phi = np.eye(7) + Ab + Ab2 / 2.0 + Ab2 @ Ab / 6.0
        ny = len(self.channels)
        H = np.empty((n, ny, 7))
        for j in range(7):
            dx = np.zeros(7)
            dx[j] = eps_x[j]
            H[:, :, j] = (self.node_outputs((X[:n] + dx)[None], om[None], th1, mb)[0]
                          - self.node_outputs((X[:n] - dx)[None], om[None], th1, mb)[0]) / (2 * eps_x[j])
        D = np.empty((n, ny, 3))
        for j in range(3):
            dw = np.zeros(3)
            dw[j] = 1e-6
            D[:, :, j] = (self.node_outputs(X[:n][None], (om + dw)[None], th1, mb)[0]
                          - self.node_outputs(X[:n][None], (om - dw)[None], th1, mb)[0]) / 2e-6 * inv_sw[j]
        n_p = G.shape[-1]
        ns = p["t"].size
        Gn = np.zeros((n, ny, n_p))
        Gn[p["node_of_sample"]] = G[:ns]
        sample = np.zeros(n, dtype=bool)
        sample[p["node_of_sample"]] = True
        Om = np.zeros((n_p, n_p))
        lam_next = np.zeros((7, n_p))
        for k in range(n - 1, -1, -1):
            lam = H[k].T @ Gn[k] + (Phi[k].T @ lam_next if k < n - 1 else 0.0)
            if sample[k]:
                T = np.zeros((n_in, n_p))
                if k > 0:
                    T += (0.5 * hs[k - 1]) * (Bm[k].T @ lam)
                if k < n - 1:
                    T += (0.5 * hs[k]) * (Bm[k].T @ lam_next)
                T[3:6] += D[k].T @ Gn[k]
                Om += T.T @ (q_in[:, None] * T)
            lam_next = lam
        return Om

    def set_used(self, theta0):
        """Samples in the residuals: present, and inside the margin for channels with a time shift (one estimated,
        or fixed at a nonzero value in ``theta0``)."""
        L = self.layout
        used = self.present.copy()
        margin = self.config.max_time_shift
        for j, c in enumerate(self.channels):
            col = L.quantity_column[f"{c}_time_shift"]
            for b in range(self.B):
                i = L.index[b, col]
                if L.free[i] or theta0[i] != 0.0:
                    t = self.t_samples[b]
                    ns = self.n_samples[b]
                    inside = (t >= t[0] + margin - 1e-9) & (t <= t[ns - 1] - margin + 1e-9)
                    used[b, :, j] &= inside
        for b in range(self.B):
            used[b, self.n_samples[b]:] = False
        self.used = used

    def run(self, thetas, m_runs):
        """States, rates, specific force at the c.g. (at the nodes) and residuals (at the samples) of the runs."""
        X, omega, acc = self.integrate(thetas, m_runs)
        Y = self.outputs(X, omega, thetas, m_runs)
        return X, omega, acc, self.residuals(Y, m_runs)


def _unit_of(q: str) -> str:
    if q.endswith("_scale"):
        return "-"
    if q.endswith("_time_shift"):
        return "s"
    if q == "wind_down":
        return "m/s"
    if q.endswith("0") and q[:-1] in STATE_NAMES:
        return _STATE_UNITS[STATE_NAMES.index(q[:-1])]
    c = q[: -len("_bias")]
    if c in ("ax", "ay", "az"):
        return "m/s^2"
    if c in ("p", "q", "r"):
        return "rad/s"
    if c == "V":
        return "m/s"
    return "rad"


def _f(x, a, w, g, wd):
    """Eq. (10.11): state derivative (7, R) of states ``x`` (7, R), specific force at the c.g. ``a`` (3, R) and rates ``w``."""
    u, v, ww, phi, th = x[0], x[1], x[2], x[3], x[4]
    p, q, r = w[0], w[1], w[2]
    sf, cf = np.sin(phi), np.cos(phi)
    st, ct = np.sin(th), np.cos(th)
    out = np.empty_like(x)
    out[0] = a[0] - g * st + r * v - q * ww
    out[1] = a[1] + g * sf * ct + p * ww - r * u
    out[2] = a[2] + g * cf * ct + q * u - p * v
    t1 = q * sf + r * cf
    out[3] = p + t1 * st / ct
    out[4] = q * cf - r * sf
    out[5] = t1 / ct
    out[6] = u * st - (v * sf + ww * cf) * ct - wd
    return out


def _rk4_reference(x0, a, w, h, g, wd):
    """RK4 of Eq. (10.11) for R runs at once (the readable reference of :func:`_rk4_compiled`).

    ``x0`` (R, 7) initial states; ``a``, ``w`` (R, 2N - 1, 3) specific force at the centre of mass and rates at
    the nodes (even indices) and the midpoints (odd); ``h`` (R, N - 1) steps [s] (0 past a run's end);
    ``wd`` (R,) down wind [m/s].  Returns the states at the nodes, (R, N, 7).
    """
    x = np.ascontiguousarray(x0.T)
    A = np.ascontiguousarray(a.transpose(1, 2, 0))  # (H, 3, R)
    W = np.ascontiguousarray(w.transpose(1, 2, 0))
    hT = h.T
    N = h.shape[1] + 1
    X = np.empty((N, 7, x.shape[1]))
    X[0] = x
    for k in range(N - 1):
        hk = hT[k]
        a0, a1, a2 = A[2 * k], A[2 * k + 1], A[2 * k + 2]
        w0, w1, w2 = W[2 * k], W[2 * k + 1], W[2 * k + 2]
        k1 = _f(x, a0, w0, g, wd)
        k2 = _f(x + (0.5 * hk) * k1, a1, w1, g, wd)
        k3 = _f(x + (0.5 * hk) * k2, a1, w1, g, wd)
        k4 = _f(x + hk * k3, a2, w2, g, wd)
        x = x + (hk / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        X[k + 1] = x
    return X.transpose(2, 0, 1)


def _f_scalar(x, a0, a1, a2, p, q, r, g, wd, out):
    """Eq. (10.11) for one run: ``x`` (7,), the specific force at the c.g. and the rates; writes ``out`` (7,)."""
    u, v, ww, phi, th = x[0], x[1], x[2], x[3], x[4]
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(th), math.cos(th)
    out[0] = a0 - g * st + r * v - q * ww
    out[1] = a1 + g * sf * ct + p * ww - r * u
    out[2] = a2 + g * cf * ct + q * u - p * v
    t1 = q * sf + r * cf
    out[3] = p + t1 * st / ct
    out[4] = q * cf - r * sf
    out[5] = t1 / ct
    out[6] = u * st - (v * sf + ww * cf) * ct - wd


def _rk4_kernel(x0, a, w, h, g, wd):
    """:func:`_rk4_reference`, one run at a time in scalar loops (compiled by numba)."""
    R, n_steps = h.shape
    X = np.empty((R, n_steps + 1, 7))
    x = np.empty(7)
    xs = np.empty(7)
    k1 = np.empty(7)
    k2 = np.empty(7)
    k3 = np.empty(7)
    k4 = np.empty(7)
    for i in range(R):
        for j in range(7):
            x[j] = x0[i, j]
            X[i, 0, j] = x[j]
        for k in range(n_steps):
            hk = h[i, k]
            if hk == 0.0:
                for j in range(7):
                    X[i, k + 1, j] = x[j]
                continue
            n0, n1, n2 = 2 * k, 2 * k + 1, 2 * k + 2
            _f_c(x, a[i, n0, 0], a[i, n0, 1], a[i, n0, 2], w[i, n0, 0], w[i, n0, 1], w[i, n0, 2], g, wd[i], k1)
            for j in range(7):
                xs[j] = x[j] + 0.5 * hk * k1[j]
            _f_c(xs, a[i, n1, 0], a[i, n1, 1], a[i, n1, 2], w[i, n1, 0], w[i, n1, 1], w[i, n1, 2], g, wd[i], k2)
            for j in range(7):
                xs[j] = x[j] + 0.5 * hk * k2[j]
            _f_c(xs, a[i, n1, 0], a[i, n1, 1], a[i, n1, 2], w[i, n1, 0], w[i, n1, 1], w[i, n1, 2], g, wd[i], k3)
            for j in range(7):
                xs[j] = x[j] + hk * k3[j]
            _f_c(xs, a[i, n2, 0], a[i, n2, 1], a[i, n2, 2], w[i, n2, 0], w[i, n2, 1], w[i, n2, 2], g, wd[i], k4)
            for j in range(7):
                x[j] = x[j] + (hk / 6.0) * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])
                X[i, k + 1, j] = x[j]
    return X


try:  # numba is a dependency; without it the reference runs
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is missing
    HAVE_NUMBA = False


def _jit(fn):
    """``numba.njit`` cached on disk; without the cache where numba finds no writable place for it."""
    try:
        return njit(cache=True)(fn)
    except RuntimeError:  # numba: "cannot cache function ...: no locator available"
        return njit(cache=False)(fn)


if HAVE_NUMBA:
    _f_c = _jit(_f_scalar)
    _rk4_compiled = _jit(_rk4_kernel)
else:  # pragma: no cover
    _f_c = _f_scalar
    _rk4_compiled = _rk4_reference


# ---------------------------------------------------------------------------
# estimation


def _coloured_middle(E: np.ndarray, G: np.ndarray) -> np.ndarray:
    """``sum_i sum_j G_i^T R_vv(i - j) G_j`` of Morelli & Klein for one maneuver, by FFT.

    ``E`` (n, n_y) residuals, ``G`` (n, n_y, n_p) weighted sensitivities ``R^-1 S``; ``R_vv(k) =
    1/n sum_l v_l v_{l+k}^T`` over every lag.  Returns (n_p, n_p).
    """
    n = E.shape[0]
    M = 1 << math.ceil(math.log2(2 * n))
    Ef = np.fft.rfft(E, n=M, axis=0)  # (F, n_y)
    Gf = np.fft.rfft(G, n=M, axis=0)  # (F, n_y, n_p)
    P = np.matmul(np.conj(Ef)[:, None, :], Gf)[:, 0, :]  # (F, n_p): sum over channels of conj(E_c) G_ca
    w = np.full(P.shape[0], 2.0)  # each frequency of the real FFT but 0 and M/2 stands for two
    w[0] = 1.0
    if M % 2 == 0:
        w[-1] = 1.0
    Pw = P * np.sqrt(w)[:, None]
    return np.real(np.conj(Pw).T @ Pw) / (M * n)


def check_compatibility(maneuvers: Maneuver | Sequence[Maneuver], aircraft: Aircraft,
                        config: CompatibilityConfig = CompatibilityConfig()) -> CompatibilityResult:
    """Estimate the sensor errors of ``maneuvers`` from the kinematics (the data compatibility check).

    Parameters
    ----------
    maneuvers : Maneuver or sequence of Maneuver
        Logs of one instrumentation, fitted together (maneuvers may differ in length and rate).  Each
        needs ``ax ay az p q r`` (inputs), ``V``, ``phi``, ``theta``, ``h`` and an alpha vane; ``psi``,
        beta vanes and ``pdot qdot rdot`` are used where present.  Output samples that are NaN are
        left out of the residuals.
    aircraft : Aircraft
        Sensor positions (from the centre of mass) and the starting noise sigmas.
    config : CompatibilityConfig

    Returns
    -------
    CompatibilityResult

    Raises
    ------
    CompatibilityError
        A missing channel, NaN inputs in a fit window (naming maneuver, channel and time), a vane the
        aircraft does not declare, a window beyond 80 deg of pitch, an unknown parameter.
    """
    if isinstance(maneuvers, Maneuver):
        maneuvers = [maneuvers]
    maneuvers = list(maneuvers)
    if not maneuvers:
        raise CompatibilityError("no maneuvers given")
    with one_blas_thread():  # small matrices: one BLAS thread does them fastest (ebm.threads)
        return _check(maneuvers, aircraft, config)


def _check(maneuvers: list[Maneuver], aircraft: Aircraft, config: CompatibilityConfig) -> CompatibilityResult:
    prob = _Problem(maneuvers, aircraft, config)
    L = prob.layout
    theta = prob.start_values()
    prob.set_used(theta)
    free = np.flatnonzero(L.free)
    B = prob.B
    all_m = np.arange(B)
    ny = len(prob.channels)
    counts = prob.used.sum(axis=(0, 1)).astype(float)
    if np.any(counts == 0):
        empty = [c for c, n in zip(prob.channels, counts) if n == 0]
        raise CompatibilityError(f"channels {', '.join(empty)} have no usable sample in any fit window")

    # columns (free parameters) that touch each maneuver
    cols = [np.array([i for i in free if i in set(L.index[b])], dtype=int) for b in range(B)]
    step = np.where(np.isfinite(L.plausible), L.plausible, 1.0) * 1e-6
    for i in free:
        if _is_state(L.quantities[i]) and L.quantities[i] != "wind_down":
            step[i] = 1e-6 * max(abs(theta[i]), 1.0)

    def evaluate(th):
        X, om, _, E = prob.run(np.repeat(th[None, :], B, 0), all_m)
        return X, om, E

    def jacobian(th, X, om, E):
        """Per maneuver, sensitivities S = dy/dtheta (S_max, n_y, len(cols[b]))."""
        runs_m, runs_i = [], []
        out_m, out_i = [], []
        for b in range(B):
            for i in cols[b]:
                (runs_m if L.dynamic[i] else out_m).append(b)
                (runs_i if L.dynamic[i] else out_i).append(i)
        Sj = [np.zeros((prob.S, ny, len(cols[b]))) for b in range(B)]
        where = [{i: k for k, i in enumerate(cols[b])} for b in range(B)]

        def fill(ms, iis, Epert):
            for r, (b, i) in enumerate(zip(ms, iis)):
                Sj[b][:, :, where[b][i]] = -(Epert[r] - E[b]) / step[i]

        chunk = 256
        for s0 in range(0, len(runs_m), chunk):
            ms = np.array(runs_m[s0:s0 + chunk], dtype=int)
            iis = np.array(runs_i[s0:s0 + chunk], dtype=int)
            thp = np.repeat(th[None, :], len(ms), 0)
            thp[np.arange(len(ms)), iis] += step[iis]
            fill(ms, iis, prob.run(thp, ms)[-1])
        if out_m:
            ms = np.array(out_m, dtype=int)
            iis = np.array(out_i, dtype=int)
            thp = np.repeat(th[None, :], len(ms), 0)
            thp[np.arange(len(ms)), iis] += step[iis]
            Y = prob.outputs(X[ms], om[ms], thp, ms)
            fill(ms, iis, prob.residuals(Y, ms))
        return Sj

    def normal(Sj, E, sigma):
        n = free.size
        pos = {i: k for k, i in enumerate(free)}
        Mx = np.zeros((n, n))
        gx = np.zeros(n)
        w = 1.0 / sigma**2
        for b in range(B):
            k = np.array([pos[i] for i in cols[b]], dtype=int)
            Sw = (Sj[b] * (prob.used[b] * np.sqrt(w))[..., None]).reshape(-1, k.size)
            Mx[np.ix_(k, k)] += Sw.T @ Sw
            gx[k] += Sw.T @ (E[b] * np.sqrt(w)).reshape(-1)
        return Mx, gx

    def weighted_cost(E, sigma):
        return 0.5 * float(np.sum((E / sigma) ** 2))

    def rms(E):
        return np.sqrt(np.sum(E**2, axis=(0, 1)) / counts)

    sigma = prob.sigma0.copy()
    X, om, E = evaluate(theta)
    if not np.all(np.isfinite(E)):
        bad = sorted({prob.names[b] for b in np.flatnonzero(~np.isfinite(E).all(axis=(1, 2)))})
        raise CompatibilityError(f"the kinematics from the starting values do not stay finite in {', '.join(bad)}: "
                                 f"check the units of the inputs and the starting values")
    history = []
    lam = 1e-3
    status, message = FitStatus.MAX_ITERATIONS, f"{config.max_iterations} iterations without convergence"
    iterations = 0
    prev_ml = None
    for it in range(config.max_iterations):
        if it > 0:
            sigma = np.maximum(rms(E), 1e-6 * prob.sigma0)  # relaxation: R from the residuals
        ml = 0.5 * float(np.sum(counts * np.log(np.maximum(rms(E), 1e-300) ** 2)))
        history.append(ml)
        if prev_ml is not None and abs(ml - prev_ml) < config.cost_tolerance * 0.5 * counts.sum():
            status, message = FitStatus.CONVERGED, "relative change of the cost below cost_tolerance"
            break
        prev_ml = ml
        Sj = jacobian(theta, X, om, E)
        Mx, gx = normal(Sj, E, sigma)
        d = np.sqrt(np.diag(Mx))
        d[d == 0] = 1.0
        Ms = Mx / np.outer(d, d)
        gs = gx / d
        cost = weighted_cost(E, sigma)
        accepted = False
        for _ in range(12):
            delta = _bounded_step(Ms + lam * np.eye(free.size), gs, d, theta[free], L.lower[free], L.upper[free])
            if delta is None:
                lam *= 10.0
                continue
            trial = theta.copy()
            trial[free] = np.clip(theta[free] + delta, L.lower[free], L.upper[free])
            Xt, omt, Et = evaluate(trial)
            if np.all(np.isfinite(Et)) and weighted_cost(Et, sigma) < cost:
                accepted = True
                break
            lam *= 10.0
        iterations = it + 1
        if not accepted:
            status, message = FitStatus.STALLED, "no Levenberg-Marquardt step lowered the cost"
            break
        lam = max(lam / 10.0, 1e-9)
        moved = np.abs(trial[free] - theta[free])
        theta, X, om, E = trial, Xt, omt, Et
        try:
            cr = np.sqrt(np.diag(_inverse(Mx)))
        except linalg.LinAlgError:
            cr = np.full(free.size, np.inf)
        if np.all(moved <= config.step_tolerance * cr):
            status, message = FitStatus.CONVERGED, "every parameter moved by less than step_tolerance of its standard error"
            sigma = np.maximum(rms(E), 1e-6 * prob.sigma0)
            history.append(0.5 * float(np.sum(counts * np.log(sigma**2))))
            break
    sigma = np.maximum(rms(E), 1e-6 * prob.sigma0)
    X, om, acc_b, E = prob.run(np.repeat(theta[None, :], B, 0), all_m)
    Sj = jacobian(theta, X, om, E)
    Mx, _ = normal(Sj, E, sigma)
    middle = np.zeros_like(Mx)
    pos = {i: k for k, i in enumerate(free)}
    for b in range(B):
        k = np.array([pos[i] for i in cols[b]], dtype=int)
        ns = prob.n_samples[b]
        Gb = (Sj[b] * prob.used[b][..., None])[:ns] / (sigma**2)[None, :, None]
        middle[np.ix_(k, k)] += _coloured_middle(E[b][:ns], Gb)
        Gfull = np.zeros((prob.S,) + Gb.shape[1:])
        Gfull[:ns] = Gb
        middle[np.ix_(k, k)] += prob.input_noise_information(b, theta, X[b], om[b], acc_b[b], Gfull)
    cov_cr, info = _covariance(Mx)
    cov = cov_cr @ middle @ cov_cr
    cov = 0.5 * (cov + cov.T)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se_cr = np.sqrt(np.maximum(np.diag(cov_cr), 0.0))
    se[~info] = np.inf
    se_cr[~info] = np.inf
    cov[~info, :] = np.nan
    cov[:, ~info] = np.nan
    cov[~info, ~info] = np.inf
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    corr[~info, :] = np.nan
    corr[:, ~info] = np.nan
    np.fill_diagonal(corr, 1.0)
    names = [L.names[i] for i in free]
    resolved = info & ~(np.isfinite(L.plausible[free]) & (se > config.separable_ratio * L.plausible[free]))
    reasons, correlated = {}, {}
    for k, i in enumerate(free):
        why = []
        if not info[k]:
            why.append("no information in the data")
        elif not resolved[k]:
            why.append(f"standard error {se[k]:.3g} {L.units[i]} above {config.separable_ratio:g} of the plausible "
                       f"{L.plausible[i]:.3g}")
        c = np.abs(np.nan_to_num(corr[k], nan=0.0))
        c[k] = 0.0
        partners = np.flatnonzero(c > config.correlation_limit)
        correlated[i] = tuple((names[j], float(corr[k, j])) for j in partners)
        if info[k]:
            weak = [j for j in partners if not resolved[j]]
            if weak:
                why.append("correlation " + ", ".join(f"{corr[k, j]:+.3f} with {names[j]}" for j in weak)
                           + (" (not separable itself)" if len(weak) == 1 else " (not separable themselves)"))
        reasons[i] = "; ".join(why)
    seg_maneuver = {seg: prob.maneuver_names[prob.segment_of[b]] for b, seg in enumerate(prob.names)}
    params = {}
    for i, name in enumerate(L.names):
        owner = L.maneuver[i]
        man = None if owner is None else seg_maneuver.get(owner, owner)
        if L.free[i]:
            k = pos[i]
            params[name] = Parameter(name, L.quantities[i], man, float(theta[i]), float(se[k]), float(se_cr[k]),
                                     reasons[i] == "", reasons[i], correlated[i], L.units[i], True)
        else:
            if L.quantities[i] == "psi0" or (L.quantities[i] == "wind_down" and theta[i] == 0.0):
                continue
            params[name] = Parameter(name, L.quantities[i], man, float(theta[i]), 0.0, 0.0, False, "fixed", (),
                                     L.units[i], False)
    Y = prob.outputs(X, om, np.repeat(theta[None, :], B, 0), all_m)
    fits = []
    sums = {n: np.zeros(ny) for n in prob.maneuver_names}
    nums = {n: np.zeros(ny) for n in prob.maneuver_names}
    for b, p in enumerate(prob.per):
        ns = prob.n_samples[b]
        states = X[b][prob.node_of_sample[b, :ns]]
        man = prob.maneuver_names[prob.segment_of[b]]
        fits.append(ManeuverFit(prob.names[b], man, p["t"].copy(), prob.channels, p["z"].copy(), Y[b, :ns].copy(),
                                prob.used[b, :ns].copy(), states, p["source"]))
        sums[man] += np.sum(E[b] ** 2, axis=0)
        nums[man] += prob.used[b].sum(axis=0)
    man_rms = {n: FrozenMap({c: float(np.sqrt(sums[n][j] / nums[n][j])) for j, c in enumerate(prob.channels)
                             if nums[n][j] > 0}) for n in prob.maneuver_names}
    final_rms = rms(E)
    return CompatibilityResult(
        parameters=FrozenMap(params), names=tuple(names), covariance=cov, correlation=corr, channels=prob.channels,
        sigma=FrozenMap({c: float(s) for c, s in zip(prob.channels, sigma)}),
        rms=FrozenMap({c: float(s) for c, s in zip(prob.channels, final_rms)}), maneuver_rms=FrozenMap(man_rms),
        fits=tuple(fits), iterations=iterations, cost_history=tuple(history), status=status, message=message,
        notes=tuple(prob.notes), config=config)


def _bounded_step(Ms, gs, d, x, lower, upper):
    """Levenberg-Marquardt step of the scaled system ``Ms (d delta) = gs`` with the parameters at a bound that
    the step would push beyond it held there (the active set of bounded-variable Gauss-Newton); None where
    the matrix is not positive definite."""
    n = x.size
    active = np.zeros(n, dtype=bool)
    for _ in range(n + 1):
        keep = ~active
        delta = np.zeros(n)
        try:
            delta[keep] = linalg.solve(Ms[np.ix_(keep, keep)], gs[keep], assume_a="pos") / d[keep]
        except (linalg.LinAlgError, ValueError):
            return None
        out = keep & (((x <= lower) & (delta < 0)) | ((x >= upper) & (delta > 0)))
        if not out.any():
            return delta
        active |= out
    return delta


def _inverse(M: np.ndarray) -> np.ndarray:
    """``M^-1`` of a symmetric positive definite matrix, by Cholesky (scaled to unit diagonal first)."""
    d = np.sqrt(np.diag(M))
    if np.any(d == 0):
        raise linalg.LinAlgError("zero diagonal")
    c = linalg.cho_factor(M / np.outer(d, d))
    return linalg.cho_solve(c, np.eye(M.shape[0])) / np.outer(d, d)


def _covariance(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``M^-1`` and which parameters the data inform; directions without information get no variance here
    (their parameters are marked and reported with an infinite standard error)."""
    d = np.sqrt(np.diag(M))
    info = d > 0
    ds = np.where(info, d, 1.0)
    Ms = M / np.outer(ds, ds)
    w, V = linalg.eigh(Ms)
    cutoff = 1e-12 * max(float(w.max()), 1e-300)
    null = w <= cutoff
    if null.any():
        info &= ~np.any(np.abs(V[:, null]) > 1e-3, axis=1)
    keep = ~null
    inv = (V[:, keep] / w[keep]) @ V[:, keep].T
    return inv / np.outer(ds, ds), info
