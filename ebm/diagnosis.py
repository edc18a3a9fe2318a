"""Diagnosis: locate the mismatch, test the library's hypotheses, claim only what is significant and helps.

For a :class:`~ebm.pipeline.RunResult`:

1. :func:`ebm.discrepancy.locate` lists the located mismatches of the three
   layers (estimation, modeling, output).
2. Each hypothesis of :data:`ebm.hypotheses.LIBRARY` is fitted on the
   *fit* maneuvers (the modeled ones; for the filter-based hypotheses the
   ``max_fit_maneuvers`` whose affected channels show the largest normalised
   innovations) and judged on the *evaluation* maneuvers (the run's held-out
   maneuvers, else modeled maneuvers not used in the fit): cross-validation by
   maneuver.
3. A hypothesis is **claimed** when its likelihood-ratio test rejects "no such
   effect" at ``significance`` (chi-square, ``k`` parameters, residual
   autocorrelation corrected) *and* it lowers the held-out error of its
   affected channels by at least ``min_improvement``
   (:func:`pooled_improvement`):
   a statistically significant augmentation that does not fit unseen flights
   better is not claimed.  Claims are made one at a time (:func:`diagnose`),
   each later hypothesis tested on top of the earlier claims; the findings are
   ranked in the order claimed, then the rest by likelihood ratio per
   parameter.
4. When nothing is claimed but the located evidence holds mismatches less
   likely than ``unexplained_p``, they are reported as unexplained, with the
   hypotheses that came closest.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .discrepancy import Evidence, LocateConfig, locate, normalised_innovations
from .hypotheses import LIBRARY, Context, HypothesisFit, affected, make_hypothesis

__all__ = ["Finding", "Diagnosis", "DiagnosisConfig", "diagnose", "pooled_improvement", "augmented_runs",
           "output_comparison"]


@dataclass(frozen=True)
class DiagnosisConfig:
    """Decision thresholds (module docstring)."""

    significance: float = 1e-3
    min_improvement: float = 0.15
    max_fit_maneuvers: int = 3
    max_eval_maneuvers: int = 3
    unexplained_p: float = 1e-6
    hypotheses: tuple[str, ...] = tuple(LIBRARY)
    locate: LocateConfig = LocateConfig()


@dataclass(frozen=True)
class Finding:
    """A tested hypothesis: the fit, the held-out error before and after per affected channel, the verdict."""

    effect: str
    layer: str
    description: str
    fit: HypothesisFit
    before: dict
    after: dict
    noise: dict
    improvement: float
    claimed: bool
    fit_maneuvers: tuple[str, ...]
    eval_maneuvers: tuple[str, ...]
    evidence: tuple[Evidence, ...] = ()
    rank: int = 0
    #: for the figures: {channel: (maneuver, t_before, before, t_after, after)} of the first held-out maneuver
    series: dict = field(default_factory=dict, compare=False, repr=False)
    #: the effects claimed before this one was tested (their augmentations were applied first)
    given: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {
            "effect": self.effect, "rank": self.rank, "claimed": self.claimed, "layer": self.layer,
            "description": self.description, "detail": self.fit.message, "parameters": self.fit.parameters(),
            "likelihood_ratio": self.fit.lr, "p_value": self.fit.p_value, "dof": len(self.fit.names),
            "autocorrelation_factor": self.fit.tau, "evaluations": self.fit.evaluations,
            "fit_maneuvers": list(self.fit_maneuvers), "held_out_maneuvers": list(self.eval_maneuvers),
            "held_out_rms": {ch: {"before": self.before[ch], "after": self.after.get(ch), "noise": self.noise.get(ch)}
                             for ch in self.before},
            "improvement": self.improvement, "tested_given": list(self.given),
            "evidence": [e.to_dict() for e in self.evidence],
            **({} if LIBRARY[self.effect].augments_run else {
                "augmented_model": "the fitted model of this finding (its parameters and detail); the model.json "
                                   "format has no internal states such as the separation point yet"}),
        }


@dataclass(frozen=True)
class Diagnosis:
    findings: tuple[Finding, ...]
    located: tuple[Evidence, ...]
    unexplained: tuple[Evidence, ...] = ()
    config: DiagnosisConfig = field(default_factory=DiagnosisConfig)

    @property
    def claimed(self) -> tuple[Finding, ...]:
        return tuple(f for f in self.findings if f.claimed)

    def to_dict(self) -> dict:
        c = self.config
        return {
            "format": "ebm-diagnosis/1",
            "claimed": [f.effect for f in self.claimed],
            "findings": [f.to_dict() for f in self.findings],
            "unexplained": [e.to_dict() for e in self.unexplained],
            "located": [e.to_dict() for e in self.located[:200]],
            "located_total": len(self.located),
            "rules": {"significance": c.significance, "min_improvement": c.min_improvement,
                      "unexplained_p": c.unexplained_p},
        }


def _score(sh, affects) -> float:
    z = normalised_innovations(sh)
    vals = [np.nanmean(v * v) for ch, v in z.items() if affected(ch, affects)]
    return float(np.mean(vals)) if vals else 0.0


def pooled_improvement(before: dict, after: dict, noise: dict) -> float:
    """How much of the held-out mismatch beyond the noise the augmentation removes, over the affected channels.

    Per channel the excess ``e = sqrt(max(rms^2 - sigma^2, 0))`` over the noise ``sigma`` the model assumes,
    in units of sigma; then ``1 - sqrt(sum e_after^2 / sum e_before^2)``.  1: the channels are down to their
    noise; 0: no change; negative: worse.  When the channels were at their noise already (pooled excess
    below a tenth of a sigma) there was nothing to remove: 0, or the (negative) damage done.
    """
    num = den = 0.0
    count = 0
    for c, b in before.items():
        a, s = after.get(c), noise.get(c)
        if a is None or s is None or not (np.isfinite(a) and np.isfinite(b) and np.isfinite(s)) or s <= 0:
            continue
        den += max((b / s) ** 2 - 1.0, 0.0)
        num += max((a / s) ** 2 - 1.0, 0.0)
        count += 1
    if count == 0:
        return 0.0
    if den < count * 0.01:
        return float(-np.sqrt(max(num - den, 0.0) / count))
    return float(1.0 - np.sqrt(num / den))


@dataclass
class _State:
    """What the hypotheses are tested on: the aircraft, every maneuver's log and smoothed history (the
    baseline's, or those re-estimated with the augmentations claimed so far), and which diverged."""

    aircraft: object
    smoothed: list
    diverged: list
    holdout: tuple
    applied: list = field(default_factory=list)  # (hypothesis, theta) claimed so far, in order


def diagnose(result, config: DiagnosisConfig = DiagnosisConfig(), progress=None) -> Diagnosis:
    """Diagnose a run (module docstring); ``progress(name)`` is called as each hypothesis starts.

    Claims are made one at a time: the hypothesis with the largest likelihood ratio per parameter among
    the claimable ones is accepted, its augmentation applied (the maneuvers re-estimated with it), and the
    remaining hypotheses tested again on top of it, so that an effect is not also "explained" by another
    hypothesis that only mimics part of it.
    """
    located = tuple(locate(result, config.locate))
    state = _State(result.aircraft, list(result.smoothed), list(result.diverged), tuple(result.holdout))
    tested = [_test(LIBRARY[name](), state, located, config, progress) for name in config.hypotheses]
    accepted: list[Finding] = []
    while tested:
        tested.sort(key=lambda f: (not f.claimed, -f.fit.lr / max(len(f.fit.names), 1)))
        if not tested[0].claimed:
            break
        best = tested.pop(0)
        accepted.append(best)
        H = make_hypothesis(best.effect, best.fit)
        if H.changes_estimation and tested:  # what the rest were tested on has changed: test them again
            state = _augment(state, H, best.fit.values, progress)
            tested = [_test(LIBRARY[f.effect](), state, located, config, progress) for f in tested]
    findings = tuple(dataclasses.replace(f, rank=k + 1) for k, f in enumerate(accepted + tested))
    unexplained = ()
    if not accepted:
        unexplained = tuple(e for e in located if np.isfinite(e.p_value) and e.p_value < config.unexplained_p)[:20]
    return Diagnosis(findings, located, unexplained, config)


def _augment(state: _State, H, theta, progress) -> _State:
    """The state with ``H``'s augmentation applied: every maneuver re-estimated on the augmented aircraft/logs."""
    from .estimation import EstimationError, estimate, tuning_for

    if progress:
        progress(f"every maneuver again, with {H.name} claimed")
    all_sh = state.smoothed + state.diverged
    aircraft, mans = H.apply(state.aircraft, [sh.maneuver for sh in all_sh], theta)
    ok, bad = [], []
    for m in mans:
        try:
            sh = estimate(m, aircraft, tuning_for(aircraft))
        except EstimationError:
            continue
        (bad if sh.health.diverged else ok).append(sh)
    return _State(aircraft, ok, bad, state.holdout, state.applied + [(H, theta)])


def _test(H, state: _State, located, config: DiagnosisConfig, progress) -> Finding:
    """Fit one hypothesis on the fit maneuvers of ``state`` and judge it on the held-out ones."""
    if progress:
        progress(H.name)
    # the maneuvers whose filter diverged are left out of the model, but they are often where an effect
    # shows most: the estimation-layer hypotheses use them too
    everything = state.smoothed + state.diverged
    by_name = {sh.name: sh for sh in everything}
    modeled = [sh for sh in state.smoothed if sh.name not in state.holdout]
    if H.layer == "estimation":
        pool = [sh for sh in everything if sh.name not in state.holdout]
        held = [sh for sh in everything if sh.name in state.holdout]
        ranked = sorted(pool, key=lambda sh: -_score(sh, H.affects))
        fit_set = ranked[:config.max_fit_maneuvers]
        rest = ranked[config.max_fit_maneuvers:]
    else:
        held = [sh for sh in state.smoothed if sh.name in state.holdout]
        fit_set, rest = modeled, []
        if not held and len(modeled) > config.max_eval_maneuvers:  # no hold-out: keep the last ones unseen
            fit_set, rest = modeled[:-config.max_eval_maneuvers], modeled[-config.max_eval_maneuvers:]
    eval_set = (held or rest)[:config.max_eval_maneuvers]
    if not eval_set:  # everything was fitted: judge on the last fitted maneuvers (stated in the finding)
        eval_set = fit_set[-config.max_eval_maneuvers:]
    ctx = Context(state.aircraft, [sh.maneuver for sh in fit_set], [sh.maneuver for sh in eval_set],
                  by_name, [sh.maneuver for sh in modeled])
    fit = H.fit(ctx)
    if len(fit.names):
        b, a = H.held_out(ctx, np.zeros(len(H.params))), H.held_out(ctx, fit.values)
        before, after, noise = b.rms, a.rms, b.noise
        series = {ch: (m, t, y, a.series[ch][1], a.series[ch][2]) for ch, (m, t, y) in b.series.items()
                  if ch in a.series}
    else:  # nothing to fit (the logs carry no channel it could follow, say)
        before, after, noise, series = {}, {}, {}, {}
    improvement = pooled_improvement(before, after, noise)
    claimed = fit.p_value < config.significance and improvement >= config.min_improvement
    evidence = tuple(e for e in located if any(affected(ch, H.affects) for ch in e.channels))[:10]
    given = tuple(h.name for h, _ in state.applied)
    return Finding(H.name, H.layer, H.description, fit, before, after, noise, improvement, claimed,
                   tuple(sh.name for sh in fit_set), tuple(sh.name for sh in eval_set), evidence, series=series,
                   given=given)


def augmented_runs(result, diagnosis, config=None, progress=None) -> dict:
    """For each claimed finding, the run repeated with its augmentation and those claimed before it (in the
    order they were claimed): {effect: RunResult}.

    Its validation against the baseline's is the output layer's before/after (held-out Theil per channel).
    """
    from .pipeline import run
    from .regression import RegressionConfig

    config = config or RegressionConfig()
    out = {}
    aircraft = result.aircraft
    maneuvers = [sh.maneuver for sh in list(result.smoothed) + list(result.diverged)]
    options: dict = {}
    for f in diagnosis.claimed:
        H = make_hypothesis(f.effect, f.fit)
        if not H.augments_run:
            continue
        if progress:
            progress(f.effect)
        aircraft, maneuvers = H.apply(aircraft, maneuvers, f.fit.values)
        for k, v in H.run_options().items():
            options[k] = tuple(options.get(k, ())) + tuple(v)
        out[f.effect] = run(maneuvers, aircraft, result.holdout, config=config, **options)
    return out


def output_comparison(before, after) -> dict:
    """Held-out validation before and after: {maneuver: {channel: {theil_before, theil_after, rms_before,
    rms_after}}} over the maneuvers held out of the modeling."""
    b = {v.maneuver: v for v in before.validation if v.held_out}
    out = {}
    for v in after.validation:
        if v.maneuver in b:
            ref = {c.channel: c for c in b[v.maneuver].channels}
            out[v.maneuver] = {c.channel: {"theil_before": ref[c.channel].theil, "theil_after": c.theil,
                                           "rms_before": ref[c.channel].rms, "rms_after": c.rms}
                               for c in v.channels if c.channel in ref}
    return out
