"""State layout of the EBM estimation model: the only module that knows indices.

The paper's state vector (ERRATA.md, "State vector") is, 0-based here::

    u v w p q r              kinetic states                    S.VEL, S.RATES
    q0 q1 q2 q3              attitude quaternion (frames.py)   S.QUAT
    z                        NED down position [m], h = -z     S.ZPOS
    X X_dot X_ddot ... N N_ddot   six 3rd-order Gauss-Markov blocks, Eq. (6)   S.GM
    b_p b_q b_r              rate-gyro biases, Eq. (11)         S.GYRO_BIAS
    <vane>_scale <vane>_bias per air-data vane, Eqs. (14), (16)  S.VANE_CAL

With the paper's three vanes (``alpha_r``, ``alpha_l``, ``beta_r``) this is the
38-state vector; a log with other vanes gets ``32 + 2 * n_vanes`` states.
Augmented models append named states with :meth:`StateLayout.extend`.

Write ``x[..., S.QUAT]``, never ``x[6:10]``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["StateLayout", "TruthLayout", "S", "GM_QUANTITIES", "PAPER_VANES", "FORCE_QUANTITIES", "MOMENT_QUANTITIES", "state_unit"]

#: The six specific forces and moments modelled as Gauss-Markov processes (Eq. 6).
GM_QUANTITIES: tuple[str, ...] = ("X", "Y", "Z", "L", "M", "N")
FORCE_QUANTITIES: tuple[str, ...] = ("X", "Y", "Z")
MOMENT_QUANTITIES: tuple[str, ...] = ("L", "M", "N")
#: The paper's vanes: right-wing and left-wing alpha, right-wing beta.
PAPER_VANES: tuple[str, ...] = ("alpha_r", "alpha_l", "beta_r")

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
    """

    vanes: tuple[str, ...] = PAPER_VANES
    extra: tuple[str, ...] = ()
    names: tuple[str, ...] = field(init=False)
    _index: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if len(set(self.vanes)) != len(self.vanes):
            raise ValueError(f"duplicate vane names in {self.vanes}")
        cal = tuple(n for v in self.vanes for n in (f"{v}_scale", f"{v}_bias"))
        names = _KINEMATIC + _GM + _GYRO + cal + tuple(self.extra)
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
    def CAL(self) -> slice:
        """All random-constant calibration states (gyro biases and vane calibrations), Eq. (7)."""
        return slice(29, 32 + 2 * len(self.vanes))

    @property
    def EXTRA(self) -> slice:
        """States appended by an augmented model."""
        start = 32 + 2 * len(self.vanes)
        return slice(start, start + len(self.extra))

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
        return StateLayout(vanes=self.vanes, extra=tuple(self.extra) + tuple(names))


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
    if name.endswith("_scale"):
        return "-"
    if name.endswith("_bias"):
        return "rad"
    return "-"
