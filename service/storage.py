"""Uploaded bytes, kept unchanged and content-addressed (SHA-256), stored before anything else looks at them."""
from __future__ import annotations

import hashlib

from sqlalchemy.dialects.postgresql import insert as postgresql_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session

from .models import Blob, utcnow

__all__ = ["sha256_hex", "store_blob", "load_blob"]


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def store_blob(session: Session, data: bytes, filename: str = "", digest: str | None = None) -> str:
    """Insert the bytes unless the same bytes are already stored (idempotent under concurrency); commits.

    Returns the SHA-256 hex digest, the blob's key (``digest``: that of ``data``, computed already).
    """
    digest = sha256_hex(data) if digest is None else digest
    values = dict(sha256=digest, size=len(data), content=data, filename=filename[:255], received_at=utcnow())
    dialect = session.get_bind().dialect.name
    if dialect in ("sqlite", "postgresql"):
        insert = sqlite_insert if dialect == "sqlite" else postgresql_insert
        session.execute(insert(Blob).values(**values).on_conflict_do_nothing(index_elements=["sha256"]))
    elif session.get(Blob, digest) is None:
        session.add(Blob(**values))
    session.commit()
    return digest


def load_blob(session: Session, digest: str) -> bytes:
    blob = session.get(Blob, digest)
    if blob is None:
        raise KeyError(digest)
    return blob.content
