from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from ..auth import lookup_token
from ..deps import get_session
from ..models import Job, Role

router = APIRouter(tags=["health"])


@router.get("/health")
def health(request: Request, session: Session = Depends(get_session)) -> dict:
    """Liveness (no token needed).  To an admin token of no team (which sees every campaign) also the
    schema revision, whether a worker is embedded, and the queue's jobs per state: other tokens would learn
    of other teams' work from them."""
    out = {"status": "ok"}
    scheme, _, token = request.headers.get("authorization", "").partition(" ")
    row = lookup_token(session, token.strip()) if scheme.lower() == "bearer" and token.strip() else None
    if row is not None and row.role == Role.admin.value and row.team is None:
        counts = dict(session.execute(select(Job.state, func.count()).group_by(Job.state)).all())
        out.update(schema_revision=request.app.state.schema_revision,
                   embedded_worker=request.app.state.worker_thread is not None, jobs=counts)
    session.commit()
    return out
