"""The whole EBM run: estimation, modeling and validation of a set of maneuvers (DESIGN.md data flow).

``run(maneuvers, aircraft)`` filters and smooths every maneuver
(:mod:`ebm.estimation`), turns the healthy ones into coefficient histories
(:mod:`ebm.coefficients`), sorts them into the Table-1 subspaces and fits
every coefficient (:mod:`ebm.model`), then flies the identified model through
every maneuver's controls (:mod:`ebm.simulate`) and compares it with the
recording (:mod:`ebm.validation`).  Maneuvers named in ``holdout`` are
estimated and validated but kept out of the modeling.  A maneuver that cannot
be estimated or diverges is reported in ``failed`` and left out of the
modeling; it never stops the run.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from .aircraft import Aircraft
from .coefficients import CoefficientHistory, coefficient_history
from .estimation import EstimationError, SmoothedHistory, Tuning, estimate, tuning_for
from .maneuver import Maneuver
from .model import AeroModel, identify
from .regression import RegressionConfig
from .simulate import Simulation, simulate_model
from .subspaces import SampleCounts, SubspaceGrid
from .threads import one_blas_thread
from .validation import ManeuverValidation, validate

__all__ = ["RunResult", "run", "RunError"]


class RunError(ValueError):
    """Nothing to model: no maneuver could be estimated, or the hold-out names no maneuver."""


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


def run(maneuvers: Sequence[Maneuver], aircraft: Aircraft, holdout: Sequence[str] = (), tuning: Tuning | None = None,
        config: RegressionConfig = RegressionConfig(), progress: Callable[[str, str, int, int], None] | None = None,
        inputs: Sequence[str] = (), mapper: Callable | None = None) -> RunResult:
    """Estimation, modeling and validation of ``maneuvers`` (module docstring).

    ``progress(stage, maneuver, done, total)`` is called as each stage of each maneuver starts
    (:mod:`ebm.progress`).  ``inputs`` are log
    channels other than the controls (thrust, a flap) that the regression may use like controls; every
    maneuver must carry them.  ``mapper(function, maneuvers)`` estimates the maneuvers, yielding
    :func:`estimate_one`'s results in order: by default one after another here, or on a pool of
    processes or a cluster (:mod:`ebm.batch`); the estimates, and so the results, are the same.

    Raises
    ------
    RunError
        A hold-out name that is not among the maneuvers, or no maneuver left to model.
    """
    with one_blas_thread():  # small matrices: one BLAS thread does them fastest (ebm.threads)
        return _run(maneuvers, aircraft, holdout, tuning, config, progress, inputs, mapper)


def estimate_one(maneuver: Maneuver, aircraft: Aircraft, tuning: Tuning) -> SmoothedHistory | str:
    """:func:`~ebm.estimation.estimate`, or why it could not be made (the :class:`EstimationError`'s message):
    the task :func:`run` maps over the maneuvers."""
    try:
        return estimate(maneuver, aircraft, tuning)
    except EstimationError as e:
        return str(e)


def _run(maneuvers, aircraft, holdout, tuning, config, progress, inputs, mapper=None) -> RunResult:
    names = [m.name for m in maneuvers]
    lacking = [m.name for m in maneuvers if any(c not in m for c in inputs)]
    if lacking:
        raise RunError(f"inputs {', '.join(inputs)}: missing in {', '.join(lacking)}")
    unknown = [h for h in holdout if h not in names]
    if unknown:
        raise RunError(f"--holdout {', '.join(unknown)}: no such maneuver (maneuvers: {', '.join(names)})")
    tuning = tuning_for(aircraft) if tuning is None else tuning
    say = progress or (lambda stage, name, done, total: None)
    smoothed, failed, diverged = [], [], []
    estimates = iter((mapper or map)(partial(estimate_one, aircraft=aircraft, tuning=tuning), maneuvers))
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
        smoothed.append(sh)
    histories = []
    for k, sh in enumerate(smoothed):
        say("coefficients", sh.name, k, len(smoothed))
        histories.append(coefficient_history(sh, aircraft, inputs=tuple(inputs)))
    modeled = [h for h in histories if h.maneuver not in holdout]
    if not modeled:
        raise RunError("no maneuver left to model (all failed, diverged or were held out)")
    grid = SubspaceGrid.from_config(aircraft.subspaces)
    say("model", f"{len(modeled)} maneuvers", 0, 1)
    model, parts = identify(modeled, grid, tuple(aircraft.controls) + tuple(inputs), config, aircraft.name)
    counts = grid.count(np.concatenate([h["alpha"] for h in modeled]), np.concatenate([h["beta"] for h in modeled]))
    sims, vals = [], []
    for k, sh in enumerate(smoothed):
        say("validate", sh.name, k, len(smoothed))
        sim = simulate_model(model, aircraft, sh)
        sims.append(sim)
        vals.append(validate(sim, sh.maneuver, held_out=sh.name in holdout))
    return RunResult(aircraft, tuple(smoothed), tuple(histories), model, parts, counts, tuple(sims), tuple(vals),
                     tuple(failed), tuple(holdout), tuple(diverged))
