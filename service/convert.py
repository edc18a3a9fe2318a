"""The one place where ``ebm`` objects become rows and rows become response bodies."""
from __future__ import annotations

import csv
import io as _io
import json
import math
import re
from datetime import datetime, timezone

from ebm.aircraft import Aircraft, AircraftError, for_maneuver
from ebm.io import (
    AIRCRAFT_FILE_KEY,
    coefficients_table,
    format_innovations,
    format_smoothed,
    jsonable,
    noise_table,
    parse_aircraft,
    validation_table,
)
from ebm.io.formats import parse_log
from ebm.maneuver import Maneuver

from .models import AircraftRow, FitRow, Job, ManeuverResult, ModelRow, TermRow

__all__ = ["aircraft_from_bytes", "maneuver_from_bytes", "estimation_row", "report_html", "coefficients_of", "model_rows", "fit_public",
           "job_public", "table_json", "utc", "dumps", "aircraft_public"]


def dumps(obj) -> str:
    """Strict JSON text (NaN and infinities as null)."""
    return json.dumps(jsonable(obj), allow_nan=False)


def utc(t: datetime | None) -> str | None:
    """A stored (naive UTC) time as ISO 8601 with its zone."""
    return None if t is None else t.replace(tzinfo=timezone.utc).isoformat()


def aircraft_from_bytes(data: bytes, source: str) -> Aircraft:
    """Validate an uploaded Aircraft file v1 (raises ebm.aircraft.AircraftError naming ``source``)."""
    return parse_aircraft(data, source=source)


def maneuver_from_bytes(data: bytes, source: str, name: str | None, aircraft: Aircraft) -> Maneuver:
    """Parse an uploaded maneuver log (CSV, MATLAB .mat or Parquet, told by its content) with the aircraft's
    controls (raises ebm.io.LogError naming ``source``).

    ``name`` (the upload's form field) names the maneuver; else its ``# maneuver:`` metadata, else the file's stem.
    """
    stem = re.sub(r"\.[A-Za-z0-9]+$", "", source.rsplit("/", 1)[-1]) or "maneuver"
    m = parse_log(data, source=source, default_name=stem, controls=aircraft.controls)
    if name:
        from dataclasses import replace

        m = replace(m, name=name)
    return m


def maneuver_aircraft(m: Maneuver, aircraft: Aircraft, source: str) -> Aircraft:
    """The aircraft the service estimates ``m`` with: the campaign's, with the mass properties the log's metadata
    gives (:func:`ebm.aircraft.for_maneuver`).  Raises AircraftError naming ``source`` for bad mass metadata, and
    for a log that names an aircraft file of its own (a campaign has one aircraft; the service keeps no other
    files): checked at upload, so that such a log is refused there rather than failing as a job."""
    if AIRCRAFT_FILE_KEY in m.metadata:
        raise AircraftError(f"{source}: metadata {AIRCRAFT_FILE_KEY} = {m.metadata[AIRCRAFT_FILE_KEY]!r}: the service "
                            f"estimates every log of a campaign with the campaign's aircraft; upload this log into a "
                            f"campaign of the aircraft it names (and without that line)")
    return for_maneuver(aircraft, m.metadata, source)


def report_html(result, diagnosis=None) -> str:
    """The report page of ``ebm run`` (:mod:`ebm.report`) for a model's RunResult, with the paper's figures and,
    when the model was diagnosed, the diagnosis and its figures embedded."""
    from ebm.figures import diagnosis_figures, paper_figures, png_bytes
    from ebm.report import render_report, report_facts

    figures = png_bytes(paper_figures(result))
    body = None
    if diagnosis is not None:
        figures.update(png_bytes(diagnosis_figures(diagnosis)))
        body = jsonable(diagnosis.to_dict())
    return render_report(report_facts(result, jsonable(coefficients_table(result)), jsonable(validation_table(result)),
                                      body, figures, jsonable(noise_table(result))))


def estimation_row(maneuver_id: int, job_id: int, sh, coefficients=None) -> ManeuverResult:
    """The stored estimation of one maneuver (the smoothed table only when the filter did not diverge)."""
    diverged = bool(sh.health.diverged)
    return ManeuverResult(maneuver_id=maneuver_id, job_id=job_id, diverged=diverged, health=sh.health.message,
                          smoothed_csv=None if diverged else format_smoothed(sh, coefficients),
                          innovations_csv=format_innovations(sh))


def maneuver_status(result, run_maneuvers, left_out) -> list[dict]:
    """Per maneuver of the campaign when the model was made, in id order: ``role`` "modeled", "held out" or "left
    out", ``reason`` why one was left out (None otherwise) and ``health`` the filter's verdict where it ran (a
    maneuver kept with windows outside the filter's bounds says so there).  ``run_maneuvers`` the (id, name) of those
    the run was given, ``result`` its RunResult; ``left_out`` the (id, name, reason) of those it was not given."""
    roles: dict[str, tuple[str, str | None, str | None]] = {}
    for sh in result.smoothed:
        roles[sh.name] = ("held out" if sh.name in result.holdout else "modeled", None, sh.health.message)
    for sh in result.diverged:
        roles[sh.name] = ("left out", f"diverged: {sh.health.message}", sh.health.message)
    for name, why in result.failed:
        roles.setdefault(name, ("left out", why, None))
    rows = [{"maneuver_id": i, "name": n,
             **dict(zip(("role", "reason", "health"), roles.get(n, ("left out", "not in the run's result", None))))}
            for i, n in run_maneuvers]
    rows += [{"maneuver_id": i, "name": n, "role": "left out", "reason": why, "health": None} for i, n, why in left_out]
    return sorted(rows, key=lambda r: r["maneuver_id"])


def model_maneuvers(row: ModelRow) -> list[dict] | None:
    """A stored model's :func:`maneuver_status` (None until its job has run, or for a model made before 0005)."""
    return None if row.maneuver_status is None else json.loads(row.maneuver_status)


def model_public(row: ModelRow) -> dict:
    """A model's settings, whether it is ready, and its :func:`model_maneuvers` (the API's view of the row)."""
    return {"id": row.id, "campaign_id": row.campaign_id, "holdout": json.loads(row.holdout),
            "options": json.loads(row.options), "diagnose": bool(row.diagnose), "created_at": utc(row.created_at),
            "ready": row.model_json is not None, "maneuvers": model_maneuvers(row)}


def model_rows(model: ModelRow, result) -> list[tuple[FitRow, list[TermRow]]]:
    """Fill ``model`` from an ebm RunResult; return its fit rows, each with its term rows (``fit_id`` unset)."""
    model.model_json = dumps(result.model.to_dict())
    model.subspaces_json = dumps({**result.counts.as_dict(), "table": result.counts.format()})
    model.validation_json = dumps(validation_table(result))
    fits = []
    for sub in coefficients_table(result)["subspaces"]:
        for coef, f in sub["coefficients"].items():
            row = FitRow(model_id=model.id, subspace=sub["id"], alpha_lo_deg=sub["alpha_deg"][0],
                         alpha_hi_deg=sub["alpha_deg"][1], beta_lo_deg=sub["beta_deg"][0],
                         beta_hi_deg=sub["beta_deg"][1], coefficient=coef, status=f["status"], samples=f["samples"],
                         mean=_num(f["mean"]), mean_se=_num(f["mean_se"]), r2=_num(f["r2"]), s2=_num(f["s2"]),
                         condition=_num(f["condition"]), lack_of_fit=_num(f["lack_of_fit"]),
                         adequate=bool(f["adequate"]), message=f["message"],
                         mean_se_nominal=_num(f["mean_se_nominal"]), selection=f["selection"], runs=int(f["runs"]),
                         tau=_num(f["tau"]), n_eff=_num(f["n_eff"]), lags=int(f["lags"]))
            terms = [TermRow(position=k, term=t["term"], value=float(t["value"]), se=float(t["se"]),
                             partial_f=_num(t["partial_f"]), regressor_means=dumps(t["regressor_means"]),
                             se_nominal=_num(t["se_nominal"]))
                     for k, t in enumerate(f["terms"])]
            fits.append((row, terms))
    return fits


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def fit_public(row: FitRow) -> dict:
    """A fit as the API returns it: the fields of coefficients.json's per-coefficient entry, plus where it is."""
    return {
        "subspace": row.subspace, "alpha_deg": [row.alpha_lo_deg, row.alpha_hi_deg],
        "beta_deg": [row.beta_lo_deg, row.beta_hi_deg], "coefficient": row.coefficient,
        "status": row.status, "samples": row.samples, "message": row.message, "mean": row.mean,
        "mean_se": row.mean_se, "r2": row.r2, "s2": row.s2, "condition": row.condition,
        "lack_of_fit": row.lack_of_fit, "adequate": row.adequate,
        "mean_se_nominal": row.mean_se_nominal, "selection": row.selection, "runs": row.runs, "tau": row.tau,
        "n_eff": row.n_eff, "lags": row.lags,
        "terms": [{"term": t.term, "value": t.value, "se": t.se, "partial_f": t.partial_f,
                   "regressor_means": json.loads(t.regressor_means), "se_nominal": t.se_nominal} for t in row.terms],
    }


def coefficients_of(session, model: ModelRow) -> dict:
    """A model's stored fits as the ``coefficients.json`` object of ``ebm run`` (what
    :func:`ebm.io.coefficients_csv` flattens); subspaces in the order their fits were stored."""
    from sqlalchemy import select
    from sqlalchemy.orm import selectinload

    rows = session.execute(select(FitRow).where(FitRow.model_id == model.id).options(selectinload(FitRow.terms))
                           .order_by(FitRow.id)).scalars().all()
    subspaces: dict[str, dict] = {}
    for row in rows:
        f = fit_public(row)
        entry = subspaces.setdefault(row.subspace, {"id": row.subspace, "alpha_deg": f["alpha_deg"],
                                                    "beta_deg": f["beta_deg"], "samples": row.samples,
                                                    "coefficients": {}})
        entry["coefficients"][row.coefficient] = {k: v for k, v in f.items()
                                                  if k not in ("subspace", "alpha_deg", "beta_deg", "coefficient")}
    aircraft = json.loads(model.model_json).get("aircraft", "") if model.model_json else ""
    return {"format": "ebm-coefficients/1", "aircraft": aircraft, "subspaces": list(subspaces.values())}


def job_public(job: Job) -> dict:
    return {"id": job.id, "kind": job.kind, "state": job.state, "progress": job.progress, "stage": job.stage,
            "attempts": job.attempts, "max_attempts": job.max_attempts, "error": job.error, "worker_id": job.worker_id,
            "maneuver_id": job.maneuver_id, "model_id": job.model_id, "created_at": utc(job.created_at),
            "started_at": utc(job.started_at), "finished_at": utc(job.finished_at)}


_HEADER = re.compile(r"^\s*([^\[\]]+?)\s*(?:\[([^\]]*)\])?\s*$")


def table_json(text: str) -> dict:
    """A stored CSV table (``name [unit]`` header, ``#`` metadata) as {metadata, units, columns}; empty cells null."""
    meta, rows = {}, []
    for line in text.splitlines():
        if line.startswith("#"):
            k, _, v = line[1:].partition(":")
            if v:
                meta[k.strip()] = v.strip()
        elif line.strip():
            rows.append(line)
    reader = csv.reader(_io.StringIO("\n".join(rows)))
    header = next(reader)
    names, units = [], {}
    for cell in header:
        m = _HEADER.match(cell)
        name = m.group(1) if m else cell
        names.append(name)
        units[name] = (m.group(2) or "") if m else ""
    cols = {n: [] for n in names}
    for r in reader:
        for n, c in zip(names, r):
            cols[n].append(float(c) if c.strip() else None)
    return {"metadata": meta, "units": units, "columns": cols}


def aircraft_public(row: AircraftRow, definition: dict) -> dict:
    return {"id": row.id, "name": row.name, "sha256": row.sha256, "created_at": utc(row.created_at),
            "definition": definition}
