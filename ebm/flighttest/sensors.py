"""The flight-test instrumentation: sensors, presampling filter, sampling, noise, quantisation.

Signal chain per channel, as on the paper's sailplane ("Experimental System"):

1. the true sensor output at the simulation rate, in vector form (written
   independently of :mod:`ebm.measurements`): specific force at the
   accelerometer ``f + omega_dot x r + omega x (omega x r)``, angular
   accelerations, rates plus gyro biases, airspeed ``|v + omega x r|`` at the
   probe, vane angles ``(1 + a) atan2(.) + b`` at each vane, altitude
   ``-down``, control-surface positions, and (optional) attitude angles;
2. concealed sensor effects (:mod:`ebm.flighttest.effects`);
3. the identical second-order Bessel low-pass presampling filter on every
   channel (6.5 Hz, -3 dB; exact for piecewise-linear input, started settled);
4. sampling at 20 Hz;
5. white Gaussian noise of the aircraft file's sigma (times ``noise_scale``);
6. optional 12-bit quantisation over each channel's range (the ADC was biased
   and amplified to the sensor range, so the ranges are per channel).

The attitude reference is filtered as a quaternion and turned into Euler
angles after sampling, so it stays meaningful through the vertical.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from math import radians
from ..frozen import FrozenMap

import numpy as np
from scipy import signal

from ..aircraft import Aircraft
from ..frames import euler_from_quat, quat_normalize

__all__ = ["SensorModel", "Sensed", "draw_calibration", "true_signals", "presample_filter", "sense", "DEFAULT_RANGES",
           "channel_kind"]

#: ADC full-scale range per channel kind (SI): the paper biased and amplified each sensor to its range.
DEFAULT_RANGES: Mapping[str, tuple[float, float]] = FrozenMap({
    "accelerometer": (-6.0 * 9.80665, 6.0 * 9.80665),
    "angular_accelerometer": (-10.0, 10.0),
    "gyro": (-2.5, 2.5),
    "airspeed": (0.0, 90.0),
    "vane": (-np.pi / 2, np.pi / 2),
    "altimeter": (0.0, 5000.0),
    "control": (radians(-35.0), radians(35.0)),
    "phi": (-np.pi, np.pi),
    "theta": (-np.pi / 2, np.pi / 2),
    "psi": (-np.pi, np.pi),
})


@dataclass(frozen=True)
class SensorModel:
    """Settings of the synthetic instrumentation (SI; angles in rad).

    Parameters
    ----------
    sample_rate_hz : data-system sampling rate (the paper: 20 Hz).
    presample_cutoff_hz : -3 dB frequency of the 2nd-order Bessel filter (6.5 Hz); ``None`` for no filter.
    quantization_bits : ADC resolution (12); ``None`` for none.
    noise_scale : factor on the aircraft file's sensor sigmas (0 for noise-free logs).
    gyro_bias_sigma, vane_scale_sigma, vane_bias_sigma : spread of the random calibration
        constants drawn per maneuver (estimated: 0.1 deg/s, the residual of a pre-flight
        calibration; 3 %; 0.5 deg).
    control_sigma : noise of the control-position transducers (0.05 deg).
    attitude_sigma : noise of the attitude reference (0.2 deg, reference/aircraft.md).
    log_attitude : write ``phi theta psi`` (an attitude reference used only to initialise).
    log_angular_accelerations : write ``pdot qdot rdot`` (the paper's angular accelerometers);
        ``None``: when the aircraft file declares angular accelerometers.
    """

    sample_rate_hz: float = 20.0
    presample_cutoff_hz: float | None = 6.5
    quantization_bits: int | None = 12
    noise_scale: float = 1.0
    gyro_bias_sigma: float = radians(0.1)
    vane_scale_sigma: float = 0.03
    vane_bias_sigma: float = radians(0.5)
    control_sigma: float = radians(0.05)
    attitude_sigma: float = radians(0.2)
    log_attitude: bool = True
    log_angular_accelerations: bool | None = None
    ranges: Mapping[str, tuple[float, float]] = field(default_factory=lambda: DEFAULT_RANGES)


@dataclass(frozen=True)
class Sensed:
    """What the instrumentation of one maneuver produced.

    ``t`` (n,) sample times [s]; ``channels`` the logged values (SI);
    ``clean`` the same before noise and quantisation; ``noise_sigma`` the standard
    deviation the noise and the quantisation together add per channel;
    ``lsb`` the quantisation step; ``clipped`` samples beyond a channel's range;
    ``sample_index`` the simulation-grid index of each sample.
    """

    t: np.ndarray
    channels: Mapping[str, np.ndarray]
    clean: Mapping[str, np.ndarray]
    noise_sigma: Mapping[str, float]
    lsb: Mapping[str, float]
    clipped: Mapping[str, int]
    sample_index: np.ndarray


def draw_calibration(aircraft: Aircraft, model: SensorModel, rng: np.random.Generator) -> dict[str, float]:
    """Random constants of one maneuver: gyro biases [rad/s], vane scale factors [-] and biases [rad]."""
    cal = {k: float(v) for k, v in zip(("b_p", "b_q", "b_r"), rng.normal(0.0, model.gyro_bias_sigma, 3))}
    for v in aircraft.sensors.vanes:
        cal[f"{v.name}_scale"] = float(rng.normal(0.0, model.vane_scale_sigma))
        cal[f"{v.name}_bias"] = float(rng.normal(0.0, model.vane_bias_sigma))
    return cal


def true_signals(hist, aircraft: Aircraft, calibration: Mapping[str, float], model: SensorModel) -> dict[str, np.ndarray]:
    """Noise-free continuous sensor outputs at the simulation rate, one array (n_sim,) per channel.

    ``aircraft`` is the true airframe (true sensor positions); channel names
    follow its vanes and controls.  Attitude is returned as the quaternion
    channels ``_q0.._q3`` (turned into Euler angles after sampling).
    """
    L = hist.layout
    X = hist.X
    vel, omega = X[:, L.VEL], X[:, L.RATES]
    omega_dot = hist.aux["omega_dot"]
    s = aircraft.sensors
    out: dict[str, np.ndarray] = {}
    r = np.asarray(s.accelerometer_position)
    acc = hist.aux["f_cg"] + np.cross(omega_dot, r) + np.cross(omega, np.cross(omega, r))
    out["ax"], out["ay"], out["az"] = acc.T
    log_angacc = model.log_angular_accelerations
    if log_angacc is None:
        log_angacc = s.angular_accelerometer_sigma is not None
    if log_angacc:
        out["pdot"], out["qdot"], out["rdot"] = omega_dot.T
    for k, c in enumerate(("p", "q", "r")):
        out[c] = omega[:, k] + calibration[f"b_{c}"]
    out["V"] = np.linalg.norm(vel + np.cross(omega, np.asarray(s.airspeed_position)), axis=1)
    for v in s.vanes:
        u1, v1, w1 = (vel + np.cross(omega, np.asarray(v.position))).T
        angle = np.arctan2(w1, u1) if v.kind == "alpha" else np.arctan2(v1, u1)
        out[v.name] = (1.0 + calibration[f"{v.name}_scale"]) * angle + calibration[f"{v.name}_bias"]
    out["h"] = -X[:, L.IDOWN]
    for c in aircraft.controls:
        out[c] = X[:, L.control_index(c)]
    if model.log_attitude:
        for k in range(4):
            out[f"_q{k}"] = X[:, L.QUAT][:, k]
    return out


def presample_filter(t: np.ndarray, x: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """The 2nd-order Bessel low-pass (-3 dB at ``cutoff_hz``) applied to ``x`` sampled on uniform ``t``.

    Discretised exactly for piecewise-linear input (first-order hold) and
    started in steady state at ``x[0]``.
    """
    b, a = signal.bessel(2, 2.0 * np.pi * cutoff_hz, btype="low", analog=True, norm="mag")
    bd, ad, _ = signal.cont2discrete((b, a), t[1] - t[0], method="foh")
    bd = np.ravel(bd)
    zi = signal.lfilter_zi(bd, ad) * x[0]
    return signal.lfilter(bd, ad, x, zi=zi)[0]


def channel_kind(channel: str, controls=("de", "da", "dr")) -> str:
    """The sensor kind of a log channel (a key of :data:`DEFAULT_RANGES`): ``controls`` are the control channels."""
    if channel in ("ax", "ay", "az"):
        return "accelerometer"
    if channel in ("pdot", "qdot", "rdot"):
        return "angular_accelerometer"
    if channel in ("p", "q", "r"):
        return "gyro"
    if channel == "V":
        return "airspeed"
    if channel == "h":
        return "altimeter"
    if channel in controls:
        return "control"
    if channel in ("phi", "theta", "psi"):
        return channel
    return "vane"


def _sigma(channel: str, aircraft: Aircraft, model: SensorModel) -> float:
    s = aircraft.sensors
    kind = channel_kind(channel, aircraft.controls)
    base = {
        "accelerometer": s.accelerometer_sigma, "angular_accelerometer": s.angular_accelerometer_sigma_or_default,
        "gyro": s.gyro_sigma, "airspeed": s.airspeed_sigma, "altimeter": s.altimeter_sigma,
        "control": model.control_sigma, "phi": model.attitude_sigma, "theta": model.attitude_sigma,
        "psi": model.attitude_sigma,
    }.get(kind)
    if base is None:
        base = s.vane(channel).sigma
    return base * model.noise_scale


def sense(hist, true_aircraft: Aircraft, file_aircraft: Aircraft, calibration, model: SensorModel, effects, rng) -> Sensed:
    """Run the signal chain on one maneuver's truth history (see the module docstring).

    Sensor positions come from ``true_aircraft``; the noise sigmas the
    aircraft file declares (``file_aircraft``) are the noise added.
    """
    t_sim = hist.t
    ratio = (1.0 / (t_sim[1] - t_sim[0])) / model.sample_rate_hz
    step = int(round(ratio))
    if abs(ratio - step) > 1e-9 or step < 1:
        raise ValueError(f"simulation rate must be a multiple of the {model.sample_rate_hz} Hz sample rate")
    sig = true_signals(hist, true_aircraft, calibration, model)
    for e in effects:
        sig = e.sensor_signals(t_sim, sig, rng)
    if model.presample_cutoff_hz is not None:
        sig = {k: presample_filter(t_sim, v, model.presample_cutoff_hz) for k, v in sig.items()}
    idx = np.arange(0, t_sim.size, step)
    sampled = {k: v[idx] for k, v in sig.items()}
    if model.log_attitude:
        quat = quat_normalize(np.stack([sampled.pop(f"_q{k}") for k in range(4)], axis=-1))
        sampled["phi"], sampled["theta"], sampled["psi"] = euler_from_quat(quat)
    channels, noise_sigma, lsbs, clipped = {}, {}, {}, {}
    for k, clean in sampled.items():
        sigma = _sigma(k, file_aircraft, model)
        y = clean + rng.normal(0.0, 1.0, clean.shape) * sigma if sigma > 0 else clean.copy()
        if k in ("phi", "psi"):  # angles that wrap: noise near +-pi wraps around instead of clipping
            y = (y + np.pi) % (2.0 * np.pi) - np.pi
        lsb = 0.0
        if model.quantization_bits is not None:
            lo, hi = model.ranges[channel_kind(k, file_aircraft.controls)]
            lsb = (hi - lo) / 2**model.quantization_bits
            clipped[k] = int(np.count_nonzero((y < lo) | (y > hi)))
            y = lo + np.round((np.clip(y, lo, hi) - lo) / lsb) * lsb
        channels[k] = y
        lsbs[k] = lsb
        noise_sigma[k] = float(np.sqrt(sigma**2 + lsb**2 / 12.0))
    return Sensed(
        t=t_sim[idx].copy(), channels=FrozenMap(channels), clean=FrozenMap(sampled),
        noise_sigma=FrozenMap(noise_sigma), lsb=FrozenMap(lsbs), clipped=FrozenMap(clipped),
        sample_index=idx,
    )
