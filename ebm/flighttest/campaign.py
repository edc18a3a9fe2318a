"""A synthetic flight-test campaign: maneuvers flown by the truth simulator and logged by the sensors.

:func:`simulate_campaign` returns a :class:`Campaign` with, per maneuver, the
Maneuver log (what a user would upload) and the truth at the sample times:
every estimation state by name (so a smoothed history can be compared with
it column by column), the true coefficients and flight condition, and the
calibration constants.  Writing it to disk is :func:`ebm.io.write_campaign`.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from ..frozen import FrozenMap

import numpy as np

from ..aircraft import Aircraft
from ..builtin_aircraft import builtin_aircraft
from ..dynamics import DynamicsParams, specific_moments_from_rates
from ..frames import euler_from_quat
from ..maneuver import ATTITUDE_CHANNELS, Maneuver, channel_quantity
from ..measurements import measurement_channels
from ..subspaces import SampleCounts, SubspaceGrid
from ..units import SI_UNIT
from .aero import TRUTH_AERO, SeparatedFlowAero
from .effects import Effect
from .maneuvers import ManeuverProgram, campaign_programs
from .sensors import Sensed, SensorModel, draw_calibration, presample_filter, sense
from .simulator import SimConfig, SimHistory, Trim, TruthModel, simulate

__all__ = ["Campaign", "SimulatedManeuver", "simulate_campaign", "truth_table", "truth_columns", "presampled_truth", "DEFAULT_MANEUVERS", "CAMPAIGN_ALTITUDE"]

#: The paper's 15 maneuvers and the all-attitude loop.
DEFAULT_MANEUVERS = 16
#: Altitude [m] at which the trim speeds are scaled to the stall speed.
CAMPAIGN_ALTITUDE = 2200.0


@dataclass(frozen=True)
class SimulatedManeuver:
    """One simulated maneuver: its program, the log, the truth at the sample times, the calibrations.

    ``truth`` maps column names to arrays (n,) at the log's sample times with
    units in ``truth_units``; ``history`` is the simulation-rate truth when kept.
    """

    program: ManeuverProgram
    log: Maneuver
    truth: Mapping[str, np.ndarray]
    truth_units: Mapping[str, str]
    calibration: Mapping[str, float]
    sensed: Sensed
    trim: Trim
    history: SimHistory | None = None

    @property
    def name(self) -> str:
        return self.log.name


@dataclass(frozen=True)
class Campaign:
    """A whole synthetic campaign and how it was made."""

    aircraft: Aircraft  # what the aircraft file says
    true_aircraft: Aircraft  # what the simulator flew (effects applied)
    aero: SeparatedFlowAero
    effects: tuple[Effect, ...]
    sensors: SensorModel
    sim: SimConfig
    seed: int
    stall_speed: float  # [m/s] true airspeed at CAMPAIGN_ALTITUDE
    maneuvers: tuple[SimulatedManeuver, ...] = field(default_factory=tuple)

    def sample_counts(self) -> SampleCounts:
        """Table-1 sample counts of the true alpha and beta (asin(v/V)) of all samples."""
        grid = SubspaceGrid.from_config(self.aircraft.subspaces)
        alpha = np.concatenate([m.truth["alpha"] for m in self.maneuvers])
        beta = np.concatenate([m.truth["beta"] for m in self.maneuvers])
        return grid.count(alpha, beta)

    def describe(self) -> dict:
        """How the campaign was made (JSON-ready): seed, effects, settings, per-maneuver calibrations."""
        return {
            "generator": "ebm simulate",
            "seed": self.seed,
            "aircraft": self.aircraft.name,
            "stall_speed_m_s": self.stall_speed,
            "effects": [e.to_dict() for e in self.effects],
            "aero_model": self.aero.to_dict(),
            "sensors": {f.name: (dict(getattr(self.sensors, f.name)) if f.name == "ranges" else getattr(self.sensors, f.name))
                        for f in fields(self.sensors)},
            "simulation": {"rate_hz": self.sim.rate_hz, "actuator_tau_s": self.sim.actuator_tau,
                           "control_limits_rad": {c: list(self.sim.limits(c)) for c in self.aircraft.controls}},
            "maneuvers": [
                {
                    "name": m.name, "kind": m.program.kind, "description": m.program.description,
                    "samples": m.log.n, "trim_seconds": m.program.trim_seconds,
                    "trim": {"V_m_s": m.trim.V, "h_m": m.trim.h, "alpha_rad": m.trim.alpha, "theta_rad": m.trim.theta,
                             "controls_rad": dict(m.trim.controls)},
                    "calibration": dict(m.calibration),
                    "noise_sigma": dict(m.sensed.noise_sigma),
                    "quantization_lsb": dict(m.sensed.lsb),
                    "clipped_samples": {k: v for k, v in m.sensed.clipped.items() if v},
                }
                for m in self.maneuvers
            ],
        }


def truth_table(hist: SimHistory, sensed: Sensed, file_aircraft: Aircraft, calibration: Mapping[str, float]) -> tuple[dict, dict]:
    """Truth columns at the sample times and their units (see :func:`truth_columns`)."""
    cols, units = truth_columns(hist, file_aircraft, calibration)
    return {k: v[sensed.sample_index] for k, v in cols.items()}, units


def truth_columns(hist: SimHistory, file_aircraft: Aircraft, calibration: Mapping[str, float]) -> tuple[dict, dict]:
    """Truth columns at the simulation rate and their units.

    Besides the flight condition and the true coefficients, it holds every
    estimation state by name.  X, Y, Z are the true specific non-gravitational
    forces at the centre of mass; L, M, N are what Eq. (2) with the *aircraft
    file's* inertia needs to reproduce the true angular accelerations (equal
    to the definitions under Eq. 2 when the file is right); their first and
    second derivatives are numerical (central differences at the simulation rate).
    """
    L = hist.layout
    X = hist.X
    a = hist.aux
    t = hist.t
    omega = X[:, L.RATES]
    Ls, Ms, Ns = specific_moments_from_rates(omega, a["omega_dot"], DynamicsParams.from_aircraft(file_aircraft)).T
    fm = {"X": a["f_cg"][:, 0], "Y": a["f_cg"][:, 1], "Z": a["f_cg"][:, 2], "L": Ls, "M": Ms, "N": Ns}
    cols: dict[str, np.ndarray] = {"t": t}
    units: dict[str, str] = {"t": "s"}

    def add(name, values, unit):
        cols[name] = np.asarray(values)
        units[name] = unit

    for k, n in enumerate(("u", "v", "w")):
        add(n, X[:, L.VEL][:, k], "m/s")
    for k, n in enumerate(("p", "q", "r")):
        add(n, omega[:, k], "rad/s")
    for k in range(4):
        add(f"q{k}", X[:, L.QUAT][:, k], "-")
    add("z", X[:, L.IDOWN], "m")
    for name, v in fm.items():
        unit = "m/s^2" if name in "XYZ" else "rad/s^2"
        d1 = np.gradient(v, t)
        d2 = np.gradient(d1, t)
        add(name, v, unit)
        add(f"{name}_dot", d1, unit.replace("^2", "^3"))
        add(f"{name}_ddot", d2, unit.replace("^2", "^4"))
    for k, v in calibration.items():
        add(k, np.full(t.shape, v), "rad/s" if k.startswith("b_") else ("-" if k.endswith("_scale") else "rad"))
    add("north", X[:, L.POS][:, 0], "m")
    add("east", X[:, L.POS][:, 1], "m")
    add("h", -X[:, L.IDOWN], "m")
    phi, theta, psi = euler_from_quat(X[:, L.QUAT])
    add("phi", phi, "rad")
    add("theta", theta, "rad")
    add("psi", psi, "rad")
    add("V", a["V"], "m/s")
    add("alpha", a["alpha"], "rad")
    add("beta", a["beta"], "rad")
    add("beta_atan", np.arctan2(X[:, L.VEL][:, 1], X[:, L.VEL][:, 0]), "rad")
    add("alpha_dot", a["alpha_dot"], "rad/s")
    for n in ("p_hat", "q_hat", "r_hat"):
        add(n, a[n], "-")
    add("qbar", a["qbar"], "Pa")
    add("rho", a["rho"], "kg/m^3")
    for n in ("CX", "CY", "CZ", "Cl", "Cm", "Cn", "CL", "CD", "CC"):
        add(n, a[n], "-")
    add("x_sep", a["x_sep"], "-")
    for ctl in file_aircraft.controls:
        add(ctl, X[:, L.control_index(ctl)], "rad")
    for k, n in enumerate(L.names[L.EXTRA]):
        add(n, X[:, L.EXTRA][:, k], "-")
    return cols, units


def presampled_truth(campaign: Campaign, maneuver: SimulatedManeuver) -> dict:
    """The truth as the instrumentation sees it: every truth column through the presampling filter, at the samples.

    The data system filters every channel identically (6.5 Hz Bessel, about
    25 ms of delay), so the states an estimator can recover from the log are
    those of the filtered motion; this is the reference to judge it against.
    The quaternion is filtered component-wise and renormalised.  Needs the
    simulation-rate history (``simulate_campaign(..., keep_history=True)``).
    """
    if maneuver.history is None:
        raise ValueError(f"{maneuver.name}: simulated without keep_history=True; the simulation-rate truth is needed")
    cutoff = campaign.sensors.presample_cutoff_hz
    cols, _ = truth_columns(maneuver.history, campaign.aircraft, maneuver.calibration)
    idx = maneuver.sensed.sample_index
    t = maneuver.history.t
    out = {k: (presample_filter(t, v, cutoff) if cutoff else v)[idx] for k, v in cols.items()}
    q = np.stack([out[f"q{k}"] for k in range(4)], axis=-1)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    for k in range(4):
        out[f"q{k}"] = q[:, k]
    return out


def simulate_campaign(
    aircraft: Aircraft | None = None,
    aero: SeparatedFlowAero | None = None,
    n_maneuvers: int = DEFAULT_MANEUVERS,
    seed: int = 0,
    effects: Sequence[Effect] = (),
    sensors: SensorModel = SensorModel(),
    sim: SimConfig = SimConfig(),
    keep_history: bool = False,
    programs: Sequence[ManeuverProgram] | None = None,
    progress: Callable[[int, int], None] | None = None,
    maneuver_seconds: float = 25.0,
    trim_seconds: float = 3.0,
) -> Campaign:
    """Simulate and log a campaign (default: the Schweizer 2-32, the paper's 15 maneuvers and a loop).

    Parameters
    ----------
    aircraft : the aircraft file's aircraft (default the built-in Schweizer 2-32).
    aero : truth aerodynamics (default the 2-32's nonlinear model).
    n_maneuvers : how many maneuvers of the default campaign (16 = the paper's 15 and the loop).
    seed : everything random follows from it (maneuver inputs, calibrations, noise).
    effects : concealed effects, applied to the truth only.
    keep_history : keep the simulation-rate truth of each maneuver.
    programs : fly these instead of the default campaign.
    progress : called with (step, total steps) during the integration.
    maneuver_seconds, trim_seconds : length of each maneuver after its trim segment, and of the trim segment [s].
    """
    if n_maneuvers < 1:
        raise ValueError(f"n_maneuvers = {n_maneuvers}: need at least 1")
    aircraft = builtin_aircraft() if aircraft is None else aircraft
    aero = TRUTH_AERO["schweizer-2-32"]() if aero is None else aero
    model = TruthModel(aircraft, aero, effects, sim)
    Vs = model.stall_speed(CAMPAIGN_ALTITUDE)
    if programs is None:
        programs = campaign_programs(n_maneuvers, seed, Vs, aircraft.controls, trim_seconds, maneuver_seconds)
    histories = simulate(model, programs, progress)
    out = []
    for i, (prog, hist) in enumerate(zip(programs, histories)):
        rng = np.random.default_rng([seed, i, 1])
        cal = draw_calibration(aircraft, sensors, rng)
        sensed = sense(hist, model.aircraft, aircraft, cal, sensors, effects, rng)
        truth, units = truth_table(hist, sensed, aircraft, cal)
        name = f"{i + 1:02d}-{prog.name}"
        channels = dict(sensed.channels)
        order = _log_order(channels, aircraft)
        extra_units = {}
        for e in effects:
            for ch, (values, unit) in e.extra_channels(sensed.t, truth, rng).items():
                if ch in channels or channel_quantity(ch, aircraft.controls) is not None:
                    raise ValueError(f"effect '{e.name}' adds channel '{ch}', which is a canonical or existing channel")
                channels[ch] = np.asarray(values, dtype=float)
                extra_units[ch] = unit
                order.append(ch)
                truth[ch] = channels[ch]
                units[ch] = unit
        log = Maneuver(
            name=name,
            t=sensed.t,
            channels={k: channels[k] for k in order},
            units={k: extra_units.get(k) or _si_unit(k) for k in order},
            metadata={
                "maneuver": name,
                "description": prog.description,
                "aircraft": aircraft.name,
                "trim_seconds": f"{prog.trim_seconds:g}",
                "sample_rate_hz": f"{sensors.sample_rate_hz:g}",
                "source": f"synthetic: ebm simulate --seed {seed}",
            },
            source=f"simulated {name}",
            column_order=tuple(order),
            control_names=aircraft.controls,
        )
        out.append(SimulatedManeuver(prog, log, FrozenMap(truth), FrozenMap(units), FrozenMap(cal),
                                     sensed, hist.trim, hist if keep_history else None))
    return Campaign(aircraft, model.aircraft, aero, tuple(effects), sensors, sim, seed, Vs, tuple(out))


def _log_order(channels: Mapping[str, np.ndarray], aircraft: Aircraft) -> list[str]:
    """Measurements in vector order, then the controls and the attitude reference."""
    order = list(measurement_channels(aircraft, channels))
    return order + [c for c in aircraft.controls if c in channels] + [c for c in ATTITUDE_CHANNELS if c in channels]


def _si_unit(channel: str) -> str:
    return SI_UNIT[channel_quantity(channel)]
