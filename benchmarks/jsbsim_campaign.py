"""A flight-test campaign of JSBSim's Schweizer SGS 2-33, written as ordinary Maneuver logs (an independent truth).

    .venv/bin/python benchmarks/jsbsim_campaign.py --out DIR [--seed 0] [--loading balanced]
                     [--aircraft-root DIR] [--model sgs233] [--maneuvers 01,12] [--seconds 10] ...

Everything ebm has been proven on so far was flown by ebm's own simulator, whose aerodynamics have
exactly the model structure the method fits.  Here the aircraft is JSBSim's own ``aircraft/sgs233``
(as installed by the ``jsbsim`` package and read from there, never copied), flown by JSBSim's own
equations of motion (rotating WGS84 earth, its own integrators, its US 1976 atmosphere) at
``rate_hz`` (120 Hz) through a campaign like ebm's default one, and logged at 20 Hz by
instruments modelled from JSBSim's states.  The truth is JSBSim's aerodynamics: the forces and
moments JSBSim computes, never a re-implementation of its tables.

Output folder (:func:`write_campaign`)::

    logs/<maneuver>.csv    Maneuver log v1 (ebm.io.write_maneuver_log): what a user would upload
    truth/<maneuver>.csv   per logged sample: JSBSim's state, flight condition and its true
                           aerodynamic coefficients at that instant (not part of the log)
    aircraft.json          Aircraft file v1 from JSBSim's mass properties and metrics, with notes
    truth.json             the campaign: maneuvers, seeds, trims, sensor settings, loading,
                           control mapping, JSBSim version, alpha/beta coverage, Table-1 counts

The campaign (:func:`campaign_plans`, 15 maneuvers of 26-54 s, a 2 s trim segment first,
``# trim_seconds: 2``): elevator doublets and 3-2-1-1s and elevator pumping at several trim speeds
(1.15 to 2.3 times the stall speed), aileron and rudder doublets, aileron and rudder pumped against
each other at the Dutch-roll frequency and independently at a slow speed, steady-heading sideslips
at rudder settings of 7, 14 and 20 deg either way, two quasi-steady stalls (one wings level to about
20 deg, one at 14-20 deg with rudder steps and cross-controlled pumping), a dynamic (accelerated, n
about 1.7) stall with two rapid pulls to full up elevator, and a deep stall (17-23 deg, to about 30)
with random lateral inputs.  The stalls are flown on an angle-of-attack command (elevator), as a test
pilot holds the stall, and handed back to a pitch-attitude hold for the recovery.  JSBSim's sgs233
cannot hold much sideslip: full rudder (20 deg) trims about 6 deg (Cn_beta = 0.12 against
Cn_dr = -0.03, with the aileron holding the wings), so |beta| beyond that (to about 9 deg) comes from
the cross-controlled pumping.  Every maneuver also carries small
independent multisine inputs on its other axes (:data:`SECONDARY_DEG`, a test pilot's "random" inputs,
as in ebm's own campaign): without them the subspaces that only lateral maneuvers fill hold no elevator
excitation (and the elevator maneuvers none in roll and yaw), and a local regression there cannot
separate the derivatives from the trim.  Trim speeds are multiples of the
stall speed of the loaded aircraft at the campaign altitude.  Trim is our own: JSBSim's trim does not
converge for an aircraft without a throttle ("udot doesn't appear to be trimmable"), so
:func:`trim_glide` solves JSBSim's own udot = wdot = qdot = 0 (read after ``run_ic``) for alpha,
elevator and flight-path angle of a wings-level glide.  The pilot (:class:`PilotGains`) flies the
time-scheduled control inputs open loop and, where the maneuver asks, holds pitch attitude
(elevator), bank or heading (aileron) and zero sideslip (rudder), its gains scaled by the trim's over
the current dynamic pressure.

Loading (:data:`LOADINGS`).  With the XML's two 180-lbf occupants at their seats (43 and 85 in), the
centre of mass lies 14.6 in ahead of the aerodynamic reference point (AERORP, 103.2 in): with the
XML's Cm = -0.4 alpha - 0.6 de about AERORP, full up elevator (-0.3 rad) trims only alpha = 4 deg
and no stall can be reached ("as-installed").  The default "balanced" loading keeps both occupants'
weight and their y, z but puts them at the AERORP station (``inertia/pointmass-location-X-inches``),
so the centre of mass lies at the AERORP station; "empty" sets their weight to zero.

Controls (DESIGN.md: de positive trailing edge down, da positive right aileron down, dr positive
trailing edge left), from JSBSim's FCS outputs (:data:`CONTROLS`): ``de = fcs/elevator-pos-rad``
(Cmde = -0.6, CLde = +0.2: positive is trailing edge down); ``da = -fcs/left-aileron-pos-rad``
(the XML's rolling and yawing moments use the left aileron: Clda = +0.07 per rad of
left-aileron-pos, so a positive left-aileron position rolls right, i.e. is left aileron down; its
right aileron is ``-fcs/roll-trim-sum``, so ``da`` equals ``fcs/right-aileron-pos-rad``);
``dr = fcs/rudder-pos-rad`` (Cndr = -0.03: positive yaws the nose left, trailing edge left).  The
surfaces are driven through ``fcs/elevator-cmd-norm``, ``fcs/aileron-cmd-norm`` and
``fcs/rudder-cmd-norm``: the sgs233's FCS is a summer and an ``aerosurface_scale`` per axis with no
actuator, so a command gives its surface position in the same frame (setting ``fcs/*-pos-rad``
directly is overwritten by the FCS).  :class:`JSBSimAircraft` maps project values to commands by
probing the FCS and checks every position it sets.

Sensors (:class:`SensorSettings`), computed per JSBSim frame from these properties (ft, lbf,
slug converted to SI) and then, like ebm's own campaign (``ebm.flighttest.sensors``), passed through
the same 2nd-order Bessel presampling filter (6.5 Hz, ``presample_filter``), sampled at 20 Hz, given
seeded Gaussian noise and optionally quantised to 12 bits over the same channel ranges:

* accelerometers ``ax ay az``: specific force at ``r_a`` from the centre of mass,
  ``f + omega_dot x r_a + omega x (omega x r_a)`` with ``f = forces/fb{x,y,z}-total-lbs /
  inertia/mass-slugs`` (every non-gravitational force), ``omega = velocities/{p,q,r}i-rad_sec`` and
  ``omega_dot = accelerations/{p,q,r}idot-rad_sec2`` (inertial).  JSBSim's own
  ``accelerations/a-pilot-*-ft_sec2`` is the same formula at its EYEPOINT (a read-only property, so
  it cannot be moved to ``r_a``) but mixes frames: it takes the force and angular acceleration of the
  previous frame with the rates of the current one (the test checks both to 1e-9);
* rate gyros ``p q r``: ``velocities/{p,q,r}i-rad_sec`` (inertial: the earth's rotation, 7.3e-5
  rad/s, is in them, as in a real gyro) plus a constant bias per maneuver;
* airspeed ``V``: ``|v_air + omega_air x r_probe|`` with ``v_air = velocities/{u,v,w}-aero-fps``
  and ``omega_air = velocities/{p,q,r}-aero-rad_sec`` (still air: no wind, no turbulence);
* vanes ``alpha_<id>`` = atan2(w1, u1), ``beta_<id>`` = atan2(v1, u1) of the local air-relative
  velocity ``(u1, v1, w1) = v_air + omega_air x r_vane``, times ``1 + scale`` (default 0), plus a
  constant bias per maneuver;
* altimeter ``h``: ``atmosphere/pressure-altitude`` (pressure altitude);
* attitude ``phi theta psi``: ``attitude/{phi,theta,psi}-rad`` (filtered as a quaternion);
* controls ``de da dr`` as above, with 0.05 deg of transducer noise.

Truth (:func:`truth_coefficients`, :meth:`JSBSimAircraft.coefficients`): JSBSim is set to each point
(``ic/u,v,w-fps`` from alpha, beta = asin(v/V), V; ``ic/p,q,r-rad_sec`` from the dimensionless
rates; the surfaces through the FCS), ``run_ic`` evaluates its aerodynamics, and
``forces/fb{x,y,z}-aero-lbs`` and ``moments/{l,m,n}-aero-lbsft`` are read.  JSBSim reports the
aerodynamic moments about the centre of mass (``r_rp x F + M_MRC``); they are transferred to the
Aircraft file's ``aero_reference`` (AERORP in ebm's body axes) as ebm's model defines them
(``ebm.dynamics.coefficients_from_specific``: ``M_ref = M_cg - r_ref x F``) and normalised with
JSBSim's ``aero/qbar-psf`` and ``metrics/Sw-sqft``, ``bw-ft``, ``cbarw-ft``; CL and CD through
``ebm.coefficients.body_to_wind``.  The alpha-dot terms cannot be set this way (JSBSim derives
``aero/alphadot-rad_sec`` from the previous frame's accelerations): every function of the XML's
moment axes that uses it is subtracted (its value is a property) and added back from the XML as
its product of constants times ``alpha_dot_hat = alpha_dot c / 2V`` (for sgs233: Cmadot = -12).
The per-sample truth in ``truth/`` holds JSBSim's coefficients from its forces and moments at that
frame, alpha-dot term included (``Cm_alphadot_part`` says how much of Cm it is).  In flight JSBSim's
induced drag (the XML's CDi = 0.05 ``aero/cl-squared``) takes the lift of the previous frame, in
``run_ic`` that of the point itself, so the per-sample CD differs from :func:`truth_coefficients` at
the logged state by 0.05 (CL_previous^2 - CL^2): about 1e-5 in gentle flight, up to 2e-3 in the
dynamic stall (``cl_squared`` in the truth files is JSBSim's value; the test checks the difference).
"""
from __future__ import annotations

import argparse
import hashlib
import shutil
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from math import radians
from pathlib import Path

import numpy as np
from scipy.optimize import fsolve

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:
    sys.path.insert(0, str(HERE.parent))

from ebm.aircraft import Aircraft, aircraft_from_dict  # noqa: E402
from ebm.coefficients import body_to_wind  # noqa: E402
from ebm.flighttest.sensors import DEFAULT_RANGES, channel_kind, presample_filter  # noqa: E402
from ebm.frames import euler_from_quat, quat_from_euler, quat_normalize  # noqa: E402
from ebm.io import write_aircraft, write_json, write_maneuver_log, write_table  # noqa: E402
from ebm.maneuver import Maneuver  # noqa: E402
from ebm.subspaces import SubspaceGrid  # noqa: E402
from ebm.units import FT, G0, LBF, SLUG  # noqa: E402

__all__ = [
    "CampaignError", "Loading", "LOADINGS", "VaneSpec", "SensorSettings", "PilotGains", "ManeuverPlan",
    "JSBSimAircraft", "Trim", "FlownManeuver", "JSBSimCampaign", "CONTROLS", "campaign_plans",
    "shortened", "trim_glide", "fly", "fly_campaign", "write_campaign", "aircraft_file", "truth_coefficients", "sensor_signals",
    "TRUTH_INPUTS", "COEFFICIENT_NAMES", "main",
]

IN = 0.0254  # [m]
LBF_FT = LBF * FT  # [N m]
SLUG_FT2 = SLUG * FT * FT  # [kg m^2]
SLUG_FT3 = SLUG / FT**3  # [kg/m^3]
PSF = LBF / FT**2  # [Pa]
_DEG = np.pi / 180.0

#: Campaign altitude [m] at which the trim speeds are scaled to the stall speed.
CAMPAIGN_ALTITUDE = 2000.0
#: The inputs of :func:`truth_coefficients` (rates dimensionless, angles and controls in rad).
TRUTH_INPUTS: tuple[str, ...] = ("alpha", "beta", "p_hat", "q_hat", "r_hat", "de", "da", "dr")
#: What :func:`truth_coefficients` returns.
COEFFICIENT_NAMES: tuple[str, ...] = ("CX", "CY", "CZ", "Cl", "Cm", "Cn", "CL", "CD")


class CampaignError(RuntimeError):
    """The campaign cannot be flown as asked (no trim, a surface beyond its travel, an XML it cannot read)."""


# ---------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class Loading:
    """How the XML's point masses are loaded: ``None`` entries keep the XML's value.

    ``weights_lbf`` and ``x_in`` (structural frame, inches; ``"AERORP"``: the aerodynamic reference
    point's station) per point mass, in the XML's order.
    """

    name: str
    description: str
    weights_lbf: tuple[float | None, ...] = ()
    x_in: tuple[float | str | None, ...] = ()


#: Named loadings (module docstring): "balanced" (default), "as-installed", "empty".
LOADINGS: Mapping[str, Loading] = {
    "balanced": Loading("balanced", "the XML's occupants (weight, y, z kept) moved to the AERORP x station, "
                        "so the centre of mass lies at the AERORP station", x_in=("AERORP", "AERORP")),
    "as-installed": Loading("as-installed", "the XML's point masses as written (two 180-lbf occupants at 43 and 85 in): "
                            "centre of mass 14.6 in ahead of AERORP, elevator trims at most alpha = 4 deg"),
    "empty": Loading("empty", "the XML's point masses set to zero weight (the empty airframe)", weights_lbf=(0.0, 0.0)),
}


@dataclass(frozen=True)
class VaneSpec:
    """An air-data vane: ``name`` (its log channel, ``alpha_<id>`` / ``beta_<id>``), ``kind`` and ``position``
    [m] from the centre of mass in body axes (x forward, y right, z down)."""

    name: str
    kind: str
    position: tuple[float, float, float]


@dataclass(frozen=True)
class SensorSettings:
    """The instrumentation (SI, angles in rad); sigmas like ``ebm.flighttest.sensors`` and the built-in 2-32.

    Parameters
    ----------
    accelerometer_position, airspeed_position : [m] from the centre of mass, body axes.
    vanes : the vanes (default: alpha on both wing-tip booms, beta on the right one).
    accelerometer_sigma [m/s^2], gyro_sigma [rad/s], airspeed_sigma [m/s], vane_sigma [rad],
    altimeter_sigma [m], control_sigma [rad], attitude_sigma [rad] : white-noise standard deviations.
    noise_scale : factor on every sigma (0: noise-free logs).
    gyro_bias_sigma [rad/s], vane_bias_sigma [rad], vane_scale_sigma [-] : spread of the constant
        calibration errors drawn per maneuver (0 turns them off).
    presample_cutoff_hz : the 2nd-order Bessel presampling filter (ebm's campaign: 6.5 Hz); None for none.
    quantization_bits : ADC resolution over ``ebm.flighttest.sensors.DEFAULT_RANGES``; None for none.
    sample_rate_hz : logging rate (20 Hz).
    angular_accelerometers : also log ``pdot qdot rdot`` (accelerations/{p,q,r}idot-rad_sec2).
    """

    accelerometer_position: tuple[float, float, float] = (0.3, 0.0, 0.1)
    airspeed_position: tuple[float, float, float] = (3.4, 0.0, 0.1)
    vanes: tuple[VaneSpec, ...] = (
        VaneSpec("alpha_r", "alpha", (1.0, 6.5, -0.7)),
        VaneSpec("alpha_l", "alpha", (1.0, -6.5, -0.7)),
        VaneSpec("beta_r", "beta", (1.0, 6.5, -0.7)),
    )
    accelerometer_sigma: float = 0.3 * FT
    gyro_sigma: float = 0.003
    airspeed_sigma: float = 0.5 * FT
    vane_sigma: float = radians(0.25)
    altimeter_sigma: float = 1.0
    control_sigma: float = radians(0.05)
    attitude_sigma: float = radians(0.2)
    angular_accelerometer_sigma: float = 0.05
    noise_scale: float = 1.0
    gyro_bias_sigma: float = radians(0.1)
    vane_bias_sigma: float = radians(0.5)
    vane_scale_sigma: float = 0.0
    presample_cutoff_hz: float | None = 6.5
    quantization_bits: int | None = 12
    sample_rate_hz: float = 20.0
    angular_accelerometers: bool = False

    def __post_init__(self):
        for v in self.vanes:
            if v.kind not in ("alpha", "beta") or not v.name.startswith(v.kind + "_"):
                raise ValueError(f"vane {v.name!r} of kind {v.kind!r}: a vane is 'alpha_<id>' of kind alpha or 'beta_<id>' of kind beta")
        for kind in ("alpha", "beta"):
            if not any(v.kind == kind for v in self.vanes):
                raise ValueError(f"the sensors need at least one {kind} vane")


@dataclass(frozen=True)
class PilotGains:
    """Gains of the pilot at the trim dynamic pressure (scaled by qbar_trim / qbar, clipped to 0.25 .. 4).

    Elevator ``de = de_trim + de_input + g_pitch (K_theta (theta - theta_trim) + K_q q)``, or, where the
    maneuver commands an angle of attack (weight ``g_alpha``), ``de = de_trim + de_input + K_alpha e + Ki_alpha int(e) + K_qa q``
    with ``e = alpha - alpha_cmd`` (no integration while the elevator is saturated), the command given up
    by ``K_theta_limit`` per rad of pitch attitude beyond ``theta_min .. theta_max`` (a pilot stops a zoom); aileron
    ``da = da_input + g_roll (K_phi (phi - phi_cmd) + K_p p)`` with ``phi_cmd = clip(K_psi (psi0 - psi),
    +-phi_max)`` when the maneuver holds heading, else 0; rudder ``dr = dr_input + g_yaw K_beta (0 - beta)``.
    The gates ``g_*`` are schedules of the maneuver (0 .. 1).  Units rad/rad, rad/(rad/s).
    """

    K_theta: float = 0.5
    K_q: float = 0.15
    K_phi: float = 0.6
    K_p: float = 0.25
    K_psi: float = 1.5
    phi_max: float = radians(30.0)
    K_beta: float = 1.0
    K_alpha: float = 1.0
    Ki_alpha: float = 1.5
    K_qa: float = 0.3
    K_theta_limit: float = 2.0
    theta_max: float = radians(30.0)
    theta_min: float = radians(-35.0)


@dataclass(frozen=True)
class ManeuverPlan:
    """One maneuver: trim condition, time-scheduled inputs and which holds the pilot keeps.

    Schedules are piecewise linear: ``(t, values)`` knot arrays [s], [rad] or [-], held beyond their ends.
    ``inputs`` maps de, da, dr to the open-loop input added to the pilot's; ``gates`` maps pitch, roll,
    yaw to the weight of the pilot's hold (default 1) and ``alpha`` to the weight of the angle-of-attack
    loop against the pitch-attitude hold (default 1 where ``alpha_cmd`` is given); ``heading`` is the
    gate of heading hold (bank command from the heading error; default 0: wings level).
    """

    name: str
    kind: str
    description: str
    V_trim: float  # [m/s]
    h0: float  # [m]
    psi0: float  # [rad]
    duration: float  # [s], trim segment included
    trim_seconds: float = 2.0
    inputs: Mapping[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    gates: Mapping[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    heading: tuple[np.ndarray, np.ndarray] | None = None
    gains: PilotGains = field(default_factory=PilotGains)
    #: ``(t, alpha)`` [s], [rad]: the angle of attack the pilot flies with the elevator (NaN knots: the
    #: trim's); ``None``: the elevator is open loop (with the pitch-attitude hold of ``gates['pitch']``)
    alpha_cmd: tuple[np.ndarray, np.ndarray] | None = None

    def schedule(self, what: str, t: np.ndarray) -> np.ndarray:
        """The schedule ``what`` (``de``/``da``/``dr`` input, ``pitch``/``roll``/``yaw`` gate, ``heading``) at ``t``."""
        if what in ("de", "da", "dr"):
            knots, default = self.inputs.get(what), 0.0
        elif what == "heading":
            knots, default = self.heading, 0.0
        else:
            knots, default = self.gates.get(what), 1.0
        if knots is None:
            return np.full(np.shape(t), default)
        return np.interp(t, np.asarray(knots[0], float), np.asarray(knots[1], float))

    def alpha_command(self, t: np.ndarray, alpha_trim: float) -> np.ndarray | None:
        """The commanded angle of attack [rad] at ``t`` (NaN knots replaced by ``alpha_trim``), or None."""
        if self.alpha_cmd is None:
            return None
        v = np.asarray(self.alpha_cmd[1], float)
        return np.interp(t, np.asarray(self.alpha_cmd[0], float), np.where(np.isnan(v), alpha_trim, v))

    def describe(self) -> dict:
        d = {"name": self.name, "kind": self.kind, "description": self.description, "V_trim_m_s": self.V_trim,
             "h0_m": self.h0, "psi0_rad": self.psi0, "duration_s": self.duration, "trim_seconds": self.trim_seconds,
             "pilot_gains": asdict(self.gains)}
        if self.alpha_cmd is not None:
            d["alpha_cmd_knots"] = {"t_s": np.asarray(self.alpha_cmd[0]).tolist(), "alpha_rad": [None if np.isnan(v) else float(v) for v in self.alpha_cmd[1]]}
        return d


@dataclass(frozen=True)
class ControlMap:
    """How a project control drives JSBSim: ``command`` property, ``position`` property, ``sign`` so that
    ``value = sign * position`` in the project convention."""

    control: str
    command: str
    position: str
    sign: float


#: The project's controls on sgs233's FCS (module docstring: why each sign).
CONTROLS: tuple[ControlMap, ...] = (
    ControlMap("de", "fcs/elevator-cmd-norm", "fcs/elevator-pos-rad", 1.0),
    ControlMap("da", "fcs/aileron-cmd-norm", "fcs/left-aileron-pos-rad", -1.0),
    ControlMap("dr", "fcs/rudder-cmd-norm", "fcs/rudder-pos-rad", 1.0),
)


# ---------------------------------------------------------------------------
# JSBSim


def _jsbsim():
    import jsbsim

    jsbsim.FGJSBBase().debug_lvl = 0  # no start-up banner on stdout (set before an FGFDMExec is made)
    return jsbsim


@dataclass(frozen=True)
class AlphadotTerm:
    """A function of the XML's moment axes that uses alpha_dot: ``value = factor * alphadot``.

    ``properties`` are the other factors of its product (read from JSBSim at each point), ``constant``
    the product of its values, ``per_deg`` whether it uses ``aero/alphadot-deg_sec``.
    """

    function: str
    axis: str
    properties: tuple[str, ...]
    constant: float
    per_deg: bool


_MOMENT_AXES = {"ROLL": 0, "PITCH": 1, "YAW": 2}


def _alphadot_terms(xml_path: Path) -> tuple[AlphadotTerm, ...]:
    """The alpha-dot functions of the aerodynamics of ``xml_path`` (see :class:`AlphadotTerm`).

    Raises
    ------
    CampaignError
        A beta-dot term, an alpha-dot term in a force axis or a non-body frame, or one that is not a
        product of properties and values: the truth could not separate it.
    """
    root = ET.parse(xml_path).getroot()
    aero = root.find("aerodynamics")
    if aero is None:
        raise CampaignError(f"{xml_path}: no <aerodynamics> element")
    if aero.get("file"):
        aero = ET.parse(xml_path.parent / (aero.get("file") + ("" if aero.get("file").endswith(".xml") else ".xml"))).getroot()
    out = []
    for axis in aero.iter("axis"):
        name = (axis.get("name") or "").upper()
        for fn in axis.iter("function"):
            props = [(p.text or "").strip() for p in fn.iter("property")]
            fname = fn.get("name", "?")
            if any("betadot" in p for p in props):
                raise CampaignError(f"{xml_path}: {fname} uses beta-dot; truth_coefficients cannot set it")
            rate = [p for p in props if p in ("aero/alphadot-rad_sec", "aero/alphadot-deg_sec")]
            if not rate:
                continue
            if name not in _MOMENT_AXES or (axis.get("frame") or "BODY").upper() != "BODY":
                raise CampaignError(f"{xml_path}: {fname} (axis {name}, frame {axis.get('frame')}) uses alpha-dot outside a body moment axis; not supported")
            kids = [k for k in fn if k.tag != "description"]
            if len(kids) != 1 or kids[0].tag != "product" or any(k.tag not in ("property", "value") for k in kids[0]):
                raise CampaignError(f"{xml_path}: {fname} is not a product of properties and values; its alpha-dot term cannot be separated")
            others = tuple((k.text or "").strip() for k in kids[0] if k.tag == "property" and (k.text or "").strip() != rate[0])
            const = float(np.prod([float(k.text) for k in kids[0] if k.tag == "value"]))
            out.append(AlphadotTerm(fname, name, others, const, rate[0].endswith("deg_sec")))
    return tuple(out)


@dataclass(frozen=True)
class Trim:
    """A wings-level glide: airspeed [m/s], altitude [m], alpha, elevator, flight-path angle and pitch [rad]."""

    V: float
    h: float
    alpha: float
    de: float
    gamma: float
    theta: float
    residual: tuple[float, float, float]  # udot [ft/s^2], wdot [ft/s^2], qdot [rad/s^2] left at the solution


class JSBSimAircraft:
    """One JSBSim instance of the aircraft with a loading: geometry, mass properties, controls and the truth.

    Parameters
    ----------
    root : a JSBSim root folder holding ``aircraft/<model>/<model>.xml`` (default: the jsbsim package's).
    model : the aircraft's name (``sgs233``).
    loading : a :class:`Loading` or the name of one in :data:`LOADINGS`.
    rate_hz : JSBSim's integration rate (120 Hz or more).
    """

    def __init__(self, root: str | Path | None = None, model: str = "sgs233", loading: Loading | str = "balanced",
                 rate_hz: float = 120.0):
        jsbsim = _jsbsim()
        if rate_hz < 120.0:
            raise CampaignError(f"rate_hz = {rate_hz}: JSBSim integrates at 120 Hz or more here")
        self.loading = LOADINGS[loading] if isinstance(loading, str) else loading
        self.root = Path(root) if root is not None else Path(jsbsim.get_default_root_dir())
        self.model = model
        self.rate_hz = float(rate_hz)
        fdm = jsbsim.FGFDMExec(str(self.root))
        fdm.set_debug_level(0)
        if not fdm.load_model(model):
            raise CampaignError(f"JSBSim could not load {self.root}/aircraft/{model}/{model}.xml")
        fdm.set_dt(1.0 / self.rate_hz)
        self.fdm = fdm
        self.xml_path = Path(fdm.get_full_aircraft_path()) / f"{model}.xml"
        self.xml_sha256 = hashlib.sha256(self.xml_path.read_bytes()).hexdigest()
        self.version = jsbsim.__version__
        self._apply_loading()
        self.set_point(alpha=0.0, beta=0.0, V=25.0, h=CAMPAIGN_ALTITUDE)
        fdm.run_ic()
        g = fdm.get_property_value
        self.mass = g("inertia/mass-slugs") * SLUG  # [kg]
        # inertia/ixz-slugs_ft2 is JSBSim's J(1,3) = -int(x z dm) (FGMassBalance::GetIxz returns mJ(1,3),
        # unlike GetIxy/GetIyz): the Aircraft file's Ixz = int(x z dm) in body axes is its negative
        self.inertia = {"Ixx": g("inertia/ixx-slugs_ft2") * SLUG_FT2, "Iyy": g("inertia/iyy-slugs_ft2") * SLUG_FT2,
                        "Izz": g("inertia/izz-slugs_ft2") * SLUG_FT2, "Ixz": -g("inertia/ixz-slugs_ft2") * SLUG_FT2 + 0.0}
        self.S_ft2, self.b_ft, self.c_ft = g("metrics/Sw-sqft"), g("metrics/bw-ft"), g("metrics/cbarw-ft")
        self.cg_in = np.array([g("inertia/cg-x-in"), g("inertia/cg-y-in"), g("inertia/cg-z-in")])
        self.rp_in = np.array([g("metrics/aero-rp-x-in"), g("metrics/aero-rp-y-in"), g("metrics/aero-rp-z-in")])
        self.eye_in = np.array([g("metrics/eyepoint-x-in"), g("metrics/eyepoint-y-in"), g("metrics/eyepoint-z-in")])
        #: AERORP from the centre of mass in ebm's body axes [m] (structural frame: x aft, z up)
        self.aero_reference = self.structural_to_body(self.rp_in)
        self.alphadot_terms = _alphadot_terms(self.xml_path)
        self._probe_controls()

    # --- set-up -------------------------------------------------------------

    def _apply_loading(self):
        fdm = self.fdm
        for i, w in enumerate(self.loading.weights_lbf):
            if w is not None:
                fdm[self._pm("inertia/pointmass-weight-lbs", i)] = float(w)
        for i, x in enumerate(self.loading.x_in):
            if x == "AERORP":
                x = fdm["metrics/aero-rp-x-in"]
            if x is not None:
                fdm[self._pm("inertia/pointmass-location-X-inches", i)] = float(x)

    @staticmethod
    def _pm(prop: str, i: int) -> str:
        return prop if i == 0 else f"{prop}[{i}]"

    def structural_to_body(self, r_in) -> np.ndarray:
        """A point of JSBSim's structural frame [in] (x aft, y right, z up) as ebm body axes from the cg [m]."""
        d = (np.asarray(r_in, dtype=float) - self.cg_in) * IN
        return np.array([-d[0], d[1], -d[2]]) + 0.0  # + 0.0: no negative zeros in the files

    def _probe_controls(self):
        """Map each project control to its command through the FCS (run_ic at 41 commands) and keep the range."""
        fdm = self.fdm
        cmds = np.linspace(-1.0, 1.0, 41)
        self.control_table = {}
        for cm in CONTROLS:
            vals = []
            for c in cmds:
                fdm[cm.command] = float(c)
                fdm.run_ic()
                vals.append(cm.sign * fdm[cm.position])
            fdm[cm.command] = 0.0
            vals = np.array(vals)
            d = np.diff(vals)
            if not (np.all(d > 0) or np.all(d < 0)):
                raise CampaignError(f"{cm.command} -> {cm.position} is not monotonic; cannot map {cm.control}")
            order = np.argsort(vals)
            self.control_table[cm.control] = (vals[order], cmds[order])
        self.fdm.run_ic()

    def control_range(self, control: str) -> tuple[float, float]:
        """The travel of a project control [rad]."""
        v = self.control_table[control][0]
        return float(v[0]), float(v[-1])

    def command_for(self, control: str, value: float) -> float:
        """The FCS command that gives project control ``value`` [rad] (clipped to the travel)."""
        vals, cmds = self.control_table[control]
        return float(np.interp(value, vals, cmds))

    def set_controls(self, de: float, da: float, dr: float):
        fdm = self.fdm
        for cm, v in zip(CONTROLS, (de, da, dr)):
            fdm[cm.command] = self.command_for(cm.control, v)

    def controls_now(self) -> tuple[float, float, float]:
        """The project controls [rad] at the current frame, from the surface positions."""
        return tuple(cm.sign * self.fdm[cm.position] for cm in CONTROLS)

    def set_point(self, alpha, beta, V, h, p=0.0, q=0.0, r=0.0, phi=0.0, theta=None, psi=0.0, lat_deg=45.0):
        """Initial conditions: alpha, beta (asin(v/V)) [rad], true airspeed [m/s], altitude [m], body rates
        [rad/s], attitude [rad] (theta defaults to alpha); applied by the next ``run_ic``."""
        fdm = self.fdm
        Vf = V / FT
        fdm["ic/lat-geod-deg"], fdm["ic/long-gc-deg"], fdm["ic/terrain-elevation-ft"] = lat_deg, 0.0, 0.0
        fdm["ic/h-sl-ft"] = h / FT
        fdm["ic/u-fps"] = Vf * np.cos(alpha) * np.cos(beta)
        fdm["ic/v-fps"] = Vf * np.sin(beta)
        fdm["ic/w-fps"] = Vf * np.sin(alpha) * np.cos(beta)
        fdm["ic/p-rad_sec"], fdm["ic/q-rad_sec"], fdm["ic/r-rad_sec"] = p, q, r
        fdm["ic/phi-rad"], fdm["ic/theta-rad"], fdm["ic/psi-true-rad"] = phi, alpha if theta is None else theta, psi

    # --- the truth ------------------------------------------------------------

    def alphadot_derivatives(self) -> dict[str, float]:
        """d(Cl, Cm, Cn)/d(alpha_dot_hat) from the XML's alpha-dot terms at the current JSBSim point."""
        fdm = self.fdm
        out = {"Cl": 0.0, "Cm": 0.0, "Cn": 0.0}
        qS = fdm["aero/qbar-psf"] * self.S_ft2
        V = fdm["velocities/vt-fps"]
        for term in self.alphadot_terms:
            k = term.constant * float(np.prod([fdm[p] for p in term.properties]))  # [lbf ft per rad/s]
            k *= (180.0 / np.pi) if term.per_deg else 1.0
            length = self.c_ft if term.axis == "PITCH" else self.b_ft
            out[("Cl", "Cm", "Cn")[_MOMENT_AXES[term.axis]]] += k / (qS * length) * (2.0 * V / self.c_ft)
        return out

    def coefficients(self, points: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """JSBSim's aerodynamic coefficients at ``points`` (see :func:`truth_coefficients`)."""
        pts = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in points.items()}
        missing = [k for k in TRUTH_INPUTS if k not in pts]
        if missing:
            raise ValueError(f"truth_coefficients needs {', '.join(missing)} at every point")
        n = pts["alpha"].size
        for k, v in pts.items():
            if v.shape != (n,):
                raise ValueError(f"point array '{k}' has shape {v.shape}, expected ({n},) like alpha")
        V = pts.get("V", np.full(n, 25.0))
        h = pts.get("h", np.full(n, CAMPAIGN_ALTITUDE))
        adh = pts.get("alpha_dot_hat", np.zeros(n))
        for c in ("de", "da", "dr"):
            lo, hi = self.control_range(c)
            bad = (pts[c] < lo - 1e-12) | (pts[c] > hi + 1e-12)
            if bad.any():
                raise ValueError(f"{c} = {pts[c][bad][0]:.6g} rad is beyond the surface's travel {lo:.6g} .. {hi:.6g} rad")
        fdm = self.fdm
        out = {k: np.empty(n) for k in COEFFICIENT_NAMES}
        r_ref = self.aero_reference
        for i in range(n):
            Vi = float(V[i])
            half_b, half_c = self.b_ft / (2 * Vi / FT), self.c_ft / (2 * Vi / FT)
            self.set_point(float(pts["alpha"][i]), float(pts["beta"][i]), Vi, float(h[i]),
                            p=float(pts["p_hat"][i]) / half_b, q=float(pts["q_hat"][i]) / half_c, r=float(pts["r_hat"][i]) / half_b)
            self.set_controls(float(pts["de"][i]), float(pts["da"][i]), float(pts["dr"][i]))
            fdm.run_ic()
            got = self.controls_now()
            want = (pts["de"][i], pts["da"][i], pts["dr"][i])
            if max(abs(a - b) for a, b in zip(got, want)) > 1e-9:
                raise CampaignError(f"the FCS gave controls {got} for {want}: not a direct surface position")
            if abs(fdm["aero/alpha-rad"] - pts["alpha"][i]) > 1e-9 or abs(fdm["aero/beta-rad"] - pts["beta"][i]) > 1e-9:
                raise CampaignError(f"JSBSim's alpha, beta = {fdm['aero/alpha-rad']}, {fdm['aero/beta-rad']} for {pts['alpha'][i]}, {pts['beta'][i]}")
            F = np.array([fdm["forces/fbx-aero-lbs"], fdm["forces/fby-aero-lbs"], fdm["forces/fbz-aero-lbs"]]) * LBF
            M = np.array([fdm["moments/l-aero-lbsft"], fdm["moments/m-aero-lbsft"], fdm["moments/n-aero-lbsft"]]) * LBF_FT
            for term in self.alphadot_terms:  # JSBSim's alpha-dot here is left over from the previous frame: take it out
                M[_MOMENT_AXES[term.axis]] -= fdm[term.function] * LBF_FT
            C = _coefficients(F, M, fdm["aero/qbar-psf"] * PSF, self, r_ref)
            ad = self.alphadot_derivatives()
            C[3] += ad["Cl"] * adh[i]
            C[4] += ad["Cm"] * adh[i]
            C[5] += ad["Cn"] * adh[i]
            for k, name in enumerate(COEFFICIENT_NAMES[:6]):
                out[name][i] = C[k]
        out["CL"], out["CD"], _ = body_to_wind(out["CX"], out["CY"], out["CZ"], pts["alpha"], pts["beta"])
        return out

    def stall_speed(self, h: float = CAMPAIGN_ALTITUDE) -> float:
        """True airspeed [m/s] of 1 g flight at the peak CL of JSBSim's lift (elevator at zero) at altitude ``h``."""
        alpha = np.radians(np.linspace(0.0, 25.0, 251))
        z = np.zeros_like(alpha)
        CL = self.coefficients({"alpha": alpha, "beta": z, "p_hat": z, "q_hat": z, "r_hat": z, "de": z, "da": z, "dr": z,
                                "h": np.full_like(alpha, h)})["CL"]
        self.set_point(0.0, 0.0, 25.0, h)
        self.fdm.run_ic()
        rho = self.fdm["atmosphere/rho-slugs_ft3"] * SLUG_FT3
        return float(np.sqrt(2.0 * self.mass * G0 / (rho * self.S_ft2 * FT**2 * CL.max())))

    def geometry(self) -> dict:
        """Wing area [m^2], span and chord [m]."""
        return {"wing_area": self.S_ft2 * FT**2, "span": self.b_ft * FT, "chord": self.c_ft * FT}


def _coefficients(F, M_cg, qbar, ac: JSBSimAircraft, r_ref) -> np.ndarray:
    """CX..Cn (shape (..., 6)) of body forces F [N] and moments about the cg M_cg [N m], moments about ``r_ref``."""
    S, b, c = ac.S_ft2 * FT**2, ac.b_ft * FT, ac.c_ft * FT
    qS = np.asarray(qbar)[..., None] * S
    M_ref = M_cg - np.cross(r_ref, F)
    return np.concatenate([F / qS, M_ref / (qS * np.array([b, c, b]))], axis=-1)


_TRUTH_CACHE: dict = {}


def truth_coefficients(points: Mapping[str, np.ndarray], root: str | Path | None = None, model: str = "sgs233",
                       loading: Loading | str = "balanced") -> dict[str, np.ndarray]:
    """JSBSim's aerodynamic coefficients at points, as ebm's model defines them.

    Parameters
    ----------
    points : mapping of arrays, shape (n,) each
        ``alpha``, ``beta`` [rad] (beta = asin(v/V)), ``p_hat = p b/2V``, ``q_hat = q c/2V``,
        ``r_hat = r b/2V`` [-], ``de``, ``da``, ``dr`` [rad, project convention]; optional
        ``alpha_dot_hat = alpha_dot c/2V`` [-] (default 0), ``V`` [m/s] (25) and ``h`` [m] (2000).
    root, model, loading : the JSBSim aircraft (one instance per combination is kept).

    Returns
    -------
    dict of ndarray, shape (n,)
        ``CX CY CZ Cl Cm Cn`` (body axes, moments about the Aircraft file's ``aero_reference``)
        and ``CL CD``.  The alpha-dot part is the XML's (module docstring).

    Raises
    ------
    ValueError
        A missing input, arrays of different shapes, or a control beyond its surface's travel.
    """
    key = (str(root), model, loading if isinstance(loading, str) else loading.name)
    if key not in _TRUTH_CACHE:
        _TRUTH_CACHE[key] = JSBSimAircraft(root, model, loading)
    return _TRUTH_CACHE[key].coefficients(points)


# ---------------------------------------------------------------------------
# trim and flight


def trim_glide(ac: JSBSimAircraft, V: float, h: float, psi: float = 0.0) -> Trim:
    """The wings-level glide at true airspeed ``V`` [m/s] and altitude ``h`` [m]: JSBSim's udot, wdot, qdot = 0.

    Raises
    ------
    CampaignError
        No solution, or one that needs more elevator than the surface has.
    """
    fdm = ac.fdm

    def resid(x):
        alpha, de, gamma = x
        ac.set_point(alpha, 0.0, V, h, theta=alpha + gamma, psi=psi)
        ac.set_controls(de, 0.0, 0.0)
        fdm.run_ic()
        return [fdm["accelerations/udot-ft_sec2"], fdm["accelerations/wdot-ft_sec2"], 10.0 * fdm["accelerations/qdot-rad_sec2"]]

    lo, hi = ac.control_range("de")
    x, _, ier, msg = fsolve(resid, [0.05, 0.5 * lo, -0.06], full_output=True, xtol=1e-12)
    r = resid(x)
    de = float(x[1])
    if ier != 1 or max(abs(v) for v in r) > 1e-6 or not (lo < de < hi):
        raise CampaignError(
            f"no wings-level glide at V = {V:.2f} m/s, h = {h:.0f} m with loading '{ac.loading.name}' "
            f"(elevator {np.degrees(de):.1f} deg, travel {np.degrees(lo):.1f} .. {np.degrees(hi):.1f} deg; {msg.strip()})")
    return Trim(V, h, float(x[0]), de, float(x[2]), float(x[0] + x[2]), tuple(float(v) for v in r))


#: The JSBSim properties recorded at every frame (the sensors and the truth are computed from them).
RECORDED: tuple[str, ...] = (
    "simulation/sim-time-sec",
    "velocities/u-fps", "velocities/v-fps", "velocities/w-fps",
    "velocities/u-aero-fps", "velocities/v-aero-fps", "velocities/w-aero-fps", "velocities/vt-fps",
    "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
    "velocities/pi-rad_sec", "velocities/qi-rad_sec", "velocities/ri-rad_sec",
    "velocities/p-aero-rad_sec", "velocities/q-aero-rad_sec", "velocities/r-aero-rad_sec",
    "accelerations/pidot-rad_sec2", "accelerations/qidot-rad_sec2", "accelerations/ridot-rad_sec2",
    "accelerations/a-pilot-x-ft_sec2", "accelerations/a-pilot-y-ft_sec2", "accelerations/a-pilot-z-ft_sec2",
    "forces/fbx-total-lbs", "forces/fby-total-lbs", "forces/fbz-total-lbs",
    "forces/fbx-aero-lbs", "forces/fby-aero-lbs", "forces/fbz-aero-lbs",
    "moments/l-aero-lbsft", "moments/m-aero-lbsft", "moments/n-aero-lbsft",
    "inertia/mass-slugs",
    "aero/alpha-rad", "aero/beta-rad", "aero/alphadot-rad_sec", "aero/qbar-psf", "aero/ci2vel", "aero/bi2vel", "aero/cl-squared",
    "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
    "atmosphere/pressure-altitude", "position/h-sl-ft", "atmosphere/rho-slugs_ft3",
    "fcs/elevator-pos-rad", "fcs/left-aileron-pos-rad", "fcs/right-aileron-pos-rad", "fcs/rudder-pos-rad",
)


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def fly(ac: JSBSimAircraft, plan: ManeuverPlan, trim: Trim) -> dict[str, np.ndarray]:
    """Fly ``plan`` from ``trim``: every property of :data:`RECORDED` (plus the alpha-dot functions) at every frame.

    Returns arrays (n_frames,) by property name; frame 0 is the trimmed state after ``run_ic``.
    """
    fdm = ac.fdm
    rate = ac.rate_hz
    n = round(plan.duration * rate) + 1
    t = np.arange(n) / rate
    sched = {k: plan.schedule(k, t) for k in ("de", "da", "dr", "pitch", "roll", "yaw", "heading", "alpha")}
    alpha_cmd = plan.alpha_command(t, trim.alpha)
    i_alpha = 0.0
    names = RECORDED + tuple(term.function for term in ac.alphadot_terms)
    pm = fdm.get_property_manager()
    nodes = [pm.get_node(p) for p in names]
    if any(nd is None for nd in nodes):
        raise CampaignError(f"JSBSim has no property {names[[nd is None for nd in nodes].index(True)]}")
    idx = {p: i for i, p in enumerate(names)}
    rec = np.empty((n, len(names)))
    ac.set_point(trim.alpha, 0.0, trim.V, trim.h, theta=trim.theta, psi=plan.psi0)
    ac.set_controls(trim.de, 0.0, 0.0)
    fdm.run_ic()
    g = plan.gains
    lims = [ac.control_range(c) for c in ("de", "da", "dr")]
    qbar_trim = fdm["aero/qbar-psf"]
    for k in range(n):
        if k > 0 and not fdm.run():
            raise CampaignError(f"{plan.name}: JSBSim stopped at t = {t[k]:.2f} s")
        row = [nd.get_double_value() for nd in nodes]
        rec[k] = row
        if k == n - 1:
            break
        # the pilot: commands for the next frame from this frame's state
        s = float(np.clip(qbar_trim / max(row[idx["aero/qbar-psf"]], 1e-6), 0.25, 4.0))
        phi, theta, psi = row[idx["attitude/phi-rad"]], row[idx["attitude/theta-rad"]], row[idx["attitude/psi-rad"]]
        p, q = row[idx["velocities/p-rad_sec"]], row[idx["velocities/q-rad_sec"]]
        beta = row[idx["aero/beta-rad"]]
        j = k + 1
        phi_cmd = sched["heading"][j] * float(np.clip(g.K_psi * _wrap(plan.psi0 - psi), -g.phi_max, g.phi_max))
        pitch_loop = sched["pitch"][j] * s * (g.K_theta * (theta - trim.theta) + g.K_q * q)
        w = 0.0 if alpha_cmd is None else sched["alpha"][j]
        if w > 0.0:
            limit = g.K_theta_limit * (max(theta - g.theta_max, 0.0) - max(g.theta_min - theta, 0.0))
            e = row[idx["aero/alpha-rad"]] - (alpha_cmd[j] - limit)
            alpha_loop = s * (g.K_alpha * e + g.Ki_alpha * i_alpha + g.K_qa * q)
        else:
            e, alpha_loop, i_alpha = 0.0, 0.0, 0.0
        de = trim.de + sched["de"][j] + w * alpha_loop + (1.0 - w) * pitch_loop
        da = sched["da"][j] + sched["roll"][j] * s * (g.K_phi * (phi - phi_cmd) + g.K_p * p)
        dr = sched["dr"][j] + sched["yaw"][j] * s * g.K_beta * (0.0 - beta)
        de_free = lims[0][0] < de < lims[0][1]
        de, da, dr = (float(np.clip(v, lo, hi)) for v, (lo, hi) in zip((de, da, dr), lims))
        if w > 0.0 and de_free:  # conditional integration: no wind-up at the stops
            i_alpha += e / rate
        ac.set_controls(de, da, dr)
        if row[idx["position/h-sl-ft"]] * FT < 300.0:
            raise CampaignError(f"{plan.name}: below 300 m at t = {t[k]:.2f} s; start higher")
    out = {p: rec[:, i] for p, i in idx.items()}
    out["t"] = t
    return out


# ---------------------------------------------------------------------------
# sensors


def _vec(rec, fmt, axes="xyz", scale=1.0) -> np.ndarray:
    return np.stack([rec[fmt.format(a)] for a in axes], axis=-1) * scale


def sensor_signals(rec: Mapping[str, np.ndarray], sensors: SensorSettings, ac: JSBSimAircraft,
                   calibration: Mapping[str, float]) -> dict[str, np.ndarray]:
    """Noise-free sensor outputs at every JSBSim frame (module docstring: the properties), SI, shape (n,) each.

    Attitude comes as quaternion channels ``_q0 .. _q3`` (turned into Euler angles after sampling).
    """
    m = rec["inertia/mass-slugs"] * SLUG
    f = _vec(rec, "forces/fb{}-total-lbs", scale=LBF) / m[:, None]  # specific force at the cg [m/s^2]
    w_i = _vec(rec, "velocities/{}i-rad_sec", "pqr")
    wd_i = _vec(rec, "accelerations/{}idot-rad_sec2", "pqr")
    v_air = _vec(rec, "velocities/{}-aero-fps", "uvw", FT)
    w_air = _vec(rec, "velocities/{}-aero-rad_sec", "pqr")
    r_a = np.asarray(sensors.accelerometer_position, dtype=float)
    acc = f + np.cross(wd_i, r_a) + np.cross(w_i, np.cross(w_i, r_a))
    out = {"ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2]}
    if sensors.angular_accelerometers:
        out["pdot"], out["qdot"], out["rdot"] = wd_i.T
    for k, c in enumerate("pqr"):
        out[c] = w_i[:, k] + calibration[f"b_{c}"]
    out["V"] = np.linalg.norm(v_air + np.cross(w_air, np.asarray(sensors.airspeed_position, dtype=float)), axis=1)
    for v in sensors.vanes:
        u1, v1, w1 = (v_air + np.cross(w_air, np.asarray(v.position, dtype=float))).T
        angle = np.arctan2(w1, u1) if v.kind == "alpha" else np.arctan2(v1, u1)
        out[v.name] = (1.0 + calibration[f"{v.name}_scale"]) * angle + calibration[f"{v.name}_bias"]
    out["h"] = rec["atmosphere/pressure-altitude"] * FT
    for cm in CONTROLS:
        out[cm.control] = cm.sign * rec[cm.position]
    q = quat_from_euler(rec["attitude/phi-rad"], rec["attitude/theta-rad"], rec["attitude/psi-rad"])
    q = _continuous(q)
    for k in range(4):
        out[f"_q{k}"] = q[:, k]
    return out


def _continuous(q: np.ndarray) -> np.ndarray:
    """The quaternion series with signs chosen so that consecutive samples lie in the same hemisphere."""
    q = q.copy()
    for k in range(1, q.shape[0]):
        if np.dot(q[k], q[k - 1]) < 0:
            q[k] = -q[k]
    return q


def _sigma(channel: str, s: SensorSettings) -> float:
    base = {"accelerometer": s.accelerometer_sigma, "angular_accelerometer": s.angular_accelerometer_sigma,
            "gyro": s.gyro_sigma, "airspeed": s.airspeed_sigma, "altimeter": s.altimeter_sigma, "control": s.control_sigma,
            "phi": s.attitude_sigma, "theta": s.attitude_sigma, "psi": s.attitude_sigma, "vane": s.vane_sigma}[channel_kind(channel)]
    return base * s.noise_scale


def draw_calibration(sensors: SensorSettings, rng: np.random.Generator) -> dict[str, float]:
    """Constant gyro biases [rad/s], vane scale factors [-] and biases [rad] of one maneuver."""
    cal = {f"b_{c}": float(v) for c, v in zip("pqr", rng.normal(0.0, 1.0, 3) * sensors.gyro_bias_sigma)}
    for v in sensors.vanes:
        cal[f"{v.name}_scale"] = float(rng.normal(0.0, 1.0) * sensors.vane_scale_sigma)
        cal[f"{v.name}_bias"] = float(rng.normal(0.0, 1.0) * sensors.vane_bias_sigma)
    return cal


def sense(rec, sensors: SensorSettings, ac: JSBSimAircraft, calibration, rng) -> tuple[np.ndarray, dict, dict, np.ndarray]:
    """The logged channels: (sample times (n,), channels, noise sigma per channel, JSBSim frame of each sample)."""
    t = rec["t"]
    ratio = ac.rate_hz / sensors.sample_rate_hz
    step = round(ratio)
    if abs(ratio - step) > 1e-9 or step < 1:
        raise CampaignError(f"JSBSim's rate {ac.rate_hz} Hz is not a multiple of the {sensors.sample_rate_hz} Hz sample rate")
    sig = sensor_signals(rec, sensors, ac, calibration)
    if sensors.presample_cutoff_hz is not None:
        sig = {k: presample_filter(t, v, sensors.presample_cutoff_hz) for k, v in sig.items()}
    idx = np.arange(0, t.size, step)
    sampled = {k: v[idx] for k, v in sig.items()}
    quat = quat_normalize(np.stack([sampled.pop(f"_q{k}") for k in range(4)], axis=-1))
    sampled["phi"], sampled["theta"], sampled["psi"] = euler_from_quat(quat)
    channels, noise = {}, {}
    for k, clean in sampled.items():
        sigma = _sigma(k, sensors)
        y = clean + rng.normal(0.0, 1.0, clean.shape) * sigma if sigma > 0 else clean.copy()
        if k in ("phi", "psi"):
            y = _wrap(y)
        lsb = 0.0
        if sensors.quantization_bits is not None:
            lo, hi = DEFAULT_RANGES[channel_kind(k)]
            lsb = (hi - lo) / 2**sensors.quantization_bits
            y = lo + np.round((np.clip(y, lo, hi) - lo) / lsb) * lsb
        channels[k] = y
        noise[k] = float(np.sqrt(sigma**2 + lsb**2 / 12.0))
    return t[idx].copy(), channels, noise, idx


# ---------------------------------------------------------------------------
# truth per sample


def truth_table(rec, idx: np.ndarray, ac: JSBSimAircraft) -> tuple[dict, dict]:
    """JSBSim's state and true coefficients at the frames ``idx``: (columns, units)."""
    r = {k: v[idx] for k, v in rec.items()}
    F = _vec(r, "forces/fb{}-aero-lbs", scale=LBF)
    M = np.stack([r["moments/l-aero-lbsft"], r["moments/m-aero-lbsft"], r["moments/n-aero-lbsft"]], -1) * LBF_FT
    qbar = r["aero/qbar-psf"] * PSF
    C = _coefficients(F, M, qbar, ac, ac.aero_reference)
    S, b, c = ac.S_ft2 * FT**2, ac.b_ft * FT, ac.c_ft * FT
    alpha, beta = r["aero/alpha-rad"], r["aero/beta-rad"]
    V = r["velocities/vt-fps"] * FT
    cols, units = {}, {}

    def add(name, values, unit):
        cols[name] = np.asarray(values, dtype=float)
        units[name] = unit

    add("t", rec["t"][idx], "s")
    for a in "uvw":
        add(a, r[f"velocities/{a}-fps"] * FT, "m/s")
    for a in "pqr":
        add(a, r[f"velocities/{a}-rad_sec"], "rad/s")
    for a in ("phi", "theta", "psi"):
        add(a, r[f"attitude/{a}-rad"], "rad")
    add("h", r["position/h-sl-ft"] * FT, "m")
    add("V", V, "m/s")
    add("alpha", alpha, "rad")
    add("beta", beta, "rad")
    add("alpha_dot", r["aero/alphadot-rad_sec"], "rad/s")
    add("alpha_dot_hat", r["aero/alphadot-rad_sec"] * r["aero/ci2vel"], "-")
    add("p_hat", r["velocities/p-aero-rad_sec"] * r["aero/bi2vel"], "-")
    add("q_hat", r["velocities/q-aero-rad_sec"] * r["aero/ci2vel"], "-")
    add("r_hat", r["velocities/r-aero-rad_sec"] * r["aero/bi2vel"], "-")
    add("qbar", qbar, "Pa")
    add("cl_squared", r["aero/cl-squared"], "-")
    for cm in CONTROLS:
        add(cm.control, cm.sign * r[cm.position], "rad")
    for k, name in enumerate(("CX", "CY", "CZ", "Cl", "Cm", "Cn")):
        add(name, C[:, k], "-")
    CL, CD, _ = body_to_wind(C[:, 0], C[:, 1], C[:, 2], alpha, beta)
    add("CL", CL, "-")
    add("CD", CD, "-")
    part = {"Cl": 0.0, "Cm": 0.0, "Cn": 0.0}
    for term in ac.alphadot_terms:
        name = ("Cl", "Cm", "Cn")[_MOMENT_AXES[term.axis]]
        part[name] = part[name] + r[term.function] * LBF_FT / (qbar * S * (c if name == "Cm" else b))
    for name, v in part.items():
        add(f"{name}_alphadot_part", np.broadcast_to(v, alpha.shape), "-")
    return cols, units


# ---------------------------------------------------------------------------
# the campaign


def _doublet(t, t0, half, amp):
    return amp * (((t >= t0) & (t < t0 + half)).astype(float) - ((t >= t0 + half) & (t < t0 + 2 * half)).astype(float))


def _3211(t, t0, unit, amp):
    out = np.zeros_like(t)
    edges = np.cumsum([0.0, 3, 2, 1, 1]) * unit + t0
    for k, sign in enumerate((1.0, -1.0, 1.0, -1.0)):
        out += sign * amp * ((t >= edges[k]) & (t < edges[k + 1]))
    return out


def _multisine(t, rng, f_lo, f_hi, n, peak):
    f = np.exp(rng.uniform(np.log(f_lo), np.log(f_hi), n))
    ph = rng.uniform(0, 2 * np.pi, n)
    amp = rng.uniform(0.5, 1.0, n) / np.sqrt(f / f_lo)
    s = (amp[None, :] * np.sin(2 * np.pi * f[None, :] * t[:, None] + ph[None, :])).sum(axis=1)
    return peak * s / np.max(np.abs(s))


def _taper(t, t_start, t_end, ramp=0.5):
    up = np.clip((t - t_start) / ramp, 0, 1)
    down = np.clip((t_end - t) / ramp, 0, 1)
    return 0.5 * (1 - np.cos(np.pi * np.minimum(up, down)))


def _gate_off(t, windows, ramp=0.3):
    """1 outside the (start, end) windows, 0 inside, with linear ramps."""
    g = np.ones_like(t)
    for a, b in windows:
        g = np.minimum(g, 1.0 - _taper(t, a, b, ramp))
    return g


def _steps(t, knots_t, levels, ramp):
    """Piecewise-constant levels from each knot time, reached by a linear ramp of ``ramp`` seconds."""
    kt, kv = [0.0], [0.0]
    for t0, v in zip(knots_t, levels):
        kt += [t0, t0 + ramp]
        kv += [kv[-1], v]
    return np.interp(t, kt, kv)


#: The campaign (names without their number); :func:`campaign_plans` numbers them 01..15.
CAMPAIGN: tuple[str, ...] = (
    "elevator-doublet-fast", "elevator-3211-cruise", "elevator-pumping-slow", "elevator-pumping-fast",
    "elevator-3211-slow", "aileron-doublet", "rudder-doublet", "aileron-rudder-pumping", "aileron-rudder-pumping-slow",
    "sideslip-cruise", "sideslip-slow", "stall-quasi-steady", "stall-sideslip", "stall-dynamic", "stall-deep-lateral",
)


def campaign_plans(seed: int, stall_speed: float) -> list[ManeuverPlan]:
    """The 15 maneuvers of the campaign (module docstring), drawn from ``numpy.random.default_rng([seed, index])``.

    ``stall_speed`` [m/s] scales the trim speeds.
    """
    return [_with_secondary(_plan(i, name, seed, stall_speed), np.random.default_rng([seed, i, 2]))
            for i, name in enumerate(CAMPAIGN)]


#: Peak [deg] of the small independent multisines on the other axes, by maneuver kind (or name).
SECONDARY_DEG: Mapping[str, Mapping[str, float]] = {
    "elevator": {"da": 3.0, "dr": 5.0},
    "lateral": {"de": 1.5},
    "aileron-rudder-pumping": {"de": 1.5, "da": 4.0},
    "sideslip": {"de": 1.5, "da": 3.0, "dr": 4.0},
    "stall-quasi-steady": {"da": 2.0, "dr": 3.0},
    "stall-sideslip": {"de": 1.0},
    "stall-dynamic": {"da": 3.0, "dr": 5.0},
    "stall-deep-lateral": {},
}


def _with_secondary(plan: ManeuverPlan, rng: np.random.Generator) -> ManeuverPlan:
    """``plan`` with small multisine inputs on its other axes (:data:`SECONDARY_DEG`), after its trim segment."""
    peaks = SECONDARY_DEG.get(plan.name[3:], SECONDARY_DEG.get(plan.kind, {}))
    if not peaks:
        return plan
    tk = np.arange(0.0, plan.duration + 0.0125, 0.025)
    live = _taper(tk, plan.trim_seconds + 1.0, plan.duration - 0.5)
    inputs = dict(plan.inputs)
    for c, peak in peaks.items():
        f_hi = 1.5 if c == "de" else 1.2
        inputs[c] = (tk, plan.schedule(c, tk) + live * _multisine(tk, rng, 0.15, f_hi, 6, peak * _DEG))
    return replace(plan, inputs=inputs)


def _plan(i, name, seed, Vs) -> ManeuverPlan:
    rng = np.random.default_rng([seed, i])
    T0 = 2.0
    h0 = float(rng.uniform(1800.0, 2400.0))
    psi0 = float(rng.uniform(-np.pi, np.pi))
    full = f"{i + 1:02d}-{name}"
    jit = lambda: float(rng.uniform(-0.5, 0.5))  # noqa: E731

    def knots(T, fn, dt=0.025):
        tk = np.arange(0.0, T + dt / 2, dt)
        return tk, fn(tk)

    if name == "elevator-doublet-fast":
        T = 26.0
        starts = [4.0 + jit(), 11.0 + jit(), 18.0 + jit()]
        halves, amps = [0.6, 0.8, 0.45], [3.0, -3.5, 4.0]
        fn = lambda tk: sum(_doublet(tk, s, h, a * _DEG) for s, h, a in zip(starts, halves, amps))  # noqa: E731
        gates = {"pitch": knots(T, lambda tk: _gate_off(tk, [(s - 0.2, s + 2 * h + 3.0) for s, h in zip(starts, halves)]))}
        return ManeuverPlan(full, "elevator", "elevator doublets at a fast trim speed", 2.1 * Vs, h0, psi0, T,
                            inputs={"de": knots(T, fn)}, gates=gates)
    if name == "elevator-3211-cruise":
        T = 26.0
        starts, unit = [4.0 + jit(), 14.0 + jit()], float(rng.uniform(0.3, 0.45))
        fn = lambda tk: _3211(tk, starts[0], unit, 3.0 * _DEG) + _3211(tk, starts[1], unit, -3.5 * _DEG)  # noqa: E731
        gates = {"pitch": knots(T, lambda tk: _gate_off(tk, [(s - 0.2, s + 7 * unit + 3.0) for s in starts]))}
        return ManeuverPlan(full, "elevator", "elevator 3-2-1-1 inputs at cruise speed", 1.6 * Vs, h0, psi0, T,
                            inputs={"de": knots(T, fn)}, gates=gates)
    if name in ("elevator-pumping-slow", "elevator-pumping-fast"):
        T = 32.0
        slow = name.endswith("slow")
        peak = (3.0 if slow else 3.5) * _DEG
        fn = lambda tk: _taper(tk, T0 + 0.5, T - 0.5) * _multisine(tk, rng, 0.15, 1.5, 7, peak)  # noqa: E731
        gains = replace(PilotGains(), K_theta=0.25, K_q=0.05)
        return ManeuverPlan(full, "elevator", f"elevator pumped (multisine 0.15-1.5 Hz) at a {'slow' if slow else 'fast'} trim speed",
                            (1.3 if slow else 2.3) * Vs, h0, psi0, T, inputs={"de": knots(T, fn)}, gains=gains)
    if name == "elevator-3211-slow":
        T = 26.0
        starts, unit = [4.0 + jit(), 14.0 + jit()], float(rng.uniform(0.35, 0.5))
        fn = lambda tk: _3211(tk, starts[0], unit, -2.5 * _DEG) + _3211(tk, starts[1], unit, 2.5 * _DEG)  # noqa: E731
        gates = {"pitch": knots(T, lambda tk: _gate_off(tk, [(s - 0.2, s + 7 * unit + 3.0) for s in starts]))}
        return ManeuverPlan(full, "elevator", "elevator 3-2-1-1 inputs near the stall", 1.15 * Vs, h0, psi0, T,
                            inputs={"de": knots(T, fn)}, gates=gates)
    if name in ("aileron-doublet", "rudder-doublet"):
        # three doublets (half periods, amplitudes in deg) with the pilot's roll hold off around each
        T = 28.0
        starts = [4.0 + jit(), 12.0 + jit(), 20.0 + jit()]
        control, description, halves, amps = {
            "aileron-doublet": ("da", "aileron doublets, rudder fixed", [1.0, 0.8, 0.6], [10.0, -12.0, 14.0]),
            "rudder-doublet": ("dr", "rudder doublets, aileron fixed", [1.2, 1.0, 0.8], [15.0, -18.0, 20.0]),
        }[name]
        fn = lambda tk: sum(_doublet(tk, s, h, a * _DEG) for s, h, a in zip(starts, halves, amps))  # noqa: E731
        off = knots(T, lambda tk: _gate_off(tk, [(s - 0.2, s + 2 * h + 2.5) for s, h in zip(starts, halves)]))
        return ManeuverPlan(full, "lateral", description, 1.7 * Vs, h0, psi0, T,
                            inputs={control: knots(T, fn)}, gates={"roll": off, "yaw": knots(T, lambda tk: 0 * tk)})
    if name == "aileron-rudder-pumping":
        T = 32.0
        f = float(rng.uniform(0.25, 0.32))
        live = lambda tk: _taper(tk, T0 + 0.5, T - 0.5)  # noqa: E731
        wave = lambda tk: np.clip(2.0 * np.sin(2 * np.pi * f * (tk - T0)), -1, 1)  # noqa: E731
        return ManeuverPlan(full, "lateral", "aileron and rudder pumped against each other (cross-controlled) at the Dutch-roll frequency",
                            1.9 * Vs, h0, psi0, T,
                            inputs={"dr": knots(T, lambda tk: live(tk) * 20.0 * _DEG * wave(tk)),
                                    "da": knots(T, lambda tk: -live(tk) * 16.0 * _DEG * wave(tk))},
                            gates={"roll": knots(T, lambda tk: 0.3 + 0 * tk), "yaw": knots(T, lambda tk: 0 * tk)})
    if name == "aileron-rudder-pumping-slow":
        T = 34.0
        live = lambda tk: _taper(tk, T0 + 0.5, T - 0.5)  # noqa: E731
        return ManeuverPlan(full, "lateral", "aileron and rudder pumped independently (multisines) at a slow speed", 1.2 * Vs, h0, psi0, T,
                            inputs={"da": knots(T, lambda tk: live(tk) * _multisine(tk, rng, 0.15, 1.5, 7, 12.0 * _DEG)),
                                    "dr": knots(T, lambda tk: live(tk) * _multisine(tk, rng, 0.15, 1.2, 7, 20.0 * _DEG))},
                            gates={"roll": knots(T, lambda tk: 0.3 + 0 * tk), "yaw": knots(T, lambda tk: 0 * tk)})
    if name in ("sideslip-cruise", "sideslip-slow"):
        slow = name.endswith("slow")
        levels = [7.0, 14.0, 20.0, 0.0, -7.0, -14.0, -20.0, 0.0] if not slow else [-10.0, -20.0, 0.0, 10.0, 20.0, 0.0]
        dwell = 6.0
        T = T0 + 2.0 + dwell * len(levels) + 2.0
        kt = [T0 + 2.0 + dwell * k for k in range(len(levels))]
        fn = lambda tk: _steps(tk, kt, [v * _DEG for v in levels], 1.5)  # noqa: E731
        return ManeuverPlan(full, "sideslip", "steady-heading sideslips at several rudder settings (aileron holds heading)",
                            (1.2 if slow else 1.7) * Vs, h0, psi0, T, inputs={"dr": knots(T, fn)},
                            gates={"yaw": knots(T, lambda tk: 0 * tk)}, heading=knots(T, lambda tk: 0 * tk + 1.0))
    if name == "stall-quasi-steady":
        T = 42.0
        t1 = T0 + 1.5 + jit()
        peak = float(rng.uniform(18.0, 20.0))
        ak = [0.0, t1, t1 + 10.0, t1 + 16.0, t1 + 19.0, t1 + 22.0, t1 + 25.0, t1 + 28.0, t1 + 31.0, T]
        av = [np.nan, np.nan, 12.0, peak, peak - 2.0 + jit(), peak + 1.0, peak - 1.0, 5.0, 5.0, 5.0]
        de = lambda tk: _taper(tk, t1 + 10.0, t1 + 27.0) * _multisine(tk, rng, 0.2, 1.2, 5, 1.0 * _DEG)  # noqa: E731
        return ManeuverPlan(full, "stall", "quasi-steady stall, wings level: angle of attack eased up through the stall to ~19 deg, held, recovered",
                            1.3 * Vs, h0, psi0, T, alpha_cmd=_deg_knots(ak, av), inputs={"de": knots(T, de)},
                            gates={"alpha": _release(t1 + 31.0, T)})
    if name == "stall-sideslip":
        T = 50.0
        t1 = T0 + 1.5 + jit()
        a_hold = float(rng.uniform(14.0, 17.0))
        ak = [0.0, t1, t1 + 8.0, t1 + 40.0, t1 + 43.0, T]
        av = [np.nan, np.nan, a_hold, a_hold + 3.0, 5.0, 5.0]
        levels = [10.0, 20.0, 0.0, -10.0, -20.0, 0.0]
        kt = [t1 + 9.0 + 3.5 * k for k in range(len(levels))]
        f = float(rng.uniform(0.25, 0.32))
        t2 = kt[-1] + 1.5
        wave = lambda tk: _taper(tk, t2, t1 + 40.0) * np.clip(2.0 * np.sin(2 * np.pi * f * (tk - t2)), -1, 1)  # noqa: E731
        dr = lambda tk: _steps(tk, kt, [v * _DEG for v in levels], 1.0) + 20.0 * _DEG * wave(tk)  # noqa: E731
        da = lambda tk: (_taper(tk, t1 + 8.0, t2) * _multisine(tk, rng, 0.2, 1.2, 5, 4.0 * _DEG)  # noqa: E731
                         - 16.0 * _DEG * wave(tk))
        return ManeuverPlan(full, "stall", "stall at 14-20 deg: rudder steps to +-20 deg, then aileron and rudder pumped against "
                            "each other; bank held loosely", 1.35 * Vs, h0, psi0, T, alpha_cmd=_deg_knots(ak, av),
                            inputs={"dr": knots(T, dr), "da": knots(T, da)},
                            gates={"yaw": knots(T, lambda tk: 0 * tk), "roll": knots(T, lambda tk: 0.4 + 0 * tk),
                                   "alpha": _release(t1 + 44.0, T)})
    if name == "stall-dynamic":
        T = 32.0
        ak, av, gk, gv = [0.0], [np.nan], [0.0], [0.0]
        for t0, hold in ((5.0 + jit(), float(rng.uniform(1.9, 2.1))), (19.0 + jit(), float(rng.uniform(1.7, 1.9)))):
            ak += [t0, t0 + 0.3, t0 + 0.3 + hold, t0 + 1.8 + hold, t0 + 8.0]
            av += [np.nan, 26.0, 26.0, 4.0, np.nan]
            gk += [t0 - 0.5, t0 - 0.2, t0 + 3.5 + hold, t0 + 5.0 + hold]  # the pitch-attitude hold before and after
            gv += [0.0, 1.0, 1.0, 0.0]
        ak.append(T)
        av.append(np.nan)
        gk.append(T)
        gv.append(0.0)
        gains = replace(PilotGains(), K_alpha=1.5, Ki_alpha=2.0, K_qa=0.3, theta_max=radians(40.0))
        return ManeuverPlan(full, "stall", "dynamic (accelerated) stalls: two rapid pulls to full up elevator, held about 2 s",
                            1.45 * Vs, h0, psi0, T, alpha_cmd=_deg_knots(ak, av), gains=gains,
                            gates={"alpha": (np.array(gk), np.array(gv))})
    if name == "stall-deep-lateral":
        T = 44.0
        t1 = T0 + 1.5 + jit()
        ak = [0.0, t1, t1 + 8.0, t1 + 12.0]
        av = [np.nan, np.nan, 14.0, 20.0]
        for k in range(6):
            ak.append(t1 + 15.0 + 3.0 * k)
            av.append(float(rng.uniform(17.0, 23.0)))
        ak += [t1 + 36.0, t1 + 39.0, T]
        av += [20.0, 5.0, 5.0]
        live = lambda tk: _taper(tk, t1 + 6.0, t1 + 37.0)  # noqa: E731
        return ManeuverPlan(full, "stall", "deep stall (17-23 deg) with random aileron and rudder inputs (multisines)", 1.3 * Vs, h0, psi0, T,
                            alpha_cmd=_deg_knots(ak, av),
                            inputs={"da": knots(T, lambda tk: live(tk) * _multisine(tk, rng, 0.15, 1.2, 6, 10.0 * _DEG)),
                                    "dr": knots(T, lambda tk: live(tk) * _multisine(tk, rng, 0.15, 1.0, 6, 20.0 * _DEG)),
                                    "de": knots(T, lambda tk: live(tk) * _multisine(tk, rng, 0.2, 1.2, 5, 1.0 * _DEG))},
                            gates={"yaw": knots(T, lambda tk: 0.3 + 0 * tk), "roll": knots(T, lambda tk: 0.5 + 0 * tk),
                                   "alpha": _release(t1 + 40.0, T)})
    raise KeyError(f"no maneuver '{name}' (campaign: {', '.join(CAMPAIGN)})")


def _release(t_release, T, ramp=1.5):
    """The alpha-loop gate: 1 until ``t_release``, then over ``ramp`` seconds to 0 (the pitch-attitude hold)."""
    if t_release + ramp >= T:
        return np.array([0.0, T]), np.array([1.0, 1.0])
    return np.array([0.0, t_release, t_release + ramp, T]), np.array([1.0, 1.0, 0.0, 0.0])


def _deg_knots(t, alpha_deg):
    return np.asarray(t, float), np.radians(np.asarray(alpha_deg, float))


def shortened(plan: ManeuverPlan, seconds: float) -> ManeuverPlan:
    """``plan`` cut to ``seconds`` [s] in all (trim segment included); its schedules are kept as they are."""
    if seconds <= plan.trim_seconds:
        raise ValueError(f"{seconds} s: a maneuver needs more than its {plan.trim_seconds} s trim segment")
    return replace(plan, duration=min(plan.duration, float(seconds)))


# ---------------------------------------------------------------------------
# the flown campaign


@dataclass(frozen=True)
class FlownManeuver:
    """One flown maneuver: its plan and trim, the log, the truth at the samples, calibration and noise.

    ``record`` holds every recorded JSBSim property at every frame (``keep_record=True``), ``frames`` the
    frame of each logged sample.
    """

    plan: ManeuverPlan
    trim: Trim
    log: Maneuver
    truth: Mapping[str, np.ndarray]
    truth_units: Mapping[str, str]
    calibration: Mapping[str, float]
    noise_sigma: Mapping[str, float]
    frames: np.ndarray
    record: Mapping[str, np.ndarray] | None = None

    @property
    def name(self) -> str:
        return self.log.name


@dataclass(frozen=True)
class JSBSimCampaign:
    """A flown campaign: the Aircraft file's aircraft, the maneuvers, and how they were made."""

    aircraft: Aircraft
    jsbsim: JSBSimAircraft
    sensors: SensorSettings
    seed: int
    stall_speed: float  # [m/s] at CAMPAIGN_ALTITUDE
    maneuvers: tuple[FlownManeuver, ...]

    def coverage(self) -> dict:
        """Alpha and beta (asin(v/V)) ranges of JSBSim's truth over all logged samples [deg] and Table-1 counts."""
        alpha = np.concatenate([m.truth["alpha"] for m in self.maneuvers])
        beta = np.concatenate([m.truth["beta"] for m in self.maneuvers])
        grid = SubspaceGrid.from_config(self.aircraft.subspaces)
        counts = grid.count(alpha, beta)
        return {"alpha_deg": [float(np.degrees(alpha.min())), float(np.degrees(alpha.max()))],
                "beta_deg": [float(np.degrees(beta.min())), float(np.degrees(beta.max()))],
                "samples": int(alpha.size),
                "samples_beyond_CL_peak": int(np.count_nonzero(alpha > 0.21)),
                "table1_counts": counts.as_dict(), "table1_text": counts.format()}

    def describe(self) -> dict:
        """``truth.json``: everything needed to know (and redo) what was flown."""
        ac = self.jsbsim
        return {
            "generator": "benchmarks/jsbsim_campaign.py",
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "seed": self.seed,
            "jsbsim": {"version": ac.version, "root": str(ac.root), "model": ac.model, "xml": str(ac.xml_path),
                       "xml_sha256": ac.xml_sha256, "rate_hz": ac.rate_hz,
                       "integrators": {k: ac.fdm[f"simulation/integrator/{k}"] for k in (
                           "rate/rotational", "rate/translational", "position/rotational", "position/translational")}},
            "loading": asdict(ac.loading),
            "mass_properties": {"mass_kg": ac.mass, "inertia_kg_m2": ac.inertia, "cg_in": ac.cg_in.tolist(),
                                "aero_rp_in": ac.rp_in.tolist(), "aero_reference_body_m": ac.aero_reference.tolist()},
            "stall_speed_m_s": self.stall_speed,
            "controls": [{"control": c.control, "command": c.command, "position": c.position, "sign": c.sign,
                          "range_rad": list(ac.control_range(c.control))} for c in CONTROLS],
            "alphadot_terms": [{"function": t.function, "axis": t.axis, "factors": list(t.properties),
                                "constant": t.constant} for t in ac.alphadot_terms],
            "alphadot_derivatives": ac.alphadot_derivatives(),
            "sensors": _jsonable(asdict(self.sensors)),
            "maneuvers": [{**m.plan.describe(), "samples": m.log.n,
                           "trim": {"V_m_s": m.trim.V, "h_m": m.trim.h, "alpha_rad": m.trim.alpha, "de_rad": m.trim.de,
                                    "gamma_rad": m.trim.gamma, "theta_rad": m.trim.theta, "residual": list(m.trim.residual)},
                           "seeds": {"inputs": [self.seed, i], "sensors": [self.seed, i, 1]},
                           "calibration": dict(m.calibration), "noise_sigma": dict(m.noise_sigma),
                           "alpha_deg": [float(np.degrees(m.truth["alpha"].min())), float(np.degrees(m.truth["alpha"].max()))],
                           "beta_deg": [float(np.degrees(m.truth["beta"].min())), float(np.degrees(m.truth["beta"].max()))]}
                          for i, m in enumerate(self.maneuvers)],
            "coverage": {k: v for k, v in self.coverage().items() if k != "table1_text"},
        }


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def aircraft_file(ac: JSBSimAircraft, sensors: SensorSettings) -> Aircraft:
    """The Aircraft file v1 of the loaded JSBSim aircraft and the instrumentation, with notes on every source."""
    geo = ac.geometry()
    sens = {
        "accelerometer": {"position": list(sensors.accelerometer_position), "sigma": sensors.accelerometer_sigma},
        "gyro": {"sigma": sensors.gyro_sigma},
        "airspeed": {"position": list(sensors.airspeed_position), "sigma": sensors.airspeed_sigma},
        "vanes": {v.name: {"kind": v.kind, "position": list(v.position), "sigma": sensors.vane_sigma} for v in sensors.vanes},
        "altimeter": {"sigma": sensors.altimeter_sigma},
        "attitude": {"sigma": sensors.attitude_sigma},
    }
    if sensors.angular_accelerometers:
        sens["angular_accelerometer"] = {"sigma": sensors.angular_accelerometer_sigma}
    d = {
        "version": 1,
        "name": f"Schweizer SGS 2-33 (JSBSim {ac.model}, {ac.loading.name} loading)",
        "mass": ac.mass,
        "inertia": dict(ac.inertia),
        **geo,
        "aero_reference": [float(v) for v in ac.aero_reference],
        "engine_angular_momentum": [0.0, 0.0, 0.0],
        "controls": ["de", "da", "dr"],
        "sensors": sens,
        "filter": {},
        "notes": {
            "source": f"JSBSim {ac.version} {ac.xml_path} (sha256 {ac.xml_sha256[:12]}), loading '{ac.loading.name}': {ac.loading.description}",
            "mass": "inertia/mass-slugs x 14.5939 kg/slug (empty weight and point masses as loaded)",
            "inertia": "inertia/ixx-, iyy-, izz-slugs_ft2 x 1.35582 kg m^2 per slug ft^2, about the centre of mass in body axes; "
                       "Ixz = -inertia/ixz-slugs_ft2 (JSBSim's property is its inertia matrix element J13 = -int(x z dm), "
                       "FGMassBalance::GetIxz; the XML's ixz, if any, is read with negated_crossproduct_inertia)",
            "geometry": "metrics/Sw-sqft, bw-ft, cbarw-ft (the XML's wingarea, wingspan, chord) in SI",
            "aero_reference": "metrics/aero-rp-{x,y,z}-in (the XML's AERORP) minus inertia/cg-{x,y,z}-in, structural frame "
                              "(x aft, y right, z up) turned to body axes (x forward, y right, z down), inches x 0.0254",
            "sensors": "positions chosen for this campaign (benchmarks/jsbsim_campaign.py SensorSettings); sigmas are the noise "
                       "added to the logs, as in ebm.flighttest.sensors and the built-in Schweizer 2-32",
            "controls": "de = fcs/elevator-pos-rad, da = -fcs/left-aileron-pos-rad, dr = fcs/rudder-pos-rad (DESIGN.md signs)",
        },
    }
    return aircraft_from_dict(d, source="JSBSim aircraft")


def fly_campaign(seed: int = 0, root: str | Path | None = None, model: str = "sgs233", loading: Loading | str = "balanced",
                 sensors: SensorSettings = SensorSettings(), plans: Sequence[ManeuverPlan] | None = None,
                 rate_hz: float = 120.0, keep_record: bool = False,
                 progress: Callable[[str], None] | None = None) -> JSBSimCampaign:
    """Fly and log the campaign (module docstring); ``plans`` replaces :func:`campaign_plans`.

    Everything random follows from ``seed``: the inputs from ``default_rng([seed, index])``, the
    calibration and the noise from ``default_rng([seed, index, 1])``.
    """
    ac = JSBSimAircraft(root, model, loading, rate_hz)
    Vs = ac.stall_speed()
    plans = campaign_plans(seed, Vs) if plans is None else list(plans)
    aircraft = aircraft_file(ac, sensors)
    out = []
    for i, plan in enumerate(plans):
        if progress:
            progress(plan.name)
        trim = trim_glide(ac, plan.V_trim, plan.h0, plan.psi0)
        rec = fly(ac, plan, trim)
        rng = np.random.default_rng([seed, i, 1])
        cal = draw_calibration(sensors, rng)
        t, channels, noise, frames = sense(rec, sensors, ac, cal, rng)
        truth, units = truth_table(rec, frames, ac)
        order = ["ax", "ay", "az"] + (["pdot", "qdot", "rdot"] if sensors.angular_accelerometers else []) + \
            ["p", "q", "r", "V"] + [v.name for v in sensors.vanes] + ["h", "de", "da", "dr", "phi", "theta", "psi"]
        log = Maneuver(
            name=plan.name, t=t, channels={k: channels[k] for k in order},
            units={k: _SI[channel_kind(k)] for k in order},
            metadata={"maneuver": plan.name, "description": plan.description, "aircraft": aircraft.name,
                      "trim_seconds": f"{plan.trim_seconds:g}", "sample_rate_hz": f"{sensors.sample_rate_hz:g}",
                      "source": f"JSBSim {ac.version} {ac.model}: benchmarks/jsbsim_campaign.py --seed {seed}"},
            source=f"JSBSim {plan.name}", column_order=tuple(order))
        out.append(FlownManeuver(plan, trim, log, truth, units, cal, noise, frames, rec if keep_record else None))
    return JSBSimCampaign(aircraft, ac, sensors, seed, Vs, tuple(out))


_SI = {"accelerometer": "m/s^2", "angular_accelerometer": "rad/s^2", "gyro": "rad/s", "airspeed": "m/s",
       "altimeter": "m", "control": "rad", "phi": "rad", "theta": "rad", "psi": "rad", "vane": "rad"}


def write_campaign(out_dir: str | Path, campaign: JSBSimCampaign, force: bool = False) -> dict[str, list[Path]]:
    """Write ``logs/``, ``truth/``, ``aircraft.json`` and ``truth.json`` (module docstring).

    Raises
    ------
    FileExistsError
        ``out_dir`` already holds a campaign and ``force`` is false.
    """
    out = Path(out_dir)
    if not force and any((out / n).exists() for n in ("logs", "truth", "aircraft.json", "truth.json")):
        raise FileExistsError(f"{out} already holds a campaign; pass force=True (--force) to replace it")
    for sub in ("logs", "truth"):
        if (out / sub).is_dir():
            shutil.rmtree(out / sub)
    written = {"logs": [], "truth": [], "aircraft": [], "campaign": []}
    written["aircraft"].append(write_aircraft(out / "aircraft.json", campaign.aircraft))
    for m in campaign.maneuvers:
        written["logs"].append(write_maneuver_log(out / "logs" / f"{m.name}.csv", m.log))
        written["truth"].append(write_table(out / "truth" / f"{m.name}.csv", dict(m.truth), dict(m.truth_units),
                                            metadata={"maneuver": m.name, "content": "JSBSim's state and true aerodynamic "
                                                      "coefficients at the log's sample times (moments about aero_reference)"}))
    written["campaign"].append(write_json(out / "truth.json", campaign.describe()))
    return written


# ---------------------------------------------------------------------------
# command line


def _vector(text: str) -> tuple[float, float, float]:
    parts = [float(v) for v in text.split(",")]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"{text!r}: give x,y,z in metres")
    return tuple(parts)  # type: ignore[return-value]


def _vane(text: str) -> VaneSpec:
    try:
        name, pos = text.split(":", 1)
        return VaneSpec(name, name.split("_")[0], _vector(pos))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give NAME:x,y,z, e.g. alpha_r:1.0,6.5,-0.7") from None


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="See the module docstring for the maneuvers, sensors and truth.")
    ap.add_argument("--out", required=True, type=Path, help="output folder (logs/, truth/, aircraft.json, truth.json)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the inputs, calibrations and noise (default 0)")
    ap.add_argument("--force", action="store_true", help="replace a campaign already in --out")
    ap.add_argument("--aircraft-root", type=Path, default=None,
                    help="a JSBSim root folder holding aircraft/MODEL/MODEL.xml (default: the jsbsim package's)")
    ap.add_argument("--model", default="sgs233", help="the aircraft's name under aircraft/ (default sgs233)")
    ap.add_argument("--loading", choices=sorted(LOADINGS), default="balanced", help="point-mass loading (default balanced)")
    ap.add_argument("--rate-hz", type=float, default=120.0, help="JSBSim's integration rate (default 120, a multiple of 20)")
    ap.add_argument("--maneuvers", default=None, help="comma-separated numbers or names of the maneuvers to fly (default all 15)")
    ap.add_argument("--seconds", type=float, default=None, help="cut every maneuver to this many seconds (trim segment included)")
    s0 = SensorSettings()
    ap.add_argument("--accelerometer-position", type=_vector, default=s0.accelerometer_position, help="x,y,z [m] from the cg")
    ap.add_argument("--airspeed-position", type=_vector, default=s0.airspeed_position, help="x,y,z [m] from the cg")
    ap.add_argument("--vane", type=_vane, action="append", default=None,
                    help="NAME:x,y,z [m], repeatable (replaces the default alpha_r, alpha_l, beta_r)")
    ap.add_argument("--noise-scale", type=float, default=1.0, help="factor on every noise sigma (0: noise-free)")
    ap.add_argument("--gyro-bias-deg-s", type=float, default=np.degrees(s0.gyro_bias_sigma), help="sigma of the gyro biases [deg/s]")
    ap.add_argument("--vane-bias-deg", type=float, default=np.degrees(s0.vane_bias_sigma), help="sigma of the vane biases [deg]")
    ap.add_argument("--vane-scale", type=float, default=s0.vane_scale_sigma, help="sigma of the vane scale factors [-]")
    ap.add_argument("--no-quantization", action="store_true", help="no 12-bit quantisation")
    ap.add_argument("--no-presample-filter", action="store_true", help="no 6.5 Hz Bessel presampling filter")
    ap.add_argument("--angular-accelerometers", action="store_true", help="also log pdot, qdot, rdot")
    a = ap.parse_args(argv)
    sensors = SensorSettings(
        accelerometer_position=a.accelerometer_position, airspeed_position=a.airspeed_position,
        vanes=tuple(a.vane) if a.vane else s0.vanes, noise_scale=a.noise_scale,
        gyro_bias_sigma=radians(a.gyro_bias_deg_s), vane_bias_sigma=radians(a.vane_bias_deg), vane_scale_sigma=a.vane_scale,
        quantization_bits=None if a.no_quantization else s0.quantization_bits,
        presample_cutoff_hz=None if a.no_presample_filter else s0.presample_cutoff_hz,
        angular_accelerometers=a.angular_accelerometers)
    plans = None
    if a.maneuvers or a.seconds:
        ac = JSBSimAircraft(a.aircraft_root, a.model, a.loading, a.rate_hz)
        plans = campaign_plans(a.seed, ac.stall_speed())
        if a.maneuvers:
            want = [w.strip() for w in a.maneuvers.split(",") if w.strip()]
            plans = [p for p in plans if any(p.name.startswith(w.zfill(2) + "-") or p.name == w or p.name[3:] == w for w in want)]
            if not plans:
                ap.error(f"--maneuvers {a.maneuvers}: none of {', '.join(CAMPAIGN)}")
        if a.seconds:
            plans = [shortened(p, a.seconds) for p in plans]
    try:
        c = fly_campaign(a.seed, a.aircraft_root, a.model, a.loading, sensors, plans, a.rate_hz,
                         progress=lambda name: print(f"flying {name}", file=sys.stderr))
        write_campaign(a.out, c, a.force)
    except (CampaignError, FileExistsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    cov = c.coverage()
    print(f"{len(c.maneuvers)} maneuvers, {cov['samples']} samples written to {a.out}")
    print(f"alpha {cov['alpha_deg'][0]:.1f} .. {cov['alpha_deg'][1]:.1f} deg ({cov['samples_beyond_CL_peak']} samples beyond "
          f"the CL peak at 0.21 rad), beta {cov['beta_deg'][0]:.1f} .. {cov['beta_deg'][1]:.1f} deg")
    print(cov["table1_text"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
