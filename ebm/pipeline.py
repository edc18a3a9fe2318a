"""The whole EBM run: estimation, modeling and validation of a set of maneuvers (DESIGN.md data flow).

``run(maneuvers, aircraft)`` filters and smooths every maneuver
(:mod:`ebm.estimation`), turns the healthy ones into coefficient histories
(:mod:`ebm.coefficients`), sorts them into the Table-1 subspaces and fits
every coefficient (:mod:`ebm.model`), then flies the identified model through
every maneuver's controls (:mod:`ebm.simulate`) and compares it with the
recording (:mod:`ebm.validation`).  Maneuvers named in ``holdout`` are
estimated and validated but kept out of the modeling.  A maneuver that cannot
be estimated or diverges is reported in ``failed`` and left out of the
modeling; it never stops the run.  One whose filter was briefly outside its
bounds is kept, and ``warnings`` says where.

Each maneuver is estimated, turned into coefficients and flown with its own
aircraft: ``aircraft_for`` (an aircraft file per log, :mod:`ebm.io`) or the
run's, with the mass properties of the log's own metadata on top
(:func:`ebm.aircraft.for_maneuver`): campaigns span flights and fuel states,
and one run models them together.  Their geometry (wing area, span, chord),
controls and subspaces must be the run's: the coefficients of all of them go
into one model.

Where an aircraft file asks for it (``filter.compatibility``), the data
compatibility check (:mod:`ebm.compatibility`) runs first over all the
maneuvers of that aircraft together, one instrumentation, and the filter
estimates each on its corrected log; a maneuver the check cannot use (no
attitude reference, a loop past 80 deg of pitch) is left out of the check,
estimated on its log as recorded, and said so.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from .aircraft import Aircraft, AircraftError, compatibility_config, for_maneuver
from .coefficients import CoefficientHistory, ThrustError, coefficient_history
from .estimation import EstimationError, SmoothedHistory, Tuning, estimate, tuning_for
from .maneuver import Maneuver
from .model import AeroModel, identify
from .regression import RegressionConfig
from .simulate import Simulation, simulate_model
from .subspaces import SampleCounts, SubspaceGrid
from .threads import one_blas_thread
from .validation import ManeuverValidation, validate

__all__ = ["RunResult", "run", "RunError", "Compatibility", "check_and_correct"]


class RunError(ValueError):
    """Nothing to model: no maneuver could be estimated, or the hold-out names no maneuver."""


@dataclass(frozen=True)
class Compatibility:
    """The data compatibility check of one aircraft's maneuvers: its ``result``
    (:class:`ebm.compatibility.CompatibilityResult`, None where no maneuver could be checked) and the
    maneuvers left out of it with the reason (``excluded``, (name, reason) pairs)."""

    aircraft: str
    result: object
    excluded: tuple[tuple[str, str], ...] = ()


def check_and_correct(maneuvers: Sequence[Maneuver], aircraft: Aircraft, config) -> tuple[Compatibility, list[Maneuver]]:
    """The data compatibility check over ``maneuvers`` (one instrumentation) and the logs it corrects: each
    maneuver the check cannot use (it names the maneuver) is left out of it and returned as recorded."""
    from .compatibility import CompatibilityError, check_compatibility

    left = list(maneuvers)
    excluded = []
    while left:
        try:
            result = check_compatibility(left, aircraft, config)
        except CompatibilityError as e:
            culprit = next((m for m in left if str(e).startswith(f"{m.name}:")), None)
            if culprit is None:  # not one maneuver's fault: nothing to check
                return Compatibility(aircraft.name, None, tuple(excluded) + tuple((m.name, str(e)) for m in left)), \
                    list(maneuvers)
            excluded.append((culprit.name, str(e)))
            left = [m for m in left if m is not culprit]
            continue
        checked = {m.name for m in left}
        return Compatibility(aircraft.name, result, tuple(excluded)), \
            [result.corrected(m) if m.name in checked else m for m in maneuvers]
    return Compatibility(aircraft.name, None, tuple(excluded)), list(maneuvers)


@dataclass(frozen=True)
class RunResult:
    """Everything a run produced, in maneuver order."""

    aircraft: Aircraft
    smoothed: tuple[SmoothedHistory, ...]
    histories: tuple[CoefficientHistory, ...]
    model: AeroModel
    subspaces: dict
    counts: SampleCounts
    simulations: tuple[Simulation, ...]
    validation: tuple[ManeuverValidation, ...]
    failed: tuple[tuple[str, str], ...] = ()
    holdout: tuple[str, ...] = ()
    diverged: tuple[SmoothedHistory, ...] = field(default_factory=tuple)
    #: (maneuver, message): kept, but its filter was outside its bounds for a while (where and how long)
    warnings: tuple[tuple[str, str], ...] = ()
    #: the aircraft each maneuver was estimated and flown with, where it is not ``aircraft``
    aircraft_for: dict = field(default_factory=dict)
    #: the data compatibility checks made: one :class:`Compatibility` per aircraft that asked for one
    compatibility: tuple = ()

    def aircraft_of(self, maneuver: str) -> Aircraft:
        """The aircraft maneuver ``maneuver`` was estimated and flown with."""
        return self.aircraft_for.get(maneuver, self.aircraft)


def run(maneuvers: Sequence[Maneuver], aircraft: Aircraft, holdout: Sequence[str] = (), tuning: Tuning | None = None,
        config: RegressionConfig = RegressionConfig(), progress: Callable[[str, str, int, int], None] | None = None,
        inputs: Sequence[str] = (), mapper: Callable | None = None,
        aircraft_for: Mapping[str, Aircraft] | None = None) -> RunResult:
    """Estimation, modeling and validation of ``maneuvers`` (module docstring).

    ``progress(stage, maneuver, done, total)`` is called as each stage of each maneuver starts
    (:mod:`ebm.progress`).  ``inputs`` are log
    channels other than the controls (thrust, a flap) that the regression may use like controls; every
    maneuver must carry them.  ``mapper(function, maneuvers)`` estimates the maneuvers, yielding
    :func:`estimate_one`'s results in order: by default one after another here, or on a pool of
    processes or a cluster (:mod:`ebm.batch`); the estimates, and so the results, are the same.
    ``aircraft_for`` gives maneuvers by name an aircraft of their own (module docstring); ``tuning``, when
    given, is every maneuver's, else each one's from its aircraft file.

    Raises
    ------
    RunError
        A hold-out name that is not among the maneuvers, a maneuver whose aircraft does not fit the run's, or
        no maneuver left to model (the message says, per maneuver, what was left out and why).
    """
    with one_blas_thread():  # small matrices: one BLAS thread does them fastest (ebm.threads)
        return _run(maneuvers, aircraft, holdout, tuning, config, progress, inputs, mapper, aircraft_for)


def estimate_one(maneuver: Maneuver, aircraft: Aircraft, tuning: Tuning | None,
                 aircraft_for: Mapping[str, Aircraft] | None = None) -> SmoothedHistory | str:
    """:func:`~ebm.estimation.estimate` with the maneuver's own aircraft (``aircraft_for``, else ``aircraft``)
    and ``tuning`` (None: the aircraft's), or why it could not be made (the :class:`EstimationError`'s
    message): the task :func:`run` maps over the maneuvers."""
    ac = (aircraft_for or {}).get(maneuver.name, aircraft)
    try:
        return estimate(maneuver, ac, tuning_for(ac) if tuning is None else tuning)
    except EstimationError as e:
        return str(e)


def _own_aircraft(maneuvers, aircraft: Aircraft, aircraft_for) -> dict[str, Aircraft]:
    """Each maneuver's aircraft where it is not the run's: its entry of ``aircraft_for`` (or the run's) with the
    mass properties of its metadata, checked to share the run's geometry, controls and subspaces."""
    own = {}
    for m in maneuvers:
        base = (aircraft_for or {}).get(m.name, aircraft)
        try:
            ac = for_maneuver(base, m.metadata, m.source or m.name)
        except AircraftError as e:
            raise RunError(str(e)) from None
        for key in ("wing_area", "span", "chord", "controls", "subspaces"):
            if getattr(ac, key) != getattr(aircraft, key):
                raise RunError(f"{m.name}: its aircraft '{ac.name}' has {key} {getattr(ac, key)!r}, the run's "
                               f"'{aircraft.name}' {getattr(aircraft, key)!r}: one model needs one geometry, "
                               "controls and subspace grid")
        if ac is not aircraft:
            own[m.name] = ac
    return own


def _run(maneuvers, aircraft, holdout, tuning, config, progress, inputs, mapper=None, aircraft_for=None) -> RunResult:
    names = [m.name for m in maneuvers]
    lacking = [m.name for m in maneuvers if any(c not in m for c in inputs)]
    if lacking:
        raise RunError(f"inputs {', '.join(inputs)}: missing in {', '.join(lacking)}")
    unknown = [h for h in holdout if h not in names]
    if unknown:
        raise RunError(f"--holdout {', '.join(unknown)}: no such maneuver (maneuvers: {', '.join(names)})")
    own = _own_aircraft(maneuvers, aircraft, aircraft_for)
    say = progress or (lambda stage, name, done, total: None)
    maneuvers, checks = _compatibility(maneuvers, aircraft, own, say)
    smoothed, failed, diverged, warnings = [], [], [], []
    estimates = iter((mapper or map)(partial(estimate_one, aircraft=aircraft, tuning=tuning, aircraft_for=own), maneuvers))
    for k, m in enumerate(maneuvers):
        say("estimate", m.name, k, len(maneuvers))
        sh = next(estimates)  # the built-in map estimates it now; a pool has been at it since the start
        if isinstance(sh, str):
            failed.append((m.name, sh))
            continue
        if sh.health.diverged:
            failed.append((m.name, sh.health.message))
            diverged.append(sh)
            continue
        if sh.health.outside_bounds:
            warnings.append((m.name, sh.health.message))
        smoothed.append(sh)
    histories, kept = [], []
    for k, sh in enumerate(smoothed):
        say("coefficients", sh.name, k, len(smoothed))
        try:
            histories.append(coefficient_history(sh, own.get(sh.name, aircraft), inputs=tuple(inputs)))
            kept.append(sh)
        except ThrustError as e:
            failed.append((sh.name, str(e)))
    smoothed = kept
    modeled = [h for h in histories if h.maneuver not in holdout]
    if not modeled:
        why = [f"{name}: {reason}" for name, reason in failed] + [f"{h}: held out" for h in holdout]
        raise RunError("no maneuver left to model; " + "; ".join(why))
    grid = SubspaceGrid.from_config(aircraft.subspaces)
    say("model", f"{len(modeled)} maneuvers", 0, 1)
    model, parts = identify(modeled, grid, tuple(aircraft.controls) + tuple(inputs), config, aircraft.name)
    counts = grid.count(np.concatenate([h["alpha"] for h in modeled]), np.concatenate([h["beta"] for h in modeled]))
    sims, vals = [], []
    for k, sh in enumerate(smoothed):
        say("validate", sh.name, k, len(smoothed))
        sim = simulate_model(model, own.get(sh.name, aircraft), sh)
        sims.append(sim)
        vals.append(validate(sim, sh.maneuver, held_out=sh.name in holdout))
    return RunResult(aircraft, tuple(smoothed), tuple(histories), model, parts, counts, tuple(sims), tuple(vals),
                     tuple(failed), tuple(holdout), tuple(diverged), tuple(warnings), own, tuple(checks))


def _compatibility(maneuvers, aircraft, own, say):
    """The maneuvers with the data compatibility check's corrections, per aircraft that asks for it, and the
    checks made."""
    groups: dict = {}  # one instrumentation: the same sensors (mass properties may differ per maneuver)
    for k, m in enumerate(maneuvers):
        ac = own.get(m.name, aircraft)
        config = compatibility_config(ac)
        if config is not None:
            groups.setdefault((ac.sensors, config), (ac, config, []))[2].append(k)
    out, checks = list(maneuvers), []
    for ac, config, ks in groups.values():
        say("compatibility", f"{len(ks)} maneuvers", 0, 1)
        check, corrected = check_and_correct([maneuvers[k] for k in ks], ac, config)
        checks.append(check)
        for k, m in zip(ks, corrected):
            out[k] = m
    return out, checks
