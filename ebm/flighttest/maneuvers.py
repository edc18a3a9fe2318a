"""Maneuvers of a synthetic flight-test campaign, flown by a simple pilot model.

The paper's campaign (section "Flight Test Summary"): elevator pumping (short
period), aileron and rudder pumping (Dutch roll), rudder pumping, and twelve
maneuvers in which "the three controls were moved in a random fashion while
driving the sailplane into a stall", seven of them stalls with post-stall
gyrations.  Added: an all-attitude loop through 90 deg pitch, which Euler
angles cannot follow.  Each maneuver starts with a quiet trim segment.

A maneuver is a :class:`ManeuverProgram`: targets for angle of attack,
sideslip and bank angle and open-loop control perturbations, all as
piecewise-linear schedules, flown by :class:`Pilot`, a proportional-integral
pilot whose gains are scheduled with dynamic pressure.  The logged controls
are what this pilot did, random inputs included.

Everything is drawn from ``numpy.random.default_rng([seed, index])``, so a
maneuver depends only on the seed and its position in the campaign.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from math import radians

import numpy as np

from ..frames import dcm_body_from_ned, euler_from_quat

__all__ = ["ManeuverProgram", "PilotGains", "Pilot", "campaign_programs", "PAPER_CAMPAIGN", "Schedule"]

_DEG = np.pi / 180.0


@dataclass(frozen=True)
class Schedule:
    """A piecewise-linear signal: knots ``t`` (k,) [s] and ``values`` (k,) or (k, m); held at the ends."""

    t: np.ndarray
    values: np.ndarray

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        v = np.asarray(self.values, dtype=float)
        if v.ndim == 1:
            return np.interp(t, self.t, v)
        return np.stack([np.interp(t, self.t, v[:, j]) for j in range(v.shape[1])], axis=-1)

    @classmethod
    def constant(cls, value: float) -> "Schedule":
        return cls(np.array([0.0, 1.0]), np.array([value, value], dtype=float))


@dataclass(frozen=True)
class PilotGains:
    """Gains of :class:`Pilot` at the trim dynamic pressure (scaled by qbar_trim / qbar in flight).

    Elevator ``de = de_trim + K_alpha e_a + Ki_alpha int(e_a) + K_q q``,  e_a = alpha - alpha_cmd;
    aileron ``da = K_phi e_phi + K_p p``, e_phi = phi - phi_cmd (or the roll error out of the
    loop plane); rudder ``dr = K_beta e_b + Ki_beta int(e_b)``, e_b = beta_cmd - beta.
    Like a test pilot the model keeps the pitch attitude within ``theta_min .. theta_max``
    (not in the loop): beyond them the alpha command is moved by ``K_theta`` times the excess.
    Units: rad/rad, 1/s, s.
    """

    K_alpha: float = 1.0
    Ki_alpha: float = 1.5
    K_q: float = 0.4
    K_phi: float = 0.8
    K_p: float = 0.3
    K_beta: float = 1.2
    Ki_beta: float = 1.5
    K_theta: float = 3.0  # alpha command given up per rad of pitch attitude beyond the limits
    theta_max: float = radians(30.0)
    theta_min: float = radians(-35.0)


@dataclass(frozen=True)
class ManeuverProgram:
    """What the pilot flies in one maneuver.

    Times are from the start of the log; the first ``trim_seconds`` are a quiet
    steady glide.  Angles in rad; a NaN knot of ``alpha_cmd`` stands for the
    trim angle of attack; ``perturbation`` holds one column per control in
    ``controls`` order.
    """

    name: str
    kind: str
    description: str
    V_trim: float  # [m/s]
    h0: float  # [m]
    psi0: float  # [rad]
    trim_seconds: float
    duration: float  # total, trim included [s]
    alpha_cmd: Schedule  # NaN knots mean "the trim alpha"
    beta_cmd: Schedule
    phi_cmd: Schedule
    perturbation: Schedule
    controls: tuple[str, ...]
    gains: PilotGains = field(default_factory=PilotGains)
    roll_mode: str = "bank"  # 'bank' (hold phi_cmd) or 'plane' (keep the wings level in the loop plane)


class Pilot:
    """The pilot of a batch of maneuvers: commands from the current truth state, held over a step.

    Schedules are evaluated once on the simulation grid ``t_grid`` [s].
    """

    def __init__(self, programs: Sequence[ManeuverProgram], trims, layout, limits, t_grid: np.ndarray):
        self.programs = tuple(programs)
        self.layout = layout
        self.dt = float(t_grid[1] - t_grid[0])
        B = len(programs)
        self.controls = programs[0].controls
        self.lo = np.array([limits(c)[0] for c in self.controls])
        self.hi = np.array([limits(c)[1] for c in self.controls])
        self.trim_de = np.array([t.controls["de"] for t in trims])
        self.alpha_cmd = np.stack(
            [Schedule(p.alpha_cmd.t, np.where(np.isnan(p.alpha_cmd.values), tr.alpha, p.alpha_cmd.values))(t_grid)
             for p, tr in zip(programs, trims)], axis=1)
        self.beta_cmd = np.stack([p.beta_cmd(t_grid) for p in programs], axis=1)
        self.phi_cmd = np.stack([p.phi_cmd(t_grid) for p in programs], axis=1)
        self.pert = np.stack([p.perturbation(t_grid) for p in programs], axis=1)  # (n_t, B, n_u)
        self.qbar_trim = None
        self.i_alpha = np.zeros(B)
        self.i_beta = np.zeros(B)
        for name in PilotGains.__dataclass_fields__:
            setattr(self, name, np.array([getattr(p.gains, name) for p in programs]))
        self.plane = np.array([p.roll_mode == "plane" for p in programs])
        # the loop plane is spanned by the initial heading and down; its normal is the initial right wing
        self.e_ref = np.stack([[np.cos(p.psi0 + np.pi / 2), np.sin(p.psi0 + np.pi / 2), 0.0] for p in programs])
        self.ide = self.controls.index("de")
        self.ida = self.controls.index("da")
        self.idr = self.controls.index("dr")

    def command(self, k: int, X: np.ndarray, ctx) -> np.ndarray:
        """Actuator commands (B, n_controls) [rad] at grid step ``k`` for truth states ``X``."""
        L = self.layout
        if self.qbar_trim is None:
            self.qbar_trim = ctx.qbar.copy()
        s = np.clip(self.qbar_trim / ctx.qbar, 0.25, 4.0)
        pert = self.pert[k]
        p_, q_, r_ = X[:, L.RATES].T
        quat = X[:, L.QUAT]
        phi, theta, _ = euler_from_quat(quat)
        e_bank = np.angle(np.exp(1j * (phi - self.phi_cmd[k])))
        limit = self.K_theta * (np.maximum(theta - self.theta_max, 0.0) - np.maximum(self.theta_min - theta, 0.0))
        limit = np.where(self.plane, 0.0, limit)
        z_b = dcm_body_from_ned(quat)[:, 2, :]  # body z axis in NED
        # roll error out of the loop plane: -z_b . e_ref = sin(phi) in upright flight, like the bank error
        e_plane = -np.einsum("bi,bi->b", z_b, self.e_ref)
        e_phi = np.where(self.plane, e_plane, e_bank)
        e_a = ctx.alpha - (self.alpha_cmd[k] - limit)
        e_b = self.beta_cmd[k] - ctx.beta
        cmd = pert.copy()
        cmd[:, self.ide] += self.trim_de + s * (self.K_alpha * e_a + self.Ki_alpha * self.i_alpha + self.K_q * q_)
        cmd[:, self.ida] += s * (self.K_phi * e_phi + self.K_p * p_)
        cmd[:, self.idr] += s * (self.K_beta * e_b + self.Ki_beta * self.i_beta)
        sat = np.clip(cmd, self.lo, self.hi)
        # conditional integration: no wind-up while the surface is saturated
        free_e = sat[:, self.ide] == cmd[:, self.ide]
        free_r = sat[:, self.idr] == cmd[:, self.idr]
        # and the integral's authority is limited (12 deg of elevator, 15 deg of rudder), as a pilot's trim is
        lim_a = np.radians(12.0) / np.maximum(self.Ki_alpha, 1e-9)
        lim_b = np.radians(15.0) / np.maximum(self.Ki_beta, 1e-9)
        self.i_alpha = np.where(free_e, np.clip(self.i_alpha + e_a * self.dt, -lim_a, lim_a), self.i_alpha)
        self.i_beta = np.where(free_r, np.clip(self.i_beta + e_b * self.dt, -lim_b, lim_b), self.i_beta)
        return sat


# ---------------------------------------------------------------------------
# signal building blocks


def _multisine(t: np.ndarray, rng, f_lo: float, f_hi: float, n: int, peak: float) -> np.ndarray:
    """Sum of ``n`` sines with random phases between f_lo and f_hi [Hz], scaled to ``peak``."""
    f = np.exp(rng.uniform(np.log(f_lo), np.log(f_hi), n))
    ph = rng.uniform(0, 2 * np.pi, n)
    amp = rng.uniform(0.5, 1.0, n) / np.sqrt(f / f_lo)
    s = (amp[None, :] * np.sin(2 * np.pi * f[None, :] * t[:, None] + ph[None, :])).sum(axis=1)
    return peak * s / np.max(np.abs(s))


def _pulses(t: np.ndarray, rng, rate: float, width: tuple[float, float], amp: float) -> np.ndarray:
    """Random doublets: ``rate`` per second on average, half-widths in ``width`` [s], amplitude ``amp``."""
    out = np.zeros_like(t)
    T = t[-1] - t[0]
    for _ in range(rng.poisson(rate * T)):
        t0 = rng.uniform(t[0], t[-1])
        w = rng.uniform(*width)
        a = amp * rng.uniform(0.6, 1.0) * rng.choice([-1.0, 1.0])
        out += a * (((t >= t0) & (t < t0 + w)).astype(float) - ((t >= t0 + w) & (t < t0 + 2 * w)).astype(float))
    return out


def _ramp_to(knots_t: list, knots_v: list, t_end: float, value: float):
    knots_t.append(t_end)
    knots_v.append(value)


def _taper(t: np.ndarray, t_start: float, t_end: float, ramp: float = 0.5) -> np.ndarray:
    """1 inside [t_start, t_end] with cosine ramps of ``ramp`` seconds, 0 outside."""
    up = np.clip((t - t_start) / ramp, 0, 1)
    down = np.clip((t_end - t) / ramp, 0, 1)
    return 0.5 * (1 - np.cos(np.pi * np.minimum(up, down)))


#: The paper's campaign in order (15 maneuvers) followed by the all-attitude loop.
PAPER_CAMPAIGN: tuple[str, ...] = (
    "elevator-pumping", "dutch-roll", "rudder-pumping",
    "random-1", "stall-1", "random-2", "stall-2", "stall-3", "random-3",
    "stall-4", "random-4", "stall-5", "stall-6", "random-5", "stall-7",
    "loop",
)

# |beta| target [deg], alpha peak [deg] and the scale of the lateral inputs of the random and stall
# maneuvers, chosen so the campaign covers the alpha/beta subspaces of Table 1 (jittered by the seed).
# stall-1 is the paper's Fig. 1 / Fig. 10 kind: into the stall and through pitch oscillations with
# mild lateral inputs, wings held level.
_RANDOM_PLAN = {
    "random-1": (3.0, 12.0, 1.0), "random-2": (7.0, 13.5, 1.0), "random-3": (11.0, 15.0, 1.0),
    "random-4": (13.5, 12.5, 1.0), "random-5": (15.0, 16.0, 1.0),
    "stall-1": (0.5, 17.0, 0.25), "stall-2": (4.0, 25.0, 1.0), "stall-3": (9.0, 23.5, 1.0), "stall-4": (6.5, 27.0, 1.0),
    "stall-5": (12.5, 25.5, 1.0), "stall-6": (14.5, 21.0, 1.0), "stall-7": (2.5, 27.0, 1.0),
}


def _name_for(index: int) -> str:
    """Name of the maneuver at ``index``: the paper's campaign, then alternating stall-8, random-6, stall-9, ..."""
    if index < len(PAPER_CAMPAIGN):
        return PAPER_CAMPAIGN[index]
    k = index - len(PAPER_CAMPAIGN)
    return f"stall-{8 + k // 2}" if k % 2 == 0 else f"random-{6 + k // 2}"


def campaign_programs(n: int, seed: int, stall_speed: float, controls: Sequence[str], trim_seconds: float = 3.0, duration: float = 25.0) -> list[ManeuverProgram]:
    """The first ``n`` maneuvers of the default campaign (16: the paper's 15 and the loop).

    ``stall_speed`` [m/s] (true airspeed at the campaign altitude) scales the trim speeds.
    Beyond 16, further random and stall maneuvers follow.
    """
    return [_program(i, _name_for(i), seed, stall_speed, tuple(controls), trim_seconds, duration) for i in range(n)]


def _program(index, name, seed, Vs, controls, T0, T) -> ManeuverProgram:
    rng = np.random.default_rng([seed, index])
    total = T0 + T
    tk = np.arange(0.0, total + 0.025, 0.05)  # perturbation knots
    nc = len(controls)
    pert = np.zeros((tk.size, nc))
    ide, ida, idr = controls.index("de"), controls.index("da"), controls.index("dr")
    live = _taper(tk, T0 + 0.5, total - 0.5)
    h0 = rng.uniform(1800.0, 2600.0)
    psi0 = rng.uniform(-np.pi, np.pi)
    gains = PilotGains()
    zero = Schedule.constant(0.0)
    at_trim = Schedule.constant(np.nan)
    kind = name.split("-")[0] if name.startswith(("random", "stall")) else name
    t_rel = tk - T0

    if name == "elevator-pumping":
        V = 1.4 * Vs
        pert[:, ide] = live * (_multisine(tk, rng, 0.2, 1.2, 6, 5.0 * _DEG) + _pulses(tk, rng, 0.15, (0.5, 1.2), 5.0 * _DEG))
        gains = PilotGains(K_alpha=0.3, Ki_alpha=0.3)
        return ManeuverProgram(name, kind, "elevator pumped to excite the short period", V, h0, psi0, T0, total,
                               at_trim, zero, zero, Schedule(tk, pert), controls, gains)
    if name == "dutch-roll":
        V = 1.8 * Vs
        f = rng.uniform(0.35, 0.5)
        ph = rng.uniform(0.3, 0.8) * np.pi
        pert[:, ida] = live * 9.0 * _DEG * np.sin(2 * np.pi * f * t_rel)
        pert[:, idr] = live * 18.0 * _DEG * np.sin(2 * np.pi * f * t_rel + ph)
        gains = PilotGains(K_phi=0.25, K_p=0.1, K_beta=0.0, Ki_beta=0.0)
        return ManeuverProgram(name, kind, "aileron and rudder pumped to excite the Dutch roll", V, h0, psi0, T0, total,
                               at_trim, zero, zero, Schedule(tk, pert), controls, gains)
    if name == "rudder-pumping":
        V = 2.1 * Vs
        f = rng.uniform(0.15, 0.25)
        pert[:, idr] = live * 11.0 * _DEG * np.clip(1.6 * np.sin(2 * np.pi * f * t_rel), -1, 1)
        gains = PilotGains(K_beta=0.0, Ki_beta=0.0)
        return ManeuverProgram(name, kind, "rudder pumped alone", V, h0, psi0, T0, total,
                               at_trim, zero, zero, Schedule(tk, pert), controls, gains)
    if name == "loop":
        V = 2.6 * Vs
        t_pull = T0 + 1.0
        a_t = [0.0, t_pull, t_pull + 1.0, t_pull + 8.5, t_pull + 10.0, total]
        a_v = [np.nan, np.nan, 9.0 * _DEG, 9.0 * _DEG, 1.0 * _DEG, 1.0 * _DEG]
        pert[:, ide] = _taper(tk, t_pull + 12.0, total - 0.5) * _pulses(tk, rng, 0.3, (0.4, 0.8), 2.0 * _DEG)
        gains = PilotGains(K_phi=1.0, K_p=0.3)
        return ManeuverProgram(name, kind, "inside loop through 90 deg pitch (all-attitude)", V, h0, psi0, T0, total,
                               Schedule(np.array(a_t), np.array(a_v)), zero, zero, Schedule(tk, pert), controls, gains,
                               roll_mode="plane")

    # random and stall maneuvers
    beta_target, alpha_peak, lateral = _RANDOM_PLAN.get(name, (rng.uniform(0, 15), rng.uniform(10, 26), 1.0))
    beta_target = max(0.0, beta_target + rng.uniform(-1.0, 1.0))
    alpha_peak = alpha_peak + rng.uniform(-1.5, 1.5)
    stall = name.startswith("stall")
    V = rng.uniform(1.35, 1.7) * Vs
    # alpha: optional push-over, ramp to the peak, hold with wander, recover, second excursion
    a_t, a_v = [0.0, T0], [None, None]
    t = T0 + rng.uniform(0.5, 1.5)
    a_t.append(t)
    a_v.append(None)
    if rng.uniform() < 0.6:
        low = rng.uniform(-2.0, 0.5)
        _ramp_to(a_t, a_v, t + 0.8, low)
        _ramp_to(a_t, a_v, t + 1.6, low)
        t += 1.6
    ramp = rng.uniform(3.0, 5.0)
    _ramp_to(a_t, a_v, t + ramp, alpha_peak)
    t += ramp
    hold = rng.uniform(5.0, 8.0) if stall else rng.uniform(2.5, 4.0)
    n_w = int(hold / 1.2)
    for k in range(n_w):
        _ramp_to(a_t, a_v, t + (k + 1) * hold / n_w, alpha_peak + rng.uniform(-2.5, 2.5))
    t += hold
    rec = rng.uniform(4.0, 7.0)
    _ramp_to(a_t, a_v, t + 2.0, rec)
    t += 2.0
    if t < total - 4.0:
        second = rng.uniform(0.5 * (rec + alpha_peak), alpha_peak)
        _ramp_to(a_t, a_v, t + 2.5, second)
        _ramp_to(a_t, a_v, min(t + 4.5, total - 1.0), rec)
    _ramp_to(a_t, a_v, total, rec)
    a_t = np.array(a_t)
    a_v = np.array([np.nan if v is None else v * _DEG for v in a_v])  # None: the trim alpha
    keep = np.concatenate([[True], np.diff(a_t) > 1e-9])
    # beta: dwell at levels up to the target, with sign changes
    b_t, b_v = [0.0, T0 + 1.0], [0.0, 0.0]
    tb = T0 + 1.0
    while tb < total - 1.0:
        dwell = rng.uniform(2.5, 5.0)
        level = beta_target * rng.choice([1.0, 1.0, 0.6, 0.3]) * rng.choice([-1.0, 1.0])
        _ramp_to(b_t, b_v, tb + 1.2, level * _DEG)
        _ramp_to(b_t, b_v, min(tb + dwell, total), level * _DEG)
        tb += dwell
    # bank: gentle random turns
    f_t = np.concatenate([[0.0, T0 + 1.0], np.linspace(T0 + 3.0, total, 5)])
    f_v = np.concatenate([[0.0, 0.0], rng.uniform(-25.0, 25.0, 5) * _DEG]) * lateral
    amp = (2.0, 4.0 * lateral, 5.0 * lateral) if not stall else (2.5, 6.0 * lateral, 7.0 * lateral)
    pert[:, ide] = live * (_multisine(tk, rng, 0.15, 1.5, 6, amp[0] * _DEG) + _pulses(tk, rng, 0.1, (0.3, 0.8), amp[0] * _DEG))
    pert[:, ida] = live * (_multisine(tk, rng, 0.15, 1.5, 6, amp[1] * _DEG) + _pulses(tk, rng, 0.1, (0.3, 0.8), amp[1] * _DEG))
    pert[:, idr] = live * (_multisine(tk, rng, 0.15, 1.2, 6, amp[2] * _DEG) + _pulses(tk, rng, 0.1, (0.3, 0.8), amp[2] * _DEG))
    gains = PilotGains(K_phi=0.5 if stall and lateral == 1.0 else 0.8, K_p=0.2 if stall and lateral == 1.0 else 0.3)
    if stall and lateral < 1.0:
        desc = "into the stall from a trimmed glide, through pitch oscillations, mild lateral inputs (paper, Figs. 1, 10)"
    elif stall:
        desc = "random three-axis inputs into a stall with post-stall gyrations"
    else:
        desc = "random three-axis inputs driving toward the stall"
    return ManeuverProgram(
        name, kind, desc, V, h0, psi0, T0, total,
        Schedule(a_t[keep], a_v[keep]), Schedule(np.array(b_t), np.array(b_v)),
        Schedule(f_t, f_v), Schedule(tk, pert), controls, gains,
    )
