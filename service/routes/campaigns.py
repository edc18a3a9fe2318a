from __future__ import annotations

import json

from fastapi import APIRouter, Depends, File, Form, HTTPException, Request, UploadFile
from fastapi.responses import JSONResponse
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from ebm.aircraft import AircraftError
from ebm.io import LogError

from .. import queue
from ..convert import aircraft_from_bytes, job_public, maneuver_aircraft, maneuver_from_bytes, model_public, utc
from ..auth import Caller
from ..deps import get_session, require
from ..models import AircraftRow, Campaign, Job, JobKind, ManeuverResult, ManeuverRow, ModelRow, Role, utcnow
from ..schemas import CampaignCreate, ModelAccepted, ModelCreate, UploadAccepted
from ..storage import load_blob, sha256_hex, store_blob
from ._common import RowId, get_or_404, latest_job, owned_or_404

router = APIRouter(prefix="/campaigns", tags=["campaigns"])


@router.post("", status_code=201)
def create_campaign(body: CampaignCreate, caller: Caller = Depends(require(Role.uploader)),
                    session: Session = Depends(get_session)) -> dict:
    """A campaign: a set of maneuvers of one aircraft; ``team`` (default: the token's) restricts it to that
    team's tokens."""
    get_or_404(session, AircraftRow, body.aircraft_id, "aircraft")
    team = body.team if "team" in body.model_fields_set else caller.team
    if caller.team is not None and team != caller.team:
        raise HTTPException(403, f"this token belongs to team {caller.team!r}; it cannot make a campaign of "
                                 f"{'no team' if team is None else 'team ' + repr(team)}")
    if caller.team is None and team is not None and caller.role != Role.admin.value:
        raise HTTPException(403, f"a campaign of team {team!r} is made by a token of that team or an admin token")
    same_team = Campaign.team.is_(None) if team is None else Campaign.team == team
    where = f" in team {team!r}" if team is not None else " among the campaigns of no team"
    if session.execute(select(Campaign.id).where(Campaign.name == body.name, same_team)).first():
        raise HTTPException(409, f"a campaign named {body.name!r} exists{where}; choose another name")
    row = Campaign(name=body.name, aircraft_id=body.aircraft_id, created_at=utcnow(), team=team)
    session.add(row)
    try:
        session.commit()
    except IntegrityError:
        session.rollback()
        raise HTTPException(409, f"a campaign named {body.name!r} exists{where}; choose another name") from None
    return {"id": row.id, "team": row.team}


@router.get("/{campaign_id}")
def get_campaign(campaign_id: RowId, caller: Caller = Depends(require(Role.reader)),
                 session: Session = Depends(get_session)) -> dict:
    """The campaign with its maneuvers (and their estimation), jobs and models."""
    c = owned_or_404(session, caller, Campaign, campaign_id, "campaign")
    mans = session.execute(select(ManeuverRow).where(ManeuverRow.campaign_id == c.id).order_by(ManeuverRow.id)).scalars().all()
    models = session.execute(select(ModelRow).where(ModelRow.campaign_id == c.id).order_by(ModelRow.id)).scalars().all()
    ids = [m.id for m in mans]
    results = {r.maneuver_id: r for r in session.execute(
        select(ManeuverResult.maneuver_id, ManeuverResult.diverged, ManeuverResult.health)
        .where(ManeuverResult.maneuver_id.in_(ids))).all()}
    jobs = session.execute(select(Job).where(
        (Job.maneuver_id.in_(ids)) | (Job.model_id.in_([m.id for m in models]))).order_by(Job.id)).scalars().all()
    last = {}
    for j in jobs:
        last[(j.kind, j.maneuver_id or j.model_id)] = j
    return {
        "id": c.id, "name": c.name, "aircraft_id": c.aircraft_id, "team": c.team, "created_at": utc(c.created_at),
        "maneuvers": [{
            "id": m.id, "name": m.name, "filename": m.filename, "sha256": m.sha256, "samples": m.samples,
            "duration_s": m.duration_s, "created_at": utc(m.created_at),
            "job_id": last[("estimate", m.id)].id if ("estimate", m.id) in last else None,
            "state": last[("estimate", m.id)].state if ("estimate", m.id) in last else None,
            "diverged": results[m.id].diverged if m.id in results else None,
            "health": results[m.id].health if m.id in results else None,
        } for m in mans],
        "models": [{**model_public(m),
                    "job_id": last[("model", m.id)].id if ("model", m.id) in last else None,
                    "state": last[("model", m.id)].state if ("model", m.id) in last else None} for m in models],
        "jobs": [job_public(j) for j in jobs],
    }


def _read_limited(upload: UploadFile, limit: int) -> bytes:
    chunks, size = [], 0
    while True:
        chunk = upload.file.read(1 << 20)
        if not chunk:
            break
        size += len(chunk)
        if size > limit:
            raise HTTPException(413, f"{upload.filename or 'the file'}: larger than the upload limit of {limit} bytes "
                                     f"(EBM_MAX_UPLOAD_BYTES)")
        chunks.append(chunk)
    return b"".join(chunks)


@router.post("/{campaign_id}/maneuvers", status_code=202, response_model=UploadAccepted,
             responses={200: {"model": UploadAccepted, "description": "these bytes are already a maneuver here"},
                        422: {"description": "the file is not a valid maneuver log (its bytes are kept)"}})
def upload_maneuver(campaign_id: RowId, request: Request, file: UploadFile = File(..., description="maneuver log: CSV (Maneuver log v1), MATLAB .mat or Parquet"),
                    name: str | None = Form(None, description="maneuver name (default: the log's '# maneuver:' or "
                                                              "the file name)"),
                    caller: Caller = Depends(require(Role.uploader)), session: Session = Depends(get_session)):
    """Store the log's bytes first, then parse it and queue its estimation: 202 ``{maneuver_id, job_id}``."""
    settings = request.app.state.settings
    data = read_upload(request, caller, campaign_id, file)
    accepted = accept_upload(session, settings, caller, campaign_id, data, file.filename, name)
    if accepted.existing:
        return JSONResponse(accepted.model_dump(), status_code=200)
    return accepted


def read_upload(request: Request, caller: Caller, campaign_id: int, upload: UploadFile) -> bytes:
    """The uploaded file's bytes (413 over the limit), read only once the caller may see the campaign (404):
    nothing of someone else's is kept, and no write lock is held while the file is copied (the API's and the
    pages' upload)."""
    with request.app.state.read_sessions() as read:
        owned_or_404(read, caller, Campaign, campaign_id, "campaign")
    return _read_limited(upload, request.app.state.settings.max_upload_bytes)


def accept_upload(session: Session, settings, caller: Caller, campaign_id: int, data: bytes, filename: str | None,
                  name: str | None) -> UploadAccepted:
    """Keep an uploaded log's bytes, parse it and queue its estimation (the API's and the pages' upload).
    ``existing`` is true when the campaign already has these bytes.  Raises HTTPException 404, 409 or 422."""
    digest = sha256_hex(data)  # before the transaction: hashing 64 MiB takes a tenth of a second
    campaign = owned_or_404(session, caller, Campaign, campaign_id, "campaign")
    filename = (filename or "upload.csv").replace("\\", "/").rsplit("/", 1)[-1][:255]
    existing = _existing(session, campaign_id, digest)
    if existing is not None:  # these bytes are a maneuver here already (so they are stored)
        session.commit()
        return existing
    ac_row = session.get(AircraftRow, campaign.aircraft_id)
    ac_id, ac_bytes = ac_row.id, load_blob(session, ac_row.sha256)
    store_blob(session, data, filename, digest)  # committed before anything can fail
    # parsed with no transaction open: SQLite's write lock is not held while the log is read (service.db)
    try:
        aircraft = aircraft_from_bytes(ac_bytes, f"aircraft {ac_id}")
        m = maneuver_from_bytes(data, filename, (name or "").strip() or None, aircraft)
        maneuver_aircraft(m, aircraft, filename)  # a log the worker could not estimate is refused here
    except (LogError, AircraftError) as e:
        raise HTTPException(422, f"{e} (the file's bytes are stored as sha256 {digest}; nothing else was)") from None
    existing = _existing(session, campaign_id, digest)  # the same bytes arrived in another request meanwhile
    if existing is not None:
        session.commit()
        return existing
    clash = session.execute(select(ManeuverRow).where(ManeuverRow.campaign_id == campaign_id,
                                                      ManeuverRow.name == m.name)).scalar_one_or_none()
    if clash is not None:
        raise HTTPException(409, f"campaign {campaign_id} already has a maneuver named {m.name!r} (id {clash.id}, "
                                 f"other content); pass another 'name' with the upload")
    row = ManeuverRow(campaign_id=campaign_id, sha256=digest, name=m.name, filename=filename, samples=int(m.t.size),
                      duration_s=float(m.t[-1] - m.t[0]), created_at=utcnow())
    session.add(row)
    try:
        session.flush()
        job = queue.enqueue(session, JobKind.estimate, maneuver_id=row.id, max_attempts=settings.max_attempts)
        session.commit()
    except IntegrityError:  # the same bytes (or name) arrived at the same moment in another request
        session.rollback()
        existing = _existing(session, campaign_id, digest)
        if existing is not None:
            return existing
        raise HTTPException(409, f"campaign {campaign_id} already has a maneuver named {m.name!r}; "
                                 f"pass another 'name' with the upload") from None
    return UploadAccepted(maneuver_id=row.id, job_id=job.id, name=row.name, sha256=digest, existing=False)


def _existing(session: Session, campaign_id: int, digest: str) -> UploadAccepted | None:
    row = session.execute(select(ManeuverRow).where(ManeuverRow.campaign_id == campaign_id,
                                                    ManeuverRow.sha256 == digest)).scalar_one_or_none()
    if row is None:
        return None
    job = latest_job(session, JobKind.estimate, maneuver_id=row.id)
    return UploadAccepted(maneuver_id=row.id, job_id=job.id if job else None, name=row.name, sha256=digest,
                          existing=True)


@router.post("/{campaign_id}/models", status_code=202, response_model=ModelAccepted)
def create_model(campaign_id: RowId, body: ModelCreate, request: Request,
                 caller: Caller = Depends(require(Role.uploader)), session: Session = Depends(get_session)):
    """Queue modeling and validation over the campaign's estimated maneuvers (it waits for pending estimates)."""
    return queue_model(session, request.app.state.settings, caller, campaign_id, body)


def queue_model(session: Session, settings, caller: Caller, campaign_id: int, body: ModelCreate) -> ModelAccepted:
    """Queue a model of the campaign (the API's and the pages'); raises HTTPException 404, 409 or 422."""
    owned_or_404(session, caller, Campaign, campaign_id, "campaign")
    names = set(session.execute(select(ManeuverRow.name).where(ManeuverRow.campaign_id == campaign_id)).scalars())
    if not names:
        raise HTTPException(409, f"campaign {campaign_id} has no maneuvers yet; upload logs first")
    unknown = [h for h in body.holdout if h not in names]
    if unknown:
        raise HTTPException(422, f"holdout {', '.join(unknown)}: no such maneuver in campaign {campaign_id} "
                                 f"(maneuvers: {', '.join(sorted(names))})")
    row = ModelRow(campaign_id=campaign_id, holdout=json.dumps(body.holdout),
                   options=json.dumps(body.options.model_dump()), diagnose=body.diagnose, created_at=utcnow())
    session.add(row)
    session.flush()
    job = queue.enqueue(session, JobKind.model, model_id=row.id, max_attempts=settings.max_attempts)
    session.commit()
    return ModelAccepted(model_id=row.id, job_id=job.id)
