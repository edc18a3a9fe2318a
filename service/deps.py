"""Request dependencies: one database session per request, and the bearer token's role and team."""
from __future__ import annotations

from collections.abc import Iterator

from fastapi import HTTPException, Request
from sqlalchemy.orm import Session

from .auth import Caller, allows, lookup_token
from .models import Role

__all__ = ["get_session", "require", "bearer_token", "caller_of"]


def get_session(request: Request) -> Iterator[Session]:
    """The request's session: GET and HEAD get one that does not take the database's write lock."""
    read = request.method in ("GET", "HEAD")
    s = (request.app.state.read_sessions if read else request.app.state.sessions)()
    try:
        yield s
    finally:
        s.close()


_WHAT = {Role.reader: "reading", Role.uploader: "uploading logs, creating campaigns and starting models",
         Role.admin: "registering aircraft"}


def bearer_token(request: Request) -> str:
    """The token of the request's ``Authorization: Bearer`` header, or ''."""
    scheme, _, token = request.headers.get("authorization", "").partition(" ")
    return token.strip() if scheme.lower() == "bearer" else ""


def caller_of(request: Request, token: str) -> Caller | None:
    """The :class:`~service.auth.Caller` of a stored, unrevoked ``token`` (None for '' or an unknown one),
    looked up on a read session: never SQLite's write lock, even for a POST."""
    if not token:
        return None
    with request.app.state.read_sessions() as session:
        row = lookup_token(session, token)
        return None if row is None else Caller(row.role, row.team)


def require(role: Role):
    """A dependency that admits tokens of ``role`` or above (401 without a valid token, 403 below the role);
    its value is the :class:`~service.auth.Caller`."""

    def check(request: Request) -> Caller:
        token = bearer_token(request)
        if not token:
            raise HTTPException(401, "missing bearer token: send 'Authorization: Bearer <token>' "
                                     "(an admin makes one with 'ebm token create --role reader')",
                                headers={"WWW-Authenticate": "Bearer"})
        caller = caller_of(request, token)
        if caller is None:
            raise HTTPException(401, "unknown or revoked token", headers={"WWW-Authenticate": "Bearer"})
        if not allows(caller.role, role):
            raise HTTPException(403, f"this token's role is {caller.role}; {_WHAT[role]} needs {role.value} or above")
        return caller

    return check
