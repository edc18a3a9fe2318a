"""Bearer tokens: made once, shown once, stored as their SHA-256; a role per token (reader < uploader < admin)
and optionally a team.

Teams: a campaign may belong to a team.  Such a campaign, and everything in it (maneuvers, their results,
jobs, models), is seen only by tokens of that team and by admin tokens of no team (the site's
administrators); to any other token it does not exist (404, as for an id that was never made).  A campaign
of no team is seen by every token; a token of no team sees only those (or everything, if admin)."""
from __future__ import annotations

import hashlib
import re
import secrets
from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from .models import Role, Token, utcnow

__all__ = ["create_token", "lookup_token", "ROLE_RANK", "allows", "Caller", "TEAM_PATTERN", "check_team"]

ROLE_RANK = {Role.reader: 0, Role.uploader: 1, Role.admin: 2}
PREFIX = "ebm_"
#: a team's name: letters, digits, '_', '-', '.', 1-64 characters, starting with a letter or digit
TEAM_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"


def check_team(team: str | None) -> str | None:
    """``team`` if it is a valid team name (or None); ValueError naming it otherwise."""
    if team is not None and not re.fullmatch(TEAM_PATTERN, team):
        raise ValueError(f"team {team!r}: use 1-64 letters, digits, '_', '-' or '.', starting with a letter or digit")
    return team


@dataclass(frozen=True)
class Caller:
    """Who made a request: the token's role and team (module docstring)."""

    role: str
    team: str | None = None

    @property
    def sees_everything(self) -> bool:
        """An admin token of no team: the site's administrator."""
        return self.team is None and self.role == Role.admin.value

    def sees(self, campaign_team: str | None) -> bool:
        """Whether this token may see a campaign of ``campaign_team``."""
        return campaign_team is None or self.sees_everything or self.team == campaign_team


def _hash(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_token(session: Session, role: Role, label: str = "", team: str | None = None) -> str:
    """A new random token of ``role`` (and ``team``); only its hash is stored, so the returned string is the
    only copy; commits."""
    check_team(team)
    token = PREFIX + secrets.token_urlsafe(32)
    session.add(Token(token_sha256=_hash(token), role=role.value, label=label[:200], created_at=utcnow(), team=team))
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
