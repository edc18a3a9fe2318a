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
   degree of freedom.
4. Located mismatches less likely than ``unexplained_p`` in channels and
   coefficients that no claimed hypothesis acts on are reported as
   **unexplained**; for the coefficients among them a sparse search over a
   term library (every regressor, their pairwise products and squares, the
   cubes of the angles and lateral rates; :func:`residual_structure`)
   fits the regression residual by stepwise partial F-tests and shows the best few terms: the
   structure the model lacks, for the analyst to name.
"""
from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass, field

import numpy as np

from .discrepancy import Evidence, LocateConfig, locate, normalised_innovations
from .hypotheses import LIBRARY, Context, HypothesisFit, affected, make_hypothesis
from .progress import nested
from .regression import RegressionConfig, stepwise
from .threads import one_blas_thread

__all__ = ["Finding", "Diagnosis", "DiagnosisConfig", "diagnose", "pooled_improvement", "augmented_runs",
           "output_comparison", "ResidualTerms", "residual_structure"]


@dataclass(frozen=True)
class DiagnosisConfig:
    """Decision thresholds (module docstring)."""

    significance: float = 1e-3
    min_improvement: float = 0.15
    max_fit_maneuvers: int = 3
    max_eval_maneuvers: int = 3
    unexplained_p: float = 1e-6
    #: coefficient fits searched for the structure they lack, and terms shown per fit
    max_searches: int = 6
    max_search_terms: int = 3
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
    #: folds of the cross-validation by maneuver the held-out error includes (0: the held-out maneuvers only)
    folds: int = 0
    #: for the figures: hysteresis loops {coefficient: (maneuver, alpha, recorded, before, after)}
    loops: dict = field(default_factory=dict, compare=False, repr=False)

    def to_dict(self) -> dict:
        return {
            "effect": self.effect, "rank": self.rank, "claimed": self.claimed, "layer": self.layer,
            "description": self.description, "detail": self.fit.message, "parameters": self.fit.parameters(),
            "likelihood_ratio": self.fit.lr, "p_value": self.fit.p_value, "dof": self.fit.dof,
            "autocorrelation_factor": self.fit.tau, "evaluations": self.fit.evaluations,
            "fit_maneuvers": list(self.fit_maneuvers), "held_out_maneuvers": list(self.eval_maneuvers),
            "held_out_rms": {ch: {"before": self.before[ch], "after": self.after.get(ch), "noise": self.noise.get(ch)}
                             for ch in self.before},
            "improvement": self.improvement, "tested_given": list(self.given),
            **({"setup": self.fit.setup} if self.fit.setup else {}),
            "cross_validation_folds": self.folds,
            "evidence": [e.to_dict() for e in self.evidence],
            **({} if LIBRARY[self.effect].augments_run else {
                "augmented_model": "the fitted model of this finding (its parameters, detail and setup); the "
                                   "model.json format has no internal states such as the separation point yet"}),
        }


@dataclass(frozen=True)
class ResidualTerms:
    """What a sparse search found in one coefficient fit's residual: the terms (name, value, partial F) in
    the order they entered, and the lack of fit (residual / estimation sigma) before and after them."""

    coefficient: str
    subspace: str
    n: int
    lack_of_fit_before: float
    lack_of_fit_after: float
    terms: tuple[tuple[str, float, float], ...]

    def to_dict(self) -> dict:
        return {"coefficient": self.coefficient, "subspace": self.subspace, "samples": self.n,
                "lack_of_fit_before": self.lack_of_fit_before, "lack_of_fit_after": self.lack_of_fit_after,
                "terms": [{"term": n, "value": v, "partial_f": f} for n, v, f in self.terms]}


@dataclass(frozen=True)
class Diagnosis:
    findings: tuple[Finding, ...]
    located: tuple[Evidence, ...]
    unexplained: tuple[Evidence, ...] = ()
    config: DiagnosisConfig = field(default_factory=DiagnosisConfig)
    #: the sparse searches of the unexplained coefficient fits
    unexplained_terms: tuple[ResidualTerms, ...] = ()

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
            "unexplained_terms": [r.to_dict() for r in self.unexplained_terms],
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
    """Diagnose a run (module docstring); ``progress(stage, item, done, total)`` (:mod:`ebm.progress`) is
    called as each hypothesis test and each re-estimation starts.

    Claims are made one at a time: the hypothesis with the largest likelihood ratio per degree of freedom among
    the claimable ones is accepted, its augmentation applied (the maneuvers re-estimated with it, or, for
    an input taken out of the coefficients, every later coefficient history corrected by it), and the
    remaining hypotheses tested again on top of it, so that an effect is not also "explained" by another
    hypothesis that only mimics part of it.
    """
    with one_blas_thread():  # small matrices: one BLAS thread does them fastest (ebm.threads)
        return _diagnose(result, config, progress)


def _diagnose(result, config: DiagnosisConfig, progress) -> Diagnosis:
    tick = progress or (lambda stage, item, done, total: None)

    def test_all(names, stage, state):
        out = []
        for k, name in enumerate(names):
            tick(stage, name, k, len(names))
            out.append(_test(LIBRARY[name](), state, located, config))
        return out

    located = tuple(locate(result, config.locate))
    state = _State(result.aircraft, list(result.smoothed), list(result.diverged), tuple(result.holdout))
    tested = test_all(config.hypotheses, "hypotheses", state)
    accepted: list[Finding] = []
    while tested:
        tested.sort(key=lambda f: (not f.claimed, -f.fit.lr / max(f.fit.dof, 1)))
        if not tested[0].claimed:
            break
        best = tested.pop(0)
        accepted.append(best)
        H = make_hypothesis(best.effect, best.fit)
        if tested and (H.changes_estimation or H.corrects_coefficients):
            # what the rest were tested on has changed (the estimates, or the coefficients): test them again
            stage = f"with {H.name}"
            if H.changes_estimation:
                state = _augment(state, H, best.fit.values, nested(progress, f"{stage}: re-"))
                tested = test_all([f.effect for f in tested], stage, state)
            else:  # the filter-based hypotheses do not see the coefficients: only the others change
                state = dataclasses.replace(state, applied=state.applied + [(H, best.fit.values)])
                again = dict(zip((f.effect for f in tested if f.layer != "estimation"),
                                 test_all([f.effect for f in tested if f.layer != "estimation"], stage, state)))
                tested = [again.get(f.effect, f) for f in tested]
    findings = tuple(dataclasses.replace(f, rank=k + 1) for k, f in enumerate(accepted + tested))
    acted_on = {c for f in accepted for a in LIBRARY[f.effect].affects for c in _ALIASES.get(a, (a,))}
    unexplained = tuple(e for e in located if np.isfinite(e.p_value) and e.p_value < config.unexplained_p
                        and not any(affected(ch, acted_on) for ch in e.channels))[:20]
    searched = [e for e in unexplained if e.kind == "lack-of-fit"][:config.max_searches]
    terms = tuple(r for r in (residual_structure(result, e, config.max_search_terms) for e in searched) if r)
    return Diagnosis(findings, located, unexplained, config, terms)


#: the model coefficients a hypothesis' coefficient stands for (lift and drag are body-axis CX, CZ)
_ALIASES = {"CL": ("CL", "CX", "CZ"), "CD": ("CD", "CX", "CZ"), "az": ("az", "CZ"), "ax": ("ax", "CX")}


def residual_structure(result, evidence: Evidence, max_terms: int = 3) -> ResidualTerms | None:
    """The terms that best describe the residual of the coefficient fit named by a lack-of-fit ``evidence``:
    stepwise regression (:func:`ebm.regression.stepwise`, the run's F thresholds, nothing forced) of the
    residual on a library of every regressor of the subspace's samples (angles, rates, controls, the
    run's extra inputs), their pairwise products and squares, and the cubes of alpha, beta, p_hat and r_hat
    (a saturating roll damping, say); None where the fit
    or its samples are not in the result."""
    if not evidence.subspaces or not evidence.channels:
        return None
    sid, coef = evidence.subspaces[0], evidence.channels[0]
    fit = result.model.fits.get((sid, coef))
    ss = result.subspaces.get(sid)
    if fit is None or ss is None or fit.status != "fitted":
        return None
    data = dict(ss.data)
    base = ("alpha", "beta", "p_hat", "q_hat", "r_hat", "alpha_dot_hat")
    skip = set(base) | {"t", "beta_vane", "V", "qbar", "rho", "alpha_dot", "CL", "CD", "CC"}
    inputs = tuple(k for k in data if k not in skip and not k.startswith("C") and not k.startswith("sigma_"))
    variables = [v for v in base + inputs if v in data and np.ptp(np.asarray(data[v], float)) > 0]
    library = variables + [f"{a}*{b}" for a, b in itertools.combinations_with_replacement(variables, 2)]
    library += [f"{v}*{v}*{v}" for v in ("alpha", "beta", "p_hat", "r_hat") if v in variables]
    have = {t.term.name for t in fit.terms}
    data["residual"] = np.asarray(data[coef], float) - fit.predict(data)
    data["sigma_residual"] = data[f"sigma_{coef}"]
    cfg = dataclasses.replace(RegressionConfig(), forced=(), candidates=tuple(n for n in library if n not in have),
                              control_products=(), max_terms=max_terms)
    found = stepwise(sid, "residual", data, cfg)
    if found.status != "fitted":
        return None
    return ResidualTerms(coef, sid, fit.n, fit.lack_of_fit, found.lack_of_fit,
                         tuple((t.term.name, t.value, t.partial_f) for t in found.terms))


def _augment(state: _State, H, theta, progress) -> _State:
    """The state with ``H``'s augmentation applied: every maneuver re-estimated on the augmented aircraft/logs."""
    from .estimation import EstimationError, estimate, tuning_for

    all_sh = state.smoothed + state.diverged
    aircraft, mans = H.apply(state.aircraft, [sh.maneuver for sh in all_sh], theta)
    ok, bad = [], []
    for k, m in enumerate(mans):
        if progress:
            progress("estimate", m.name, k, len(mans))
        try:
            sh = estimate(m, aircraft, tuning_for(aircraft))
        except EstimationError:
            continue
        (bad if sh.health.diverged else ok).append(sh)
    return _State(aircraft, ok, bad, state.holdout, state.applied + [(H, theta)])


def _test(H, state: _State, located, config: DiagnosisConfig) -> Finding:
    """Fit one hypothesis on the fit maneuvers of ``state`` and judge it on the held-out ones."""
    # the maneuvers whose filter diverged are left out of the model, but they are often where an effect
    # shows most: the estimation-layer hypotheses use them too
    everything = state.smoothed + state.diverged
    by_name = {sh.name: sh for sh in everything}
    modeled = [sh for sh in state.smoothed if sh.name not in state.holdout]
    if H.layer == "estimation":
        pool = [sh for sh in everything if sh.name not in state.holdout]
        held = [sh for sh in everything if sh.name in state.holdout]
        if H.fit_all:
            fit_set, rest = (pool, []) if held else (pool[:-config.max_eval_maneuvers], pool[-config.max_eval_maneuvers:])
        else:
            ranked = sorted(pool, key=lambda sh: -_score(sh, H.affects))
            fit_set, rest = ranked[:config.max_fit_maneuvers], ranked[config.max_fit_maneuvers:]
    else:
        held = [sh for sh in state.smoothed if sh.name in state.holdout]
        fit_set, rest = modeled, []
        if not held and len(modeled) > config.max_eval_maneuvers:  # no hold-out: keep the last ones unseen
            fit_set, rest = modeled[:-config.max_eval_maneuvers], modeled[-config.max_eval_maneuvers:]
    eval_set = (held or rest)[:config.max_eval_maneuvers]
    if not eval_set:  # everything was fitted: judge on the last fitted maneuvers (stated in the finding)
        eval_set = fit_set[-config.max_eval_maneuvers:]
    ctx = Context(state.aircraft, [sh.maneuver for sh in fit_set], [sh.maneuver for sh in eval_set],
                  by_name, [sh.maneuver for sh in modeled],
                  [(h, th) for h, th in state.applied if h.corrects_coefficients])
    fit = H.fit(ctx)
    folds = 0
    if len(fit.names):
        b, a = H.judge(ctx, fit.values)
        series = {ch: (m, t, y, a.series[ch][1], a.series[ch][2]) for ch, (m, t, y) in b.series.items()
                  if ch in a.series}
        loops = {ch: (m, al, rec, mod, a.loops[ch][3]) for ch, (m, al, rec, mod) in b.loops.items() if ch in a.loops}
        pairs = [(b, a)]
        if H.cv_folds and len(modeled) >= 2 * H.cv_folds:
            folds = H.cv_folds
            pairs += _cross_validate(H, fit, ctx, [sh.maneuver for sh in modeled], folds)
            eval_set = list(eval_set) + [sh for sh in modeled if sh not in eval_set]
        before, noise = _pool([p[0] for p in pairs])
        after, _ = _pool([p[1] for p in pairs])
    else:  # nothing to fit (the logs carry no channel it could follow, say)
        before, after, noise, series, loops = {}, {}, {}, {}, {}
    improvement = pooled_improvement(before, after, noise)
    claimed = fit.p_value < config.significance and improvement >= config.min_improvement
    evidence = tuple(e for e in located if any(affected(ch, H.affects) for ch in e.channels))[:10]
    given = tuple(h.name for h, _ in state.applied)
    return Finding(H.name, H.layer, H.description, fit, before, after, noise, improvement, claimed,
                   tuple(sh.name for sh in fit_set), tuple(sh.name for sh in eval_set), evidence, series=series,
                   given=given, folds=folds, loops=loops)


def _cross_validate(H, fit, ctx, modeled, folds: int) -> list:
    """Cross-validation by maneuver: for each of ``folds`` folds of the modeled maneuvers the hypothesis is
    fitted again without them (starting from ``fit``) and judged on them: [(before, after)]."""
    out = []
    for i in range(folds):
        fold = modeled[i::folds]
        names = {m.name for m in fold}
        rest = [m for m in modeled if m.name not in names]
        cf = Context(ctx.aircraft, rest, fold, ctx.smoothed, rest, ctx.corrections, _histories=ctx._histories)
        Hf = make_hypothesis(H.name, fit)
        ff = Hf.fit(cf, start=fit.values)
        out.append(Hf.judge(cf, ff.values))
    return out


def _pool(held: list) -> tuple[dict, dict]:
    """RMS and noise per channel over several held-out sets, weighted by their sample counts."""
    rms, noise = {}, {}
    for ch in held[0].rms:
        parts = [(h.count.get(ch, 1), h.rms[ch], h.noise.get(ch, np.nan)) for h in held
                 if ch in h.rms and np.isfinite(h.rms[ch]) and h.count.get(ch, 1) > 0]
        if not parts:
            rms[ch], noise[ch] = held[0].rms[ch], held[0].noise.get(ch, np.nan)
            continue
        n = np.array([p[0] for p in parts], float)
        rms[ch] = float(np.sqrt(np.sum(n * np.array([p[1] for p in parts]) ** 2) / n.sum()))
        noise[ch] = float(np.sqrt(np.sum(n * np.array([p[2] for p in parts]) ** 2) / n.sum()))
    return rms, noise


def augmented_runs(result, diagnosis, config=None, progress=None) -> dict:
    """For each claimed finding, the run repeated with its augmentation and those claimed before it (in the
    order they were claimed): {effect: RunResult}.  ``progress`` as :func:`ebm.pipeline.run`'s, each stage
    named after the effect.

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
        aircraft, maneuvers = H.apply(aircraft, maneuvers, f.fit.values)
        for k, v in H.run_options().items():
            options[k] = tuple(options.get(k, ())) + tuple(v)
        out[f.effect] = run(maneuvers, aircraft, result.holdout, config=config,
                            progress=nested(progress, f"{f.effect}: "), **options)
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
