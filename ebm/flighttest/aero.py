"""Nonlinear truth aerodynamics through stall and post-stall (reference/aircraft.md, section 3).

A Kirchhoff/Goman-Khrabrov flow-separation model: the separation variable
``x`` (1 attached, 0 separated) follows its static curve
``x0 = 1/2 [1 - tanh(a1 (alpha - alpha*))]``; in the default truth the flow
is quasi-steady, ``x = x0(alpha, beta)`` without lag (the lag is a concealed
effect, :mod:`ebm.flighttest.effects`).  With ``q_hat = q c / 2V``,
``p_hat = p b / 2V``, ``r_hat = r b / 2V``, ``alpha_dot_hat = alpha_dot c / 2V``::

    CL = CL_alpha ((1 + sqrt x)/2)^2 (alpha - alpha0) + CL_q q_hat + CL_de eta_e de
    CD = CD0 + k CL^2 + Kd (1 - x) sin^2 alpha + CD_beta2 beta^2
    Cm = Cm0 + Cm_alpha alpha + Cm_q eta_q q_hat + Cm_alphadot alpha_dot_hat
         + Cm_de eta_e de + dCm_sep (1 - x) + Cm_beta2 beta^2
    eta_e = [1 - 0.3 (1 - x)] T(alpha),   eta_q = [1 - 0.5 (1 - x)] T(alpha)
    T(alpha) = 1 - k_ts (1 + tanh(a_ts (alpha - alpha_ts))) / 2     (tail in the wing wake)

Lateral-directional derivatives from strip theory on the static curves
(``f = (1 + 3 lambda)/(1 + lambda)``, taper ``lambda``)::

    Cl_p = -(f/12)(dCL_s/dalpha + CD_s)   (positive part halved: the autorotation band)
    Cl_r = (f/6) CL_s       Cn_p = -(f/12)(CL_s - dCD_s/dalpha)
    Cn_r = -(f/6) CD_s + Cn_r_tail        (each plus an offset, zero for the 2-32)
    Cn_beta = Cn_beta0 [1 - 0.5 (1 - x)]     Cl_da = Cl_da0 [1 - 0.6 (1 - x)]
    Cl_beta = Cl_beta0 [1 + Cl_beta_sep (1 - x)]   CY_beta = CY_beta0 [1 - CY_beta_sep (1 - x)]

The roll-damping term saturates with ``p_hat`` so that a positive post-stall
``Cl_p`` drives a bounded autorotation instead of an exponential one::

    Cl_p-term = Cl_p0 p_hat + (Cl_p(alpha) - Cl_p0) p_sat tanh(p_hat / p_sat)

Its slope at ``p_hat = 0`` is ``Cl_p(alpha)``.

Axes and signs: CL, CD and the side force CC are wind-axis (CD along -V,
CC along y_w, CL along -z_w); ``CX CY CZ`` are body-axis and ``Cl Cm Cn`` are
body-axis moments about the aircraft's ``aero_reference``.  Controls follow
DESIGN.md: de trailing edge down, da right aileron down (rolls left, so
``Cl_da < 0``, adverse yaw ``Cn_da > 0``), dr trailing edge left (``CY_dr > 0``,
``Cn_dr < 0``).  reference/aircraft.md quotes Cl_da0 = +0.20, Cn_da = -0.015 in
the opposite aileron convention; both signs are flipped here.

Departures from reference/aircraft.md, each to keep the truth explicit and
the paper's trends visible: CL_alphadot = 0 (keeps the equations of motion
explicit; its lift, below 0.01 in CL, is absorbed in CL_q), the tail-stall
factor T (the paper's Cm_q and Cm_de "drop near 18 deg"), mild beta effects
(stall angle rising with sideslip, drag and pitch-up with beta^2, both
reported in the paper), the p_hat saturation of the roll damping.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from math import radians

import numpy as np

from ..coefficients import wind_to_body

__all__ = ["SeparatedFlowAero", "AeroCoefficients", "schweizer_2_32_aero", "navion_aero", "TRUTH_AERO", "wind_to_body"]


@dataclass(frozen=True)
class SeparatedFlowAero:
    """Parameters of the truth aerodynamic model (per rad; angles in rad).

    Defaults are the Schweizer 2-32 values of reference/aircraft.md (estimated there).
    """

    # lift
    CL_alpha: float = 5.5  # [1/rad] Helmbold/DATCOM, A = 18.05, kappa = 0.95 -> 5.37, + tail
    alpha0: float = radians(-3.0)  # zero-lift angle, cambered sections (CL0 = 0.29)
    a1: float = 15.0  # [1/rad] separation steepness, tuned for CLmax ~ 1.33 (Vs 48 mph)
    alpha_star: float = radians(15.0)  # separation break point, tuned
    alpha_star_beta2: float = 0.59  # [rad/rad^2] break point rises with beta^2: +3 deg at 17 deg (paper, Fig. 2)
    CL_q: float = 3.8
    CL_de: float = 0.36
    # drag
    CD0: float = 0.0104
    k_induced: float = 0.0207  # e = 0.85 at A = 18.05
    Kd_sep: float = 1.8  # separated-flow drag
    CD_beta2: float = 0.15  # drag rising with sideslip (paper, Fig. 3)
    # pitch (about the aero reference)
    Cm0: float = 0.05
    Cm_alpha: float = -0.66
    Cm_q: float = -15.0
    Cm_alphadot: float = -4.5
    Cm_de: float = -1.6
    dCm_sep: float = -0.10  # nose-down break at stall
    Cm_beta2: float = 0.10  # mild pitch-up at high sideslip (paper, Fig. 4)
    eta_e_sep: float = 0.3  # elevator effectiveness lost with separation
    eta_q_sep: float = 0.5  # pitch damping lost with separation
    tail_stall: float = 0.3  # extra loss of Cm_q, Cm_de when the tail enters the wake
    alpha_tail_stall: float = radians(18.0)
    a_tail_stall: float = 25.0  # [1/rad]
    # lateral-directional
    taper: float = 0.45
    CY_beta: float = -0.30
    CY_beta_sep: float = 0.3  # side force reduced at high alpha (paper, Fig. 6)
    CY_dr: float = 0.10
    Cl_beta: float = -0.065  # 3.5 deg dihedral
    Cl_beta_sep: float = 1.0  # dihedral effect strong post-stall (paper, Fig. 7)
    Cl_da: float = -0.20  # DESIGN.md sign: right aileron down rolls left
    Cl_da_sep: float = 0.6
    Cl_dr: float = 0.003
    Cl_p_positive_scale: float = 0.5  # tempers the strip-theory autorotation peak (+0.65 -> +0.33)
    p_hat_sat: float = 0.1  # roll-damping saturation: the autorotation band spans |p_hat| < ~0.1
    Cn_beta: float = 0.045
    Cn_beta_sep: float = 0.5
    Cn_da: float = 0.015  # adverse yaw in the DESIGN.md aileron sign
    Cn_dr: float = -0.035
    Cn_r_tail: float = -0.03
    # additive corrections to the strip-theory rate derivatives (zero for the 2-32; used to match
    # published attached-flow values, e.g. the Navion's)
    Cl_p_offset: float = 0.0
    Cl_r_offset: float = 0.0
    Cn_p_offset: float = 0.0
    Cn_r_offset: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "SeparatedFlowAero":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown aerodynamic parameters: {', '.join(sorted(unknown))}")
        return cls(**d)

    def with_params(self, **kw) -> "SeparatedFlowAero":
        return replace(self, **kw)

    # --- static separation and static curves --------------------------------

    def alpha_break(self, beta) -> np.ndarray:
        """Separation break angle alpha* [rad] at sideslip ``beta``."""
        return self.alpha_star + self.alpha_star_beta2 * np.square(beta)

    def separation_static(self, alpha, beta=0.0) -> np.ndarray:
        """Static separation ``x0(alpha, beta)`` in [0, 1]."""
        return 0.5 * (1.0 - np.tanh(self.a1 * (alpha - self.alpha_break(beta))))

    def _static_curves(self, alpha, beta):
        """CL_s, dCL_s/dalpha, CD_s, dCD_s/dalpha of the static curves (x = x0)."""
        x0 = self.separation_static(alpha, beta)
        sx = np.sqrt(x0)
        shape = 0.25 * (1.0 + sx) ** 2
        dx0 = -2.0 * self.a1 * x0 * (1.0 - x0)
        # d/dalpha of ((1 + sqrt x)/2)^2 = (1 + sqrt x)/2 * dx/(2 sqrt x) = (1 + sqrt x)/4 * (-2 a1 sqrt x (1 - x))
        dshape = 0.5 * (1.0 + sx) * (-self.a1 * sx * (1.0 - x0))
        CL = self.CL_alpha * shape * (alpha - self.alpha0)
        dCL = self.CL_alpha * (shape + dshape * (alpha - self.alpha0))
        s2 = np.sin(alpha) ** 2
        CD = self.CD0 + self.k_induced * CL**2 + self.Kd_sep * (1.0 - x0) * s2
        dCD = 2.0 * self.k_induced * CL * dCL + self.Kd_sep * (-dx0 * s2 + (1.0 - x0) * np.sin(2.0 * alpha))
        return CL, dCL, CD, dCD, x0

    def _tail_factor(self, alpha):
        return 1.0 - self.tail_stall * 0.5 * (1.0 + np.tanh(self.a_tail_stall * (alpha - self.alpha_tail_stall)))

    @property
    def taper_factor(self) -> float:
        """Strip-theory spanwise factor ``f = (1 + 3 lambda) / (1 + lambda)``."""
        return (1.0 + 3.0 * self.taper) / (1.0 + self.taper)

    def lateral_derivatives(self, alpha, beta=0.0) -> dict:
        """Rate derivatives at ``alpha`` from the static curves: Cl_p (slope at p_hat = 0), Cl_r, Cn_p, Cn_r."""
        return self._rate_derivatives(*self._static_curves(alpha, beta)[:4])

    def _rate_derivatives(self, CL, dCL, CD, dCD) -> dict:
        f = self.taper_factor
        clp = -(f / 12.0) * (dCL + CD)
        clp = np.where(clp > 0.0, self.Cl_p_positive_scale * clp, clp) + self.Cl_p_offset
        return {
            "Cl_p": clp,
            "Cl_r": (f / 6.0) * CL + self.Cl_r_offset,
            "Cn_p": -(f / 12.0) * (CL - dCD) + self.Cn_p_offset,
            "Cn_r": -(f / 6.0) * CD + self.Cn_r_tail + self.Cn_r_offset,
        }

    @property
    def Cl_p0(self) -> float:
        """Attached-flow roll damping (strip theory at alpha = alpha0, with the offset)."""
        return -(self.taper_factor / 12.0) * (self.CL_alpha + self.CD0) + self.Cl_p_offset

    # --- the model -----------------------------------------------------------

    def coefficients(
        self, alpha, beta, p_hat, q_hat, r_hat, alpha_dot_hat, de, da, dr, x=None
    ) -> "AeroCoefficients":
        """All coefficients at one or many points (arrays broadcast).

        Parameters
        ----------
        alpha, beta : [rad]  beta = asin(v/V)
        p_hat, q_hat, r_hat, alpha_dot_hat : dimensionless rates
        de, da, dr : [rad]  control deflections
        x : separation state in [0, 1]; ``None`` for quasi-steady ``x0(alpha, beta)``
        """
        CL_s, dCL_s, CD_s, dCD_s, x0 = self._static_curves(alpha, beta)
        x = x0 if x is None else np.clip(x, 0.0, 1.0)
        sep = 1.0 - x
        tail = self._tail_factor(alpha)
        eta_e = (1.0 - self.eta_e_sep * sep) * tail
        eta_q = (1.0 - self.eta_q_sep * sep) * tail
        b2 = np.square(beta)
        CL = self.CL_alpha * 0.25 * (1.0 + np.sqrt(x)) ** 2 * (alpha - self.alpha0) + self.CL_q * q_hat + self.CL_de * eta_e * de
        CD = self.CD0 + self.k_induced * CL**2 + self.Kd_sep * sep * np.sin(alpha) ** 2 + self.CD_beta2 * b2
        CC = self.CY_beta * (1.0 - self.CY_beta_sep * sep) * beta + self.CY_dr * dr
        Cm = (
            self.Cm0 + self.Cm_alpha * alpha + self.Cm_q * eta_q * q_hat + self.Cm_alphadot * alpha_dot_hat
            + self.Cm_de * eta_e * de + self.dCm_sep * sep + self.Cm_beta2 * b2
        )
        rd = self._rate_derivatives(CL_s, dCL_s, CD_s, dCD_s)
        clp0 = self.Cl_p0
        roll_damping = clp0 * p_hat + (rd["Cl_p"] - clp0) * self.p_hat_sat * np.tanh(p_hat / self.p_hat_sat)
        Cl = (
            self.Cl_beta * (1.0 + self.Cl_beta_sep * sep) * beta + roll_damping + rd["Cl_r"] * r_hat
            + self.Cl_da * (1.0 - self.Cl_da_sep * sep) * da + self.Cl_dr * dr
        )
        Cn = (
            self.Cn_beta * (1.0 - self.Cn_beta_sep * sep) * beta + rd["Cn_p"] * p_hat + rd["Cn_r"] * r_hat
            + self.Cn_da * da + self.Cn_dr * dr
        )
        return AeroCoefficients(CL=CL, CD=CD, CC=CC, Cl=Cl, Cm=Cm, Cn=Cn, x=x, alpha=alpha, beta=beta)


@dataclass(frozen=True)
class AeroCoefficients:
    """Coefficients of the truth model: wind-axis CL CD CC, body moments Cl Cm Cn, separation x.

    ``body_forces`` gives the body-axis CX, CY, CZ.
    """

    CL: np.ndarray
    CD: np.ndarray
    CC: np.ndarray
    Cl: np.ndarray
    Cm: np.ndarray
    Cn: np.ndarray
    x: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray

    @property
    def body_forces(self):
        """(CX, CY, CZ) body-axis force coefficients."""
        return wind_to_body(self.CL, self.CD, self.CC, self.alpha, self.beta)


def schweizer_2_32_aero() -> SeparatedFlowAero:
    """The Schweizer 2-32 truth (reference/aircraft.md section 3; all values estimated there)."""
    return SeparatedFlowAero()


def navion_aero() -> SeparatedFlowAero:
    """A Navion truth: Nelson's (Teper 1969) linear derivatives on the same separation structure.

    Polar fitted to CD0 = 0.05, CD_alpha = 0.33 at CL = 0.41; the stall parameters
    are the 2-32's (the Navion data are linear only).  The strip-theory rate
    derivatives get offsets so that at the reference condition (CL = 0.41) they
    equal Nelson's Cl_p -0.41, Cl_r 0.107, Cn_p -0.0575, Cn_r -0.125.  Nelson's
    +da rolls left, as DESIGN.md's does, so Cl_da = -0.134 stands; Cn_da is taken
    adverse (+0.0035), the sign LaRCsim's dimensional pair (L_da > 0, N_da < 0) implies.
    """
    k = 0.33 / (2.0 * 0.41 * 4.44)
    base = SeparatedFlowAero(
        CL_alpha=4.44, alpha0=-0.41 / 4.44, CL_q=3.8, CL_de=0.355,
        CD0=0.05 - k * 0.41**2, k_induced=k,
        Cm0=0.0, Cm_alpha=-0.683, Cm_q=-9.96, Cm_alphadot=-4.36, Cm_de=-0.923,
        Cm_beta2=0.0, alpha_star_beta2=0.0,
        CY_beta=-0.564, CY_dr=0.157, Cl_beta=-0.074, Cl_da=-0.134, Cl_dr=0.0107,
        Cn_beta=0.071, Cn_da=0.0035, Cn_dr=-0.072, Cn_r_tail=0.0, taper=0.54,
    )
    strip = base.lateral_derivatives(0.0)  # alpha = 0 is CL = 0.41 here
    return replace(
        base,
        Cl_p_offset=-0.41 - float(strip["Cl_p"]), Cl_r_offset=0.107 - float(strip["Cl_r"]),
        Cn_p_offset=-0.0575 - float(strip["Cn_p"]), Cn_r_offset=-0.125 - float(strip["Cn_r"]),
    )


#: Truth aerodynamic models by name (``--aero NAME``); the default follows the aircraft.
TRUTH_AERO = {"schweizer-2-32": schweizer_2_32_aero, "navion": navion_aero}
