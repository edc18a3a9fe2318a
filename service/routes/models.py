from __future__ import annotations

import json
from typing import Literal

from fastapi import APIRouter, Depends, HTTPException, Query
from fastapi.responses import Response
from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from ..convert import fit_public, job_public, model_public
from ..auth import Caller
from ..deps import get_session, require
from ..models import FitRow, JobKind, ModelRow, Role
from ._common import RowId, latest_job, owned_or_404

router = APIRouter(prefix="/models", tags=["models"])
COEFFICIENTS = ("CX", "CY", "CZ", "Cl", "Cm", "Cn")


def _done(session: Session, caller: Caller, model_id: int) -> ModelRow:
    row = owned_or_404(session, caller, ModelRow, model_id, "model")
    if row.model_json is None:
        job = latest_job(session, JobKind.model, model_id=model_id)
        state = f"its job {job.id} is {job.state}" + (f": {job.error}" if job.error else "") if job else "no job"
        raise HTTPException(409, f"model {model_id} is not ready ({state})")
    return row


@router.get("/{model_id}")
def get_model(model_id: RowId, caller: Caller = Depends(require(Role.reader)), session: Session = Depends(get_session)):
    """The model's settings, its job, and per maneuver of the campaign its role: modeled, held out, or left out
    with the reason (the filter diverged, the estimation failed); ``maneuvers`` is null until the job has run."""
    row = owned_or_404(session, caller, ModelRow, model_id, "model")
    job = latest_job(session, JobKind.model, model_id=model_id)
    return {**model_public(row), "job": None if job is None else job_public(job)}


@router.get("/{model_id}/subspaces")
def subspaces(model_id: RowId, caller: Caller = Depends(require(Role.reader)), session: Session = Depends(get_session)):
    """The Table-1 sample counts: band edges [deg], counts per subspace id, samples outside, and the table as text."""
    return json.loads(_done(session, caller, model_id).subspaces_json)


@router.get("/{model_id}/coefficients")
def coefficients(model_id: RowId,
                 coefficient: Literal["CX", "CY", "CZ", "Cl", "Cm", "Cn"] | None = Query(None),
                 subspace: str | None = Query(None, pattern=r"^[A-Z]{1,2}[0-9]{1,3}$", description="e.g. B4"),
                 caller: Caller = Depends(require(Role.reader)), session: Session = Depends(get_session)):
    """Per subspace and coefficient: status, samples, mean, R^2, s^2, condition, lack of fit, and the selected
    terms with value, standard error and partial F (both filters optional)."""
    _done(session, caller, model_id)
    q = select(FitRow).where(FitRow.model_id == model_id).options(selectinload(FitRow.terms)).order_by(FitRow.id)
    if coefficient is not None:
        q = q.where(FitRow.coefficient == coefficient)
    if subspace is not None:
        q = q.where(FitRow.subspace == subspace)
    fits = [fit_public(f) for f in session.execute(q).scalars()]
    if subspace is not None and not fits:
        raise HTTPException(404, f"model {model_id} has no subspace {subspace!r}")
    return {"model_id": model_id, "fits": fits}


@router.get("/{model_id}/validation")
def validation(model_id: RowId, caller: Caller = Depends(require(Role.reader)), session: Session = Depends(get_session)):
    """Per maneuver and channel: RMS [SI], Theil U, R^2 of the identified model's simulation."""
    return json.loads(_done(session, caller, model_id).validation_json)


@router.get("/{model_id}/model.json")
def model_file(model_id: RowId, caller: Caller = Depends(require(Role.reader)), session: Session = Depends(get_session)):
    """The model file ``ebm evaluate`` reads."""
    return Response(_done(session, caller, model_id).model_json, media_type="application/json")
