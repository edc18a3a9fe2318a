from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from ..deps import bearer_token, caller_of, get_session
from ..models import Job

router = APIRouter(tags=["health"])


@router.get("/health")
def health(request: Request, session: Session = Depends(get_session)) -> dict:
    """Liveness (no token needed).  To an admin token of no team (which sees every campaign) also the
    schema revision, whether a worker is embedded, and the queue's jobs per state: other tokens would learn
    of other teams' work from them."""
    out = {"status": "ok"}
    caller = caller_of(request, bearer_token(request))
    if caller is not None and caller.sees_everything:
        counts = dict(session.execute(select(Job.state, func.count()).group_by(Job.state)).all())
        out.update(schema_revision=request.app.state.schema_revision,
                   embedded_worker=request.app.state.worker_thread is not None, jobs=counts)
    session.commit()
    return out
