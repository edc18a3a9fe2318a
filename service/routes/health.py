from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from ..deps import get_session
from ..models import Job

router = APIRouter(tags=["health"])


@router.get("/health")
def health(request: Request, session: Session = Depends(get_session)) -> dict:
    """Liveness and the queue's size (no token needed)."""
    counts = dict(session.execute(select(Job.state, func.count()).group_by(Job.state)).all())
    session.commit()
    return {"status": "ok", "schema_revision": request.app.state.schema_revision,
            "embedded_worker": request.app.state.worker_thread is not None, "jobs": counts}
