"""Lookups shared by the routes: a row or a 404 that says which."""
from __future__ import annotations

from typing import Annotated

from fastapi import HTTPException, Path
from sqlalchemy import select
from sqlalchemy.orm import Session

from ..models import Job, JobKind

#: a row's id in a path: a positive 64-bit integer (a larger one is a 422, not a database overflow)
RowId = Annotated[int, Path(ge=1, le=2**63 - 1, description="the id the resource was created with")]


def get_or_404(session: Session, cls, ident: int, what: str):
    row = session.get(cls, ident)
    if row is None:
        raise HTTPException(404, f"no {what} with id {ident}")
    return row


def latest_job(session: Session, kind: JobKind, **where) -> Job | None:
    q = select(Job).where(Job.kind == kind.value)
    for k, v in where.items():
        q = q.where(getattr(Job, k) == v)
    return session.execute(q.order_by(Job.id.desc()).limit(1)).scalar_one_or_none()
