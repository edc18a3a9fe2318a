"""Bearer tokens: made once, shown once, stored as their SHA-256; a role per token (reader < uploader < admin)."""
from __future__ import annotations

import hashlib
import secrets

from sqlalchemy import select
from sqlalchemy.orm import Session

from .models import Role, Token, utcnow

__all__ = ["create_token", "lookup_token", "ROLE_RANK", "allows"]

ROLE_RANK = {Role.reader: 0, Role.uploader: 1, Role.admin: 2}
PREFIX = "ebm_"


def _hash(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_token(session: Session, role: Role, label: str = "") -> str:
    """A new random token of ``role``; only its hash is stored, so the returned string is the only copy; commits."""
    token = PREFIX + secrets.token_urlsafe(32)
    session.add(Token(token_sha256=_hash(token), role=role.value, label=label[:200], created_at=utcnow()))
    session.commit()
    return token


def lookup_token(session: Session, token: str) -> Token | None:
    """The stored, unrevoked token, or None.

    The database finds the row by the token's SHA-256 (an index lookup, whose timing can tell at most how
    much of a hash matches, never of the token); the digests are then compared again in constant time."""
    digest = _hash(token)
    row = session.execute(select(Token).where(Token.token_sha256 == digest)).scalar_one_or_none()
    if row is None or not secrets.compare_digest(row.token_sha256, digest) or row.revoked_at is not None:
        return None
    return row


def allows(role: str, needed: Role) -> bool:
    return ROLE_RANK[Role(role)] >= ROLE_RANK[needed]
