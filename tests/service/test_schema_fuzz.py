"""schemathesis against the service's OpenAPI schema (issue 10): every route of the API with 25 generated
requests (derandomized: the same ones every run), authorised as an admin; no answer is a 5xx, and every
answer's status, content type and body are those the schema documents.

It found path ids beyond 64 bits answered with a 500 (the database's integer overflow; now a 422), a
raw-body route without its request body in the schema, and error answers the schema did not document."""
from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.checks import CHECKS, not_a_server_error  # noqa: E402
from schemathesis.specs.openapi.checks import (  # noqa: E402
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

#: what the issue asks: no 5xx, and every answer as the schema documents it (status, content type, body).
#: Not asked, and left out: that every schema-valid body be accepted (an Aircraft file or a log is far
#: narrower than the JSON object or file the schema can say it is) and the negative-data checks.
CHECKED = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]
NOT_CHECKED = [c for c in CHECKS.get_all() if c not in CHECKED]

from service.app import create_app  # noqa: E402
from service.auth import create_token  # noqa: E402
from service.db import make_engine, make_sessionmaker, migrate  # noqa: E402
from service.models import Role  # noqa: E402
from service.settings import Settings  # noqa: E402


def _app():
    """The app on a SQLite file of its own, and an admin token (built at import: schemathesis reads the
    schema when the tests are collected)."""
    root = tempfile.mkdtemp(prefix="ebm-fuzz-")
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    s = Settings(data_dir=Path(root) / "data", max_upload_bytes=1024 * 1024)
    engine = make_engine(s)
    migrate(engine)
    with make_sessionmaker(engine)() as session:
        token = create_token(session, Role.admin, "fuzz")
    return create_app(s, embedded_worker=False), token


APP, TOKEN = _app()
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@schema.parametrize()
@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
def test_no_5xx_and_every_answer_matches_the_schema(case):
    case.call_and_validate(headers={"Authorization": f"Bearer {TOKEN}"}, checks=CHECKED, excluded_checks=NOT_CHECKED)
