"""State layout of the EBM estimation model: the only module that knows indices.

The paper's state vector (ERRATA.md, "State vector") is, 0-based here::

    u v w p q r              kinetic states                    S.VEL, S.RATES
    q0 q1 q2 q3              attitude quaternion (frames.py)   S.QUAT
    z                        NED down position [m], h = -z     S.ZPOS
    X X_dot X_ddot ... N N_ddot   six 3rd-order Gauss-Markov blocks, Eq. (6)   S.GM
    b_p b_q b_r              rate-gyro biases, Eq. (11)         S.GYRO_BIAS
    <vane>_scale <vane>_bias per air-data vane, Eqs. (14), (16)  S.VANE_CAL
    <channel>_bias|_scale    further sensor calibrations (extension)  S.SENSOR_CAL

With the paper's three vanes (``alpha_r``, ``alpha_l``, ``beta_r``) this is the
38-state vector; a log with other vanes gets ``32 + 2 * n_vanes`` states.  The
further calibrations (:data:`SENSOR_CALIBRATIONS`: accelerometer biases and
scale factors, rate-gyro scale factors, ...) are there only when the aircraft
file asks for them; like the paper's they are random constants, Eq. (7), and
belong to :attr:`StateLayout.CAL`.  Augmented models append named states with
:meth:`StateLayout.extend`.

Write ``x[..., S.QUAT]``, never ``x[6:10]``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["StateLayout", "TruthLayout", "S", "GM_QUANTITIES", "PAPER_VANES", "FORCE_QUANTITIES", "MOMENT_QUANTITIES", "state_unit",
           "SENSOR_CALIBRATIONS", "sensor_calibration"]

#: The six specific forces and moments modelled as Gauss-Markov processes (Eq. 6).
GM_QUANTITIES: tuple[str, ...] = ("X", "Y", "Z", "L", "M", "N")
FORCE_QUANTITIES: tuple[str, ...] = ("X", "Y", "Z")
MOMENT_QUANTITIES: tuple[str, ...] = ("L", "M", "N")
#: The paper's vanes: right-wing and left-wing alpha, right-wing beta.
PAPER_VANES: tuple[str, ...] = ("alpha_r", "alpha_l", "beta_r")

#: The further calibrations a layout may carry, ``<channel>_bias`` or ``<channel>_scale``: the measurement of
#: the channel becomes ``(1 + scale) y + bias``.  SI units: a bias in the channel's unit, a scale factor a
#: fraction.  Not among them:
#:
#: * an altimeter's or a heading's bias: nothing else measures altitude or heading, so the data could never
#:   tell it from the state (the slowly varying errors of a static-pressure altitude are the altitude
#:   state's model noise, whose density the noise estimation sets: :data:`ebm.noise.WALK_STATES`);
#: * the scale factors of the accelerometers, angular accelerometers and rate gyros: what they measure is a
#:   Gauss-Markov force or a rate driven by one, free from sample to sample, so the product
#:   ``(1 + scale) X`` gives the extended filter information on the scale that the data do not hold (the
#:   linearisation treats each sample's product as a new observation), and the estimate is drawn to
#:   whatever suits the Gauss-Markov prior: on the default synthetic campaign, whose sensors have none,
#:   they came out 5 to 18 sigma from zero.  Their information is in the kinematics alone; the data
#:   compatibility check estimates them there (:mod:`ebm.compatibility`).
SENSOR_CALIBRATIONS: tuple[str, ...] = (
    "ax_bias", "ay_bias", "az_bias", "pdot_bias", "qdot_bias", "rdot_bias",
    "V_bias", "V_scale", "phi_bias", "theta_bias",
)
_SENSOR_CAL_UNIT = {"ax": "m/s^2", "ay": "m/s^2", "az": "m/s^2", "pdot": "rad/s^2", "qdot": "rad/s^2", "rdot": "rad/s^2",
                    "V": "m/s", "phi": "rad", "theta": "rad"}


def sensor_calibration(name: str) -> tuple[str, str] | None:
    """``(channel, 'bias' | 'scale')`` of a further calibration state (:data:`SENSOR_CALIBRATIONS`), else None."""
    if name not in SENSOR_CALIBRATIONS:
        return None
    channel, kind = name.rsplit("_", 1)
    return channel, kind


_KINEMATIC = ("u", "v", "w", "p", "q", "r", "q0", "q1", "q2", "q3", "z")
_GM = tuple(n for g in GM_QUANTITIES for n in (g, f"{g}_dot", f"{g}_ddot"))
_GYRO = ("b_p", "b_q", "b_r")


@dataclass(frozen=True)
class StateLayout:
    """Named slices of an EBM state vector.

    Parameters
    ----------
    vanes : tuple of str
        Air-data vane names in the order of their calibration states.
    extra : tuple of str
        Names of states appended by an augmented model (after the calibrations).
    sensor_cal : tuple of str
        Further calibration states (:data:`SENSOR_CALIBRATIONS`), after the vanes' and before ``extra``.
    """

    vanes: tuple[str, ...] = PAPER_VANES
    extra: tuple[str, ...] = ()
    sensor_cal: tuple[str, ...] = ()
    names: tuple[str, ...] = field(init=False)
    _index: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if len(set(self.vanes)) != len(self.vanes):
            raise ValueError(f"duplicate vane names in {self.vanes}")
        unknown = [c for c in self.sensor_cal if c not in SENSOR_CALIBRATIONS]
        if unknown:
            raise ValueError(f"unknown sensor calibrations {unknown} (known: {', '.join(SENSOR_CALIBRATIONS)})")
        # in the fixed order of SENSOR_CALIBRATIONS, whatever order they were asked in
        object.__setattr__(self, "sensor_cal", tuple(c for c in SENSOR_CALIBRATIONS if c in self.sensor_cal))
        cal = tuple(n for v in self.vanes for n in (f"{v}_scale", f"{v}_bias"))
        names = _KINEMATIC + _GM + _GYRO + cal + self.sensor_cal + tuple(self.extra)
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"duplicate state names: {dup}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(names)})

    # --- fixed blocks -------------------------------------------------
    VEL = slice(0, 3)  #: u, v, w  [m/s]  body velocity relative to the air mass
    RATES = slice(3, 6)  #: p, q, r  [rad/s]
    KINETIC = slice(0, 6)  #: u..r
    QUAT = slice(6, 10)  #: q0..q3  scalar-first attitude quaternion
    ZPOS = 10  #: z  [m]  down position (altitude h = -z); not the force Z
    GM = slice(11, 29)  #: the six (value, rate, acceleration) Gauss-Markov blocks
    FM = slice(11, 29, 3)  #: X, Y, Z, L, M, N values (every third GM state)
    FORCES = slice(11, 20, 3)  #: X, Y, Z  [m/s^2]  specific aerodynamic forces
    MOMENTS = slice(20, 29, 3)  #: L, M, N  [rad/s^2]  specific moments (ERRATA Eq. 2)
    GYRO_BIAS = slice(29, 32)  #: b_p, b_q, b_r  [rad/s]
    # single fixed states, for Jacobian entries
    IU, IV, IW, IP, IQ, IR = 0, 1, 2, 3, 4, 5  #: u v w p q r
    IQ0, IQ1, IQ2, IQ3 = 6, 7, 8, 9  #: q0 q1 q2 q3
    IX, IY, IZ, IL, IM, IN = 11, 14, 17, 20, 23, 26  #: values of the Gauss-Markov blocks X..N

    @property
    def n(self) -> int:
        """Length of the state vector."""
        return len(self.names)

    @property
    def VANE_CAL(self) -> slice:
        """Scale factors and biases of all vanes, interleaved per vane."""
        return slice(32, 32 + 2 * len(self.vanes))

    @property
    def SENSOR_CAL(self) -> slice:
        """The further sensor calibrations (:data:`SENSOR_CALIBRATIONS` the layout carries)."""
        start = 32 + 2 * len(self.vanes)
        return slice(start, start + len(self.sensor_cal))

    @property
    def CAL(self) -> slice:
        """All random-constant calibration states (gyro biases, vane and further sensor calibrations), Eq. (7)."""
        return slice(29, 32 + 2 * len(self.vanes) + len(self.sensor_cal))

    @property
    def EXTRA(self) -> slice:
        """States appended by an augmented model."""
        start = 32 + 2 * len(self.vanes) + len(self.sensor_cal)
        return slice(start, start + len(self.extra))

    def calibration_of(self, channel: str, kind: str) -> int:
        """Index of the further calibration ``<channel>_<kind>`` (kind 'bias' or 'scale'), or -1 without one."""
        return self._index.get(f"{channel}_{kind}", -1) if f"{channel}_{kind}" in self.sensor_cal else -1

    def gm_block(self, quantity: str) -> slice:
        """Slice of the (value, first, second derivative) block of ``quantity`` in X..N."""
        k = GM_QUANTITIES.index(quantity)
        return slice(11 + 3 * k, 14 + 3 * k)

    def vane_scale(self, vane: str) -> int:
        """Index of the scale-factor state of ``vane``."""
        return self.index(f"{vane}_scale")

    def vane_bias(self, vane: str) -> int:
        """Index of the bias state of ``vane``."""
        return self.index(f"{vane}_bias")

    def index(self, name: str) -> int:
        """Index of the state called ``name``."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no state named '{name}' (states: {', '.join(self.names)})") from None

    def extend(self, names) -> "StateLayout":
        """A layout with ``names`` appended (augmented model)."""
        return StateLayout(vanes=self.vanes, extra=tuple(self.extra) + tuple(names), sensor_cal=self.sensor_cal)


#: The paper's 38-state layout.
S = StateLayout()


@dataclass(frozen=True)
class TruthLayout:
    """State layout of the flight-test truth simulator (:mod:`ebm.flighttest`).

    ``u v w p q r q0 q1 q2 q3 north east down``, then one actuator position per
    control (``act_<control>``), then the states of concealed effects
    (``<effect>.<state>``).  Not an estimation state: the truth carries
    position and control surfaces, and no Gauss-Markov or calibration states.
    """

    controls: tuple[str, ...] = ("de", "da", "dr")
    extra: tuple[str, ...] = ()
    names: tuple[str, ...] = field(init=False)

    VEL = slice(0, 3)  #: u, v, w  [m/s]
    RATES = slice(3, 6)  #: p, q, r  [rad/s]
    QUAT = slice(6, 10)  #: q0..q3 (frames.py convention)
    POS = slice(10, 13)  #: north, east, down  [m]
    IDOWN = 12

    def __post_init__(self):
        names = ("u", "v", "w", "p", "q", "r", "q0", "q1", "q2", "q3", "north", "east", "down")
        names += tuple(f"act_{c}" for c in self.controls) + tuple(self.extra)
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate truth state names in {names}")
        object.__setattr__(self, "names", names)

    @property
    def n(self) -> int:
        return len(self.names)

    @property
    def ACT(self) -> slice:
        """Actuator positions, one per control [rad]."""
        return slice(13, 13 + len(self.controls))

    @property
    def EXTRA(self) -> slice:
        """Effect states."""
        return slice(13 + len(self.controls), self.n)

    def control_index(self, control: str) -> int:
        """Index of the actuator state of ``control``."""
        return 13 + self.controls.index(control)


def state_unit(name: str) -> str:
    """SI unit of an estimation state, by name (``'-'`` for the quaternion, scale factors and unknown augmented states)."""
    base = {"u": "m/s", "v": "m/s", "w": "m/s", "p": "rad/s", "q": "rad/s", "r": "rad/s", "z": "m",
            "q0": "-", "q1": "-", "q2": "-", "q3": "-", "b_p": "rad/s", "b_q": "rad/s", "b_r": "rad/s"}
    if name in base:
        return base[name]
    for qty in GM_QUANTITIES:
        for suffix, power in (("", 2), ("_dot", 3), ("_ddot", 4)):
            if name == qty + suffix:
                return ("m" if qty in FORCE_QUANTITIES else "rad") + f"/s^{power}"
    cal = sensor_calibration(name)
    if cal is not None:
        return "-" if cal[1] == "scale" else _SENSOR_CAL_UNIT[cal[0]]
    if name.endswith("_scale"):
        return "-"
    if name.endswith("_bias"):
        return "rad"
    return "-"
