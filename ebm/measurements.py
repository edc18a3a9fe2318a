"""The measurement model, Eqs. (8)-(18), for whatever sensors a log and its aircraft declare.

Channels, in the order of the measurement vector (each present or not):

========================  ===================================================  ==========
channel                   model                                                 equation
========================  ===================================================  ==========
``ax ay az``              specific force at the accelerometer position r_a      (9)
``pdot qdot rdot``        angular accelerations, the right-hand sides of Eq. 2  (10)
``p q r``                 rates plus gyro biases ``b_p b_q b_r``                 (11)
``V``                     ``|v + omega x r_probe|`` at the air-data probe       (12), (13)
``alpha_<id>``            ``(1 + a) atan2(w1, u1) + b`` at the vane             (14), (15)
``beta_<id>``             ``(1 + a) atan2(v1, u1) + b`` at the vane             (16), (17)
``h``                     ``-z``                                                (18)
``phi theta psi``         3-2-1 Euler angles of the quaternion (optional)       extension
========================  ===================================================  ==========

Where the layout carries further calibrations of a channel (:data:`ebm.states.SENSOR_CALIBRATIONS`,
``filter.calibrations`` of the aircraft file), its measurement is ``(1 + scale) y + bias`` of the
``y`` above (a rate gyro's: ``(1 + scale) p + b_p``), the paper's vane form carried to the other
sensors; an extension of the paper.

``(u1, v1, w1) = v + omega x r`` is the air-relative velocity at a sensor,
Eq. (13); every vane has its own position and its own scale-factor and bias
states.  The attitude reference ``phi theta psi`` is not one of the paper's
measurements; it enters only when asked for (``attitude=True``), and its
innovations are angles to be wrapped (:data:`WRAPPED_CHANNELS`).  Eq. (9) as restored in ERRATA.md::

    a_x = X - (q^2 + r^2) x + (p q - r_dot) y + (p r + q_dot) z
    a_y = Y - (p^2 + r^2) y + (p q + r_dot) x + (q r - p_dot) z
    a_z = Z - (p^2 + q^2) z + (p r - q_dot) x + (q r + p_dot) y
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from .aircraft import Aircraft
from .dynamics import (
    DynamicsParams,
    angular_acceleration,
    angular_acceleration_jacobian,
)
from .maneuver import is_vane
from .states import StateLayout

__all__ = [
    "MeasurementModel",
    "measurement_model",
    "measurement_channels",
    "h",
    "jacobian",
    "BASE_CHANNELS",
    "REQUIRED_MEASUREMENTS",
    "ATTITUDE",
    "WRAPPED_CHANNELS",
]

#: Fixed measurement channels in vector order; vanes go between ``V`` and ``h``.
BASE_CHANNELS: tuple[str, ...] = ("ax", "ay", "az", "pdot", "qdot", "rdot", "p", "q", "r", "V")
#: Attitude-reference channels (measured only on request).
ATTITUDE: tuple[str, ...] = ("phi", "theta", "psi")
#: Channels whose innovations are angles that wrap at +-pi.
WRAPPED_CHANNELS: frozenset[str] = frozenset({"phi", "psi"})
#: Measurement channels every log must carry (besides one alpha and one beta vane).
REQUIRED_MEASUREMENTS: tuple[str, ...] = ("ax", "ay", "az", "p", "q", "r", "V", "h")


@dataclass(frozen=True)
class _VaneTerm:
    name: str
    kind: str  # 'alpha' or 'beta'
    position: np.ndarray
    scale_index: int
    bias_index: int


@dataclass(frozen=True)
class MeasurementModel:
    """The measurement model for one sensor set: what :func:`h` and :func:`jacobian` need.

    Attributes
    ----------
    channels : tuple of str
        Measured channels in vector order.
    sigma : ndarray, shape (n_z,)
        Noise standard deviation per channel (SI), from the aircraft file.
    """

    channels: tuple[str, ...]
    dynamics: DynamicsParams
    sigma: np.ndarray
    accelerometer_position: np.ndarray
    airspeed_position: np.ndarray
    vanes: tuple[_VaneTerm, ...]

    @property
    def layout(self) -> StateLayout:
        return self.dynamics.layout

    @property
    def n(self) -> int:
        return len(self.channels)

    def index(self, channel: str) -> int:
        """Position of ``channel`` in the measurement vector."""
        try:
            return self.channels.index(channel)
        except ValueError:
            raise KeyError(f"no measurement channel '{channel}' (channels: {', '.join(self.channels)})") from None


def measurement_channels(aircraft: Aircraft, available: Iterable[str], attitude: bool = False) -> tuple[str, ...]:
    """The measurement channels among ``available`` (a log's channel names), in vector order.

    Controls and extra channels are not measurements and are left out; the
    attitude reference only with ``attitude=True``.  A vane channel must be
    declared in the aircraft file.
    """
    avail = set(available)
    vane_names = [v.name for v in aircraft.sensors.vanes]
    for name in sorted(avail):
        if is_vane(name) and name not in vane_names:
            raise ValueError(
                f"channel '{name}' is a vane the aircraft file '{aircraft.name}' does not declare "
                f"(declared vanes: {', '.join(vane_names)}); its position is needed"
            )
    out = [c for c in BASE_CHANNELS if c in avail] + [v for v in vane_names if v in avail]
    if "h" in avail:
        out.append("h")
    if attitude:
        out.extend(c for c in ATTITUDE if c in avail)
    return tuple(out)


def measurement_model(aircraft: Aircraft, channels: Iterable[str], layout: StateLayout | None = None,
                      sigma: Mapping[str, float] | None = None) -> MeasurementModel:
    """Build the model of ``channels`` (any order; reordered to vector order) for ``aircraft``.

    The noise sigma of each channel is its sensor's in the aircraft file, then the file's
    ``filter.measurement_sigma``, then ``sigma`` (by channel name: e.g. the recording's own, from
    :mod:`ebm.noise`).

    Raises
    ------
    ValueError
        A channel that is not a measurement of this aircraft.
    """
    channels = tuple(channels)
    known = set(BASE_CHANNELS) | {v.name for v in aircraft.sensors.vanes} | {"h"} | set(ATTITUDE)
    for c in channels:
        if c not in known:
            raise ValueError(f"'{c}' is not a measurement channel of '{aircraft.name}' (known: {', '.join(sorted(known))})")
    ordered = measurement_channels(aircraft, channels, attitude=True)
    dyn = DynamicsParams.from_aircraft(aircraft, layout)
    S = dyn.layout
    s = aircraft.sensors
    override = aircraft.filter.get("measurement_sigma", {})
    angacc = s.angular_accelerometer_sigma_or_default
    base_sigma = {
        "ax": s.accelerometer_sigma, "ay": s.accelerometer_sigma, "az": s.accelerometer_sigma,
        "pdot": angacc, "qdot": angacc, "rdot": angacc,
        "p": s.gyro_sigma, "q": s.gyro_sigma, "r": s.gyro_sigma,
        "V": s.airspeed_sigma, "h": s.altimeter_sigma,
        "phi": s.attitude_sigma, "theta": s.attitude_sigma, "psi": s.attitude_sigma,
    }
    base_sigma.update({v.name: v.sigma for v in s.vanes})
    base_sigma.update(override)  # keys checked when the aircraft file was read
    base_sigma.update(sigma or {})
    vanes = tuple(
        _VaneTerm(v.name, v.kind, np.asarray(v.position, dtype=float), S.vane_scale(v.name), S.vane_bias(v.name))
        for v in s.vanes
        if v.name in ordered
    )
    return MeasurementModel(
        channels=ordered,
        dynamics=dyn,
        sigma=np.array([base_sigma[c] for c in ordered]),
        accelerometer_position=np.asarray(s.accelerometer_position, dtype=float),
        airspeed_position=np.asarray(s.airspeed_position, dtype=float),
        vanes=vanes,
    )


def _local_velocity(x, S: StateLayout, r: np.ndarray) -> np.ndarray:
    """Eq. (13): air-relative velocity at position ``r`` [m], shape (..., 3)."""
    return x[..., S.VEL] + np.cross(x[..., S.RATES], r)


def _local_velocity_rate_jacobian(r: np.ndarray) -> np.ndarray:
    """d(omega x r)/d(omega) = -[r]x, shape (3, 3)."""
    rx, ry, rz = r
    return np.array([[0.0, rz, -ry], [-rz, 0.0, rx], [ry, -rx, 0.0]])


def _check(x, model: MeasurementModel) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape[-1:] != (model.layout.n,):
        raise ValueError(f"state must have shape (..., {model.layout.n}), got {x.shape}")
    return x


def h(t, x, u, model: MeasurementModel) -> np.ndarray:
    """Predicted measurements ``y = h(x)`` of Eq. (8), shape ``(..., n_z)`` in ``model.channels`` order.

    Parameters
    ----------
    t : float  [s]
        Time (unused; fixed signature).
    x : ndarray, shape (..., n_x)
        State in ``model.layout``.
    u : ignored
        Controls do not enter the measurement model.
    model : MeasurementModel
    """
    x = _check(x, model)
    S = model.layout
    out = {}
    ch = set(model.channels)
    p, q, r = np.moveaxis(x[..., S.RATES], -1, 0)
    if ch & {"ax", "ay", "az", "pdot", "qdot", "rdot"}:
        pd, qd, rd = np.moveaxis(angular_acceleration(x, model.dynamics), -1, 0)
        out["pdot"], out["qdot"], out["rdot"] = pd, qd, rd
        if ch & {"ax", "ay", "az"}:
            X, Y, Z = np.moveaxis(x[..., S.FORCES], -1, 0)
            rx, ry, rz = model.accelerometer_position
            out["ax"] = X - (q * q + r * r) * rx + (p * q - rd) * ry + (p * r + qd) * rz  # Eq. (9)
            out["ay"] = Y - (p * p + r * r) * ry + (p * q + rd) * rx + (q * r - pd) * rz
            out["az"] = Z - (p * p + q * q) * rz + (p * r - qd) * rx + (q * r + pd) * ry
    out["p"], out["q"], out["r"] = p, q, r  # Eq. (11): the biases are added after any scale factor, below
    if "V" in ch:
        out["V"] = np.linalg.norm(_local_velocity(x, S, model.airspeed_position), axis=-1)  # Eq. (12)
    for vane in model.vanes:
        u1, v1, w1 = np.moveaxis(_local_velocity(x, S, vane.position), -1, 0)
        angle = np.arctan2(w1, u1) if vane.kind == "alpha" else np.arctan2(v1, u1)  # Eqs. (15), (17)
        out[vane.name] = (1.0 + x[..., vane.scale_index]) * angle + x[..., vane.bias_index]  # Eqs. (14), (16)
    out["h"] = -x[..., S.ZPOS]  # Eq. (18)
    if ch & set(ATTITUDE):
        out.update(zip(ATTITUDE, _euler(x[..., S.QUAT])[0]))
    for c in model.channels:
        si, bi = S.calibration_of(c, "scale"), S.calibration_of(c, "bias")
        if si >= 0:
            out[c] = (1.0 + x[..., si]) * out[c]
        if bi >= 0:
            out[c] = out[c] + x[..., bi]
    for k, c in enumerate(("p", "q", "r")):
        if c in ch:
            out[c] = out[c] + x[..., S.GYRO_BIAS.start + k]  # Eq. (11)
    return np.stack([out[c] for c in model.channels], axis=-1)


def _euler(q):
    """3-2-1 Euler angles of a (not necessarily unit) quaternion and their gradients d/dq, shape (..., 4) each."""
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    a, b = 2 * (q0 * q1 + q2 * q3), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
    c, d = 2 * (q1 * q2 + q0 * q3), q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    n2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    num = 2 * (q0 * q2 - q1 * q3)
    s = np.clip(num / n2, -1.0, 1.0)
    da, db = 2 * np.stack([q1, q0, q3, q2], -1), 2 * np.stack([q0, -q1, -q2, q3], -1)
    dc, dd = 2 * np.stack([q3, q2, q1, q0], -1), 2 * np.stack([q0, q1, -q2, -q3], -1)
    dnum = 2 * np.stack([q2, -q3, q0, -q1], -1)
    ds = dnum / n2[..., None] - (num / n2**2)[..., None] * 2 * q
    angles = (np.arctan2(a, b), np.arcsin(s), np.arctan2(c, d))
    grads = (
        (b[..., None] * da - a[..., None] * db) / (a * a + b * b)[..., None],
        ds / np.sqrt(np.maximum(1.0 - s * s, 1e-12))[..., None],
        (d[..., None] * dc - c[..., None] * dd) / (c * c + d * d)[..., None],
    )
    return angles, grads


def jacobian(t, x, u, model: MeasurementModel) -> np.ndarray:
    """Analytic ``H = dh/dx`` of :func:`h`, Eq. (24), shape ``(..., n_z, n_x)``."""
    x = _check(x, model)
    S = model.layout
    H = np.zeros(x.shape[:-1] + (model.n, S.n))
    rows = {c: i for i, c in enumerate(model.channels)}
    p, q, r = np.moveaxis(x[..., S.RATES], -1, 0)
    if rows.keys() & {"ax", "ay", "az", "pdot", "qdot", "rdot"}:
        dwdot = angular_acceleration_jacobian(x, model.dynamics)  # (..., 3, n)
        for k, c in enumerate(("pdot", "qdot", "rdot")):
            if c in rows:
                H[..., rows[c], :] = dwdot[..., k, :]
        if rows.keys() & {"ax", "ay", "az"}:
            rx, ry, rz = model.accelerometer_position
            # direct dependence on the rates (centripetal terms and the explicit p, q, r factors)
            direct = {
                "ax": (q * ry + r * rz, -2.0 * q * rx + p * ry, -2.0 * r * rx + p * rz),
                "ay": (-2.0 * p * ry + q * rx, p * rx + r * rz, -2.0 * r * ry + q * rz),
                "az": (-2.0 * p * rz + r * rx, -2.0 * q * rz + r * ry, p * rx + q * ry),
            }
            # d(omega_dot x r)/d(omega_dot) = -[r]x
            via_wdot = _local_velocity_rate_jacobian(model.accelerometer_position)
            force = {"ax": S.IX, "ay": S.IY, "az": S.IZ}
            for k, c in enumerate(("ax", "ay", "az")):
                if c not in rows:
                    continue
                i = rows[c]
                H[..., i, :] = np.einsum("j,...jn->...n", via_wdot[k], dwdot)
                H[..., i, S.RATES] += np.stack(direct[c], axis=-1)
                H[..., i, force[c]] += 1.0
    for k, c in enumerate(("p", "q", "r")):
        if c in rows:
            H[..., rows[c], S.IP + k] = 1.0
    if "V" in rows:
        v1 = _local_velocity(x, S, model.airspeed_position)
        unit = v1 / np.linalg.norm(v1, axis=-1, keepdims=True)
        H[..., rows["V"], S.VEL] = unit
        H[..., rows["V"], S.RATES] = unit @ _local_velocity_rate_jacobian(model.airspeed_position)
    for vane in model.vanes:
        i = rows[vane.name]
        v1 = _local_velocity(x, S, vane.position)
        u1, vv1, w1 = np.moveaxis(v1, -1, 0)
        num = w1 if vane.kind == "alpha" else vv1
        den = u1 * u1 + num * num
        # gradient of atan2(num, u1) with respect to the local velocity (u1, v1, w1)
        grad = np.zeros(v1.shape)
        grad[..., 0] = -num / den
        grad[..., 2 if vane.kind == "alpha" else 1] = u1 / den
        gain = (1.0 + x[..., vane.scale_index])[..., None]
        H[..., i, S.VEL] = gain * grad
        H[..., i, S.RATES] = gain * (grad @ _local_velocity_rate_jacobian(vane.position))
        H[..., i, vane.scale_index] = np.arctan2(num, u1)
        H[..., i, vane.bias_index] = 1.0
    if "h" in rows:
        H[..., rows["h"], S.ZPOS] = -1.0
    if rows.keys() & set(ATTITUDE):
        _, grads = _euler(x[..., S.QUAT])
        for c, g in zip(ATTITUDE, grads):
            if c in rows:
                H[..., rows[c], S.QUAT] = g
    if S.sensor_cal:  # (1 + scale) y + bias: the row scaled, d/d scale = the unscaled y
        raw = None
        for c, i in rows.items():
            si, bi = S.calibration_of(c, "scale"), S.calibration_of(c, "bias")
            if si >= 0:
                if raw is None:
                    raw = h(t, _without_sensor_cal(x, S), u, model)
                H[..., i, :] *= (1.0 + x[..., si])[..., None]
                H[..., i, si] = raw[..., i] - (x[..., S.GYRO_BIAS.start + ("p", "q", "r").index(c)] if c in ("p", "q", "r") else 0.0)
            if bi >= 0:
                H[..., i, bi] = 1.0
    for k, c in enumerate(("p", "q", "r")):
        if c in rows:
            H[..., rows[c], S.GYRO_BIAS.start + k] = 1.0
    return H


def _without_sensor_cal(x, S: StateLayout) -> np.ndarray:
    """``x`` with its further calibrations zero: :func:`h` of it is each channel's unscaled, unbiased value
    (the gyros' with their paper biases)."""
    x0 = np.array(x, dtype=float, copy=True)
    x0[..., S.SENSOR_CAL] = 0.0
    return x0
