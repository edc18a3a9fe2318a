from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, HTTPException, Query
from fastapi.responses import PlainTextResponse
from sqlalchemy.orm import Session

from ..convert import table_json
from ..auth import Caller
from ..deps import get_session, require
from ..models import JobKind, ManeuverResult, ManeuverRow, Role
from ._common import RowId, latest_job, owned_or_404

router = APIRouter(prefix="/maneuvers", tags=["maneuvers"])


def _result(session: Session, caller: Caller, maneuver_id: int) -> ManeuverResult:
    owned_or_404(session, caller, ManeuverRow, maneuver_id, "maneuver")
    res = session.get(ManeuverResult, maneuver_id)
    if res is None:
        job = latest_job(session, JobKind.estimate, maneuver_id=maneuver_id)
        state = f"its estimation job {job.id} is {job.state}" if job else "no estimation job exists"
        extra = f": {job.error}" if job is not None and job.error else ""
        raise HTTPException(409, f"maneuver {maneuver_id} has no estimation results yet ({state}{extra})")
    return res


def _table(text: str, fmt: str, name: str):
    if fmt == "csv":
        return PlainTextResponse(text, media_type="text/csv; charset=utf-8",
                                 headers={"Content-Disposition": f'attachment; filename="{name}"'})
    return table_json(text)


@router.get("/{maneuver_id}/smoothed")
def smoothed(maneuver_id: RowId, format: Literal["json", "csv"] = Query("json"),
             caller: Caller = Depends(require(Role.reader)), session: Session = Depends(get_session)):
    """The smoothed history (states, sigmas, alpha, beta, V, coefficients), as ``ebm estimate`` writes it."""
    res = _result(session, caller, maneuver_id)
    if res.smoothed_csv is None:
        raise HTTPException(409, f"maneuver {maneuver_id}: the filter diverged, so there is no smoothed history "
                                 f"({res.health}); its innovations are kept")
    return _table(res.smoothed_csv, format, f"smoothed-{maneuver_id}.csv")


@router.get("/{maneuver_id}/innovations")
def innovations(maneuver_id: RowId, format: Literal["json", "csv"] = Query("json"),
                caller: Caller = Depends(require(Role.reader)), session: Session = Depends(get_session)):
    """The filter's innovations and their predicted standard deviations per channel."""
    return _table(_result(session, caller, maneuver_id).innovations_csv, format, f"innovations-{maneuver_id}.csv")
