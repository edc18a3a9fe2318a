from __future__ import annotations

from fastapi import APIRouter, Depends
from sqlalchemy import select
from sqlalchemy.orm import Session

from ..convert import job_public, utc
from ..auth import Caller
from ..deps import get_session, require
from ..models import Job, JobEvent, Role
from ..schemas import JobPublic
from ._common import RowId, owned_or_404

router = APIRouter(prefix="/jobs", tags=["jobs"])


@router.get("/{job_id}", response_model=JobPublic)
def get_job(job_id: RowId, caller: Caller = Depends(require(Role.reader)), session: Session = Depends(get_session)):
    """State, progress (0-1), attempts, error, times, and what happened to it (events)."""
    job = owned_or_404(session, caller, Job, job_id, "job")
    events = session.execute(select(JobEvent).where(JobEvent.job_id == job_id).order_by(JobEvent.id)).scalars()
    return {**job_public(job), "events": [{"event": e.event, "worker_id": e.worker_id, "detail": e.detail,
                                           "at": utc(e.at)} for e in events]}
