"""The dashboard: server-rendered pages over the same data and the same tokens as the API.

A person logs in with an API token (``ebm token create``); the token is kept in an HttpOnly, SameSite=Strict
cookie and checked exactly as the API checks its bearer token (readers see, uploaders also upload and start
models).  Pages: campaigns (``/``), a campaign with its maneuvers, their jobs' state and progress (the page
refreshes itself while a job is queued or running), an upload form and a form to start a model; a model with
the Table-1 grid whose cells open that subspace's fits and a figure, the validation, the diagnosis and the
downloads (model.json, coefficients and validation as CSV, the report page).  Not in the OpenAPI schema.
"""
from __future__ import annotations

import json
from pathlib import Path

from fastapi import APIRouter, Depends, File, Form, HTTPException, Request, UploadFile
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.templating import Jinja2Templates
from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from .auth import Caller, allows, lookup_token
from .convert import coefficients_of, fit_public, model_maneuvers, utc
from .deps import caller_of, get_session
from .models import AircraftRow, Campaign, FitRow, Job, JobKind, ManeuverResult, ManeuverRow, ModelRow, Role
from .routes._common import RowId, latest_job, owned_or_404
from .routes.campaigns import accept_upload, queue_model, read_upload
from .schemas import ModelCreate

__all__ = ["router", "COOKIE", "LoginRequired"]

router = APIRouter(include_in_schema=False)
templates = Jinja2Templates(directory=str(Path(__file__).parent / "templates"))
COOKIE = "ebm_token"
#: a page refreshes itself this often [s] while one of its jobs is queued or running
REFRESH_SECONDS = 2
_DOWNLOADS = {"model.json": "application/json", "coefficients.csv": "text/csv; charset=utf-8",
              "validation.csv": "text/csv; charset=utf-8", "report.html": "text/html; charset=utf-8"}


class LoginRequired(Exception):
    """No valid token in the cookie: the app sends the browser to the login page, then back to ``path``."""

    def __init__(self, path: str):
        self.path = path


def page_role(role: Role):
    """A dependency that admits a cookie token of ``role`` or above (login page without one, 403 below);
    its value is the :class:`~service.auth.Caller`, whose team limits the campaigns it sees."""

    def check(request: Request) -> Caller:
        caller = caller_of(request, request.cookies.get(COOKIE, ""))
        if caller is None:
            raise LoginRequired(request.url.path)
        if not allows(caller.role, role):
            raise HTTPException(403, f"this token's role is {caller.role}; this needs {role.value} or above")
        return caller

    return check


def _page(request: Request, name: str, status: int = 200, **context) -> HTMLResponse:
    return templates.TemplateResponse(request, name, context, status_code=status)


def _safe_next(path: str | None) -> str:
    """Only a path of this site (no scheme, no host, no protocol-relative //) may be returned to after login."""
    return path if path and path.startswith("/") and not path.startswith("//") else "/"


@router.get("/login", response_class=HTMLResponse)
def login_form(request: Request, next: str = "/"):
    return _page(request, "login.html.j2", next=_safe_next(next), error=None)


@router.post("/login")
def login(request: Request, token: str = Form(...), next: str = Form("/"), session: Session = Depends(get_session)):
    row = lookup_token(session, token.strip())
    if row is None:
        return _page(request, "login.html.j2", 401, next=_safe_next(next),
                     error="unknown or revoked token; an admin makes one with 'ebm token create --role reader'")
    resp = RedirectResponse(_safe_next(next), status_code=303)
    resp.set_cookie(COOKIE, token.strip(), httponly=True, samesite="strict",
                    secure=request.url.scheme == "https", path="/")
    return resp


@router.post("/logout")
def logout():
    resp = RedirectResponse("/login", status_code=303)
    resp.delete_cookie(COOKIE, path="/")
    return resp


@router.get("/", response_class=HTMLResponse)
def campaigns(request: Request, caller: Caller = Depends(page_role(Role.reader)),
              session: Session = Depends(get_session)):
    rows = [c for c in session.execute(select(Campaign).order_by(Campaign.id)).scalars() if caller.sees(c.team)]
    aircraft = {a.id: a.name for a in session.execute(select(AircraftRow)).scalars()}
    items = [{"id": c.id, "name": c.name, "aircraft": aircraft.get(c.aircraft_id, "?"), "maneuvers": len(c.maneuvers),
              "models": len(c.models), "created": utc(c.created_at)} for c in rows]
    return _page(request, "campaigns.html.j2", campaigns=items, role=caller.role, aircraft=sorted(aircraft.items()))


def _campaign_view(session: Session, caller: Caller, campaign_id: int) -> dict:
    c = owned_or_404(session, caller, Campaign, campaign_id, "campaign")
    mans = session.execute(select(ManeuverRow).where(ManeuverRow.campaign_id == c.id).order_by(ManeuverRow.id)).scalars().all()
    models = session.execute(select(ModelRow).where(ModelRow.campaign_id == c.id).order_by(ModelRow.id)).scalars().all()
    health = {r.maneuver_id: r for r in session.execute(
        select(ManeuverResult.maneuver_id, ManeuverResult.diverged, ManeuverResult.health)
        .where(ManeuverResult.maneuver_id.in_([m.id for m in mans]))).all()}
    maneuvers, busy = [], False
    for m in mans:
        job = latest_job(session, JobKind.estimate, maneuver_id=m.id)
        busy |= job is not None and job.state in ("queued", "running")
        r = health.get(m.id)
        maneuvers.append({"id": m.id, "name": m.name, "filename": m.filename, "samples": m.samples,
                          "duration_s": m.duration_s, "job": _job(job),
                          "health": None if r is None else r.health, "diverged": None if r is None else r.diverged})
    model_items = []
    for md in models:
        job = latest_job(session, JobKind.model, model_id=md.id)
        busy |= job is not None and job.state in ("queued", "running")
        model_items.append({"id": md.id, "holdout": json.loads(md.holdout), "diagnose": bool(md.diagnose),
                            "job": _job(job), "created": utc(md.created_at)})
    return {"campaign": {"id": c.id, "name": c.name, "aircraft_id": c.aircraft_id}, "maneuvers": maneuvers,
            "models": model_items, "busy": busy}


def _job(job: Job | None) -> dict | None:
    if job is None:
        return None
    return {"id": job.id, "state": job.state, "progress": job.progress, "stage": job.stage, "error": job.error,
            "attempts": job.attempts}


@router.get("/campaigns/{campaign_id}", response_class=HTMLResponse)
def campaign(campaign_id: RowId, request: Request, caller: Caller = Depends(page_role(Role.reader)),
             session: Session = Depends(get_session), uploaded: str | None = None):
    view = _campaign_view(session, caller, campaign_id)
    return _page(request, "campaign.html.j2", role=caller.role, notice=f"uploaded {uploaded}" if uploaded else None,
                 error=None, refresh=REFRESH_SECONDS if view["busy"] else None, **view)


def _campaign_error(request: Request, session: Session, campaign_id: int, caller: Caller, e: HTTPException):
    """The campaign page again with a form's error on it; an unknown campaign stays a 404."""
    if e.status_code == 404:
        raise e
    view = _campaign_view(session, caller, campaign_id)
    return _page(request, "campaign.html.j2", e.status_code, role=caller.role, notice=None, error=e.detail,
                 refresh=None, **view)


@router.post("/campaigns/{campaign_id}/upload")
def upload(campaign_id: RowId, request: Request, file: UploadFile = File(...), name: str = Form(""),
           caller: Caller = Depends(page_role(Role.uploader)), session: Session = Depends(get_session)):
    settings = request.app.state.settings
    try:
        data = read_upload(request, caller, campaign_id, file)
        accepted = accept_upload(session, settings, caller, campaign_id, data, file.filename, name or None)
    except HTTPException as e:
        return _campaign_error(request, session, campaign_id, caller, e)
    what = f"{accepted.name} (already here)" if accepted.existing else accepted.name
    return RedirectResponse(f"/campaigns/{campaign_id}?uploaded={what}", status_code=303)


@router.post("/campaigns/{campaign_id}/model")
def start_model(campaign_id: RowId, request: Request, holdout: list[str] = Form(default=[]), diagnose: str = Form(""),
                caller: Caller = Depends(page_role(Role.uploader)), session: Session = Depends(get_session)):
    try:
        accepted = queue_model(session, request.app.state.settings, caller, campaign_id,
                               ModelCreate(holdout=holdout, diagnose=bool(diagnose)))
    except HTTPException as e:
        return _campaign_error(request, session, campaign_id, caller, e)
    return RedirectResponse(f"/models/{accepted.model_id}", status_code=303)


def _grid(model_row: ModelRow) -> dict:
    from ebm.report import count_colour

    sub = json.loads(model_row.subspaces_json)
    a_edges, b_edges, counts = sub["alpha_edges_deg"], sub["beta_edges_deg"], sub["counts"]
    most = max(counts.values(), default=0)
    ids = sorted(counts, key=lambda k: (k.rstrip("0123456789"), int(k[len(k.rstrip("0123456789")):])))
    rows = {}
    for sid in ids:
        rows.setdefault(sid.rstrip("0123456789"), []).append(
            {"id": sid, "samples": counts[sid], "colour": count_colour(counts[sid], most)})
    labels = [f"{a_edges[j]:g}..{a_edges[j + 1]:g}" for j in range(len(a_edges) - 1)]
    beta = [f"{b_edges[i]:g}..{b_edges[i + 1]:g}" for i in range(len(b_edges) - 1)]
    return {"alpha_labels": labels, "rows": [{"label": beta[k], "cells": cells} for k, cells in enumerate(rows.values())]}


@router.get("/models/{model_id}", response_class=HTMLResponse)
def model(model_id: RowId, request: Request, caller: Caller = Depends(page_role(Role.reader)),
          session: Session = Depends(get_session)):
    from ebm.report import theil_colour

    row = owned_or_404(session, caller, ModelRow, model_id, "model")
    job = latest_job(session, JobKind.model, model_id=model_id)
    ready = row.model_json is not None
    context = {"model": {"id": row.id, "campaign_id": row.campaign_id, "holdout": json.loads(row.holdout),
                         "diagnose": bool(row.diagnose), "has_report": row.report_html is not None},
               "job": _job(job), "ready": ready, "role": caller.role, "maneuvers": model_maneuvers(row),
               "refresh": REFRESH_SECONDS if job is not None and job.state in ("queued", "running") else None}
    if ready:
        validation = json.loads(row.validation_json)
        channels = sorted({ch for v in validation["maneuvers"] for ch in v["channels"]})
        context.update(grid=_grid(row), validation=validation, channels=channels, theil_colour=theil_colour,
                       diagnosis=json.loads(row.diagnosis_json) if row.diagnosis_json else None)
    return _page(request, "model.html.j2", **context)


@router.get("/models/{model_id}/subspaces/{subspace}", response_class=HTMLResponse)
def subspace(model_id: RowId, subspace: str, request: Request, caller: Caller = Depends(page_role(Role.reader)),
             session: Session = Depends(get_session)):
    row = _ready(session, caller, model_id)
    fits = session.execute(select(FitRow).where(FitRow.model_id == model_id, FitRow.subspace == subspace)
                           .options(selectinload(FitRow.terms)).order_by(FitRow.id)).scalars().all()
    if not fits:
        raise HTTPException(404, f"model {model_id} has no subspace {subspace!r}")
    return _page(request, "subspace.html.j2", role=caller.role, model={"id": row.id, "campaign_id": row.campaign_id},
                 subspace=subspace, fits=[fit_public(f) for f in fits])


@router.get("/models/{model_id}/subspaces/{subspace}/figure.png")
def subspace_png(model_id: RowId, subspace: str, caller: Caller = Depends(page_role(Role.reader)),
                 session: Session = Depends(get_session)):
    from ebm.figures import png_bytes, subspace_figure
    from ebm.model import AeroModel

    aero = AeroModel.from_dict(json.loads(_ready(session, caller, model_id).model_json), source=f"model {model_id}")
    try:
        fig = subspace_figure(aero, subspace)
    except ValueError as e:
        raise HTTPException(404, str(e)) from None
    return Response(png_bytes({"f": fig}, dpi=100)["f"], media_type="image/png")


@router.get("/models/{model_id}/files/{name}")
def download(model_id: RowId, name: str, caller: Caller = Depends(page_role(Role.reader)),
             session: Session = Depends(get_session)):
    from ebm.io import coefficients_csv, validation_csv

    if name not in _DOWNLOADS:
        raise HTTPException(404, f"no file {name!r}; the files are {', '.join(_DOWNLOADS)}")
    row = _ready(session, caller, model_id)
    if name == "model.json":
        body = row.model_json
    elif name == "validation.csv":
        body = validation_csv(json.loads(row.validation_json))
    elif name == "coefficients.csv":
        body = coefficients_csv(coefficients_of(session, row))
    else:
        if row.report_html is None:
            raise HTTPException(404, f"model {model_id} has no report (it was made before reports were kept)")
        body = row.report_html
    return Response(body, media_type=_DOWNLOADS[name],
                    headers={"Content-Disposition": f'attachment; filename="model-{model_id}-{name}"'})


def _ready(session: Session, caller: Caller, model_id: int) -> ModelRow:
    row = owned_or_404(session, caller, ModelRow, model_id, "model")
    if row.model_json is None:
        raise HTTPException(409, f"model {model_id} is not ready yet")
    return row
