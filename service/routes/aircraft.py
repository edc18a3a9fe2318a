from __future__ import annotations

import json

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from sqlalchemy import select
from sqlalchemy.orm import Session

from ebm.aircraft import AircraftError

from ..auth import Caller
from ..convert import aircraft_from_bytes, aircraft_public
from ..deps import get_session, require
from ..models import AircraftRow, Role, utcnow
from ..storage import load_blob, store_blob
from ._common import RowId, get_or_404

router = APIRouter(prefix="/aircraft", tags=["aircraft"])


@router.post("", status_code=201, responses={200: {"description": "the same file was registered before"}},
             openapi_extra={"requestBody": {"required": True, "description": "an Aircraft file v1 (see DESIGN.md)",
                                            "content": {"application/json": {"schema": {"type": "object"}}}}})
async def create_aircraft(request: Request, _: Caller = Depends(require(Role.admin)),
                          session: Session = Depends(get_session)):
    """Register an Aircraft file v1 (the JSON body, stored byte for byte): 201 ``{id}``, or 200 if known."""
    data = await request.body()
    limit = request.app.state.settings.max_upload_bytes
    if len(data) > limit:
        raise HTTPException(413, f"the aircraft file is {len(data)} bytes; the limit is {limit}")
    return await run_in_threadpool(_create, session, data)


def _create(session: Session, data: bytes):
    digest = store_blob(session, data, "aircraft.json")
    try:
        ac = aircraft_from_bytes(data, "aircraft file")
    except AircraftError as e:
        raise HTTPException(422, str(e)) from None
    row = session.execute(select(AircraftRow).where(AircraftRow.sha256 == digest)).scalar_one_or_none()
    if row is not None:
        return JSONResponse({"id": row.id, "existing": True}, status_code=200)
    row = AircraftRow(name=ac.name, sha256=digest, created_at=utcnow())
    session.add(row)
    session.commit()
    return JSONResponse({"id": row.id, "existing": False}, status_code=201)


@router.get("/{aircraft_id}")
def get_aircraft(aircraft_id: RowId, _: Caller = Depends(require(Role.reader)), session: Session = Depends(get_session)):
    """The aircraft's name, hash and its file as uploaded (parsed JSON)."""
    row = get_or_404(session, AircraftRow, aircraft_id, "aircraft")
    return aircraft_public(row, json.loads(load_blob(session, row.sha256).decode("utf-8-sig")))
