"""Lookups shared by the routes: a row or a 404 that says which.  Everything in a campaign is looked up
through :func:`owned_or_404`, which answers a campaign the caller's team may not see (service.auth) with
the same 404 as an id that does not exist."""
from __future__ import annotations

from typing import Annotated

from fastapi import HTTPException, Path
from sqlalchemy import select
from sqlalchemy.orm import Session

from ..auth import Caller
from ..models import Campaign, Job, JobKind, ManeuverRow, ModelRow

#: a row's id in a path: a positive 32-bit integer, PostgreSQL's INTEGER (a larger one is a 422, not a
#: database overflow and a 500)
MAX_ROW_ID = 2**31 - 1
RowId = Annotated[int, Path(ge=1, le=MAX_ROW_ID, description="the id the resource was created with")]


def get_or_404(session: Session, cls, ident: int, what: str):
    row = session.get(cls, ident)
    if row is None:
        raise HTTPException(404, f"no {what} with id {ident}")
    return row


def campaign_of(session: Session, row) -> Campaign:
    """The campaign a campaign, maneuver, model or job belongs to."""
    if isinstance(row, Campaign):
        return row
    if isinstance(row, Job):
        row = session.get(ManeuverRow, row.maneuver_id) if row.maneuver_id is not None else session.get(ModelRow, row.model_id)
    return session.get(Campaign, row.campaign_id)


def owned_or_404(session: Session, caller: Caller, cls, ident: int, what: str):
    """The campaign, maneuver, model or job ``ident``, or a 404 when there is none or its campaign's team is
    not the caller's (the same answer, so an id tells nothing of other teams)."""
    row = get_or_404(session, cls, ident, what)
    if not caller.sees(campaign_of(session, row).team):
        raise HTTPException(404, f"no {what} with id {ident}")
    return row


def latest_job(session: Session, kind: JobKind, **where) -> Job | None:
    q = select(Job).where(Job.kind == kind.value)
    for k, v in where.items():
        q = q.where(getattr(Job, k) == v)
    return session.execute(q.order_by(Job.id.desc()).limit(1)).scalar_one_or_none()
