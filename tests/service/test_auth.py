"""Bearer-token auth on every route of the API.

The routes are enumerated from the app's OpenAPI schema, so a route added later is covered
without touching this file; a cross-check against the routers themselves catches a route
hidden from the schema (``include_in_schema=False``).
"""
from __future__ import annotations

import hashlib
import importlib
import pkgutil
import re

import pytest
from sqlalchemy import inspect, text

import service.routes
from service.app import API_PREFIX
from service.auth import create_token
from service.models import Role

from .conftest import auth

PUBLIC = {("GET", f"{API_PREFIX}/health")}
HTTP_METHODS = {"get", "put", "post", "delete", "patch", "head", "options", "trace"}


def _operations(client) -> list[tuple[str, str]]:
    """(METHOD, path template) of every operation in the OpenAPI schema under the API prefix."""
    paths = client.get("/openapi.json").json()["paths"]
    ops = [(m.upper(), p) for p, item in paths.items() for m in item if m in HTTP_METHODS]
    return sorted(op for op in ops if op[1].startswith(API_PREFIX + "/"))


def _url(template: str) -> str:
    return re.sub(r"\{[^}/]+\}", "1", template)


def _protected(client) -> list[tuple[str, str]]:
    return [op for op in _operations(client) if op not in PUBLIC]


def _assert_401(r, what: str) -> None:
    assert r.status_code == 401, f"{what}: {r.status_code} {r.text}"
    body = r.json()
    assert set(body) == {"message", "status"}, f"{what}: {body}"
    assert body["status"] == 401 and isinstance(body["message"], str) and body["message"], f"{what}: {body}"
    assert r.headers.get("www-authenticate") == "Bearer", f"{what}: {dict(r.headers)}"


def test_schema_lists_the_routes(client):
    ops = _operations(client)
    # a sanity floor, so an empty or broken schema cannot make every loop below vacuous
    assert ("POST", f"{API_PREFIX}/aircraft") in ops
    assert ("GET", f"{API_PREFIX}/jobs/{{job_id}}") in ops
    assert ("GET", f"{API_PREFIX}/health") in ops
    assert len(ops) >= 14
    # everything the schema lists lives under the API prefix (nothing outside it escapes these tests)
    paths = client.get("/openapi.json").json()["paths"]
    assert all(p.startswith(API_PREFIX + "/") for p in paths), sorted(paths)


def test_no_route_hidden_from_the_schema(client):
    """Every route declared on a router in service.routes appears in the schema the tests enumerate."""
    declared = set()
    for info in pkgutil.iter_modules(service.routes.__path__):
        router = getattr(importlib.import_module(f"service.routes.{info.name}"), "router", None)
        if router is None:
            continue
        for route in router.routes:
            for method in getattr(route, "methods", None) or ():
                if method != "HEAD":
                    declared.add((method, API_PREFIX + route.path))
    assert declared, "no routers found in service.routes"
    assert declared <= set(_operations(client)), declared - set(_operations(client))


def test_health_needs_no_token_and_shows_the_queue_only_to_a_site_admin(client, sessions):
    """Without a token, or with one of a team or below admin: only the liveness (the queue's counts would
    tell of other teams' work); a teamless admin token also gets the counts."""
    r = client.get(f"{API_PREFIX}/health")
    assert r.status_code == 200 and r.json() == {"status": "ok"}, r.text
    with sessions() as s:
        tokens = {(role, team): create_token(s, role, team=team) for role in Role for team in (None, "red")}
    for (role, team), tok in tokens.items():
        got = client.get(f"{API_PREFIX}/health", headers={"Authorization": f"Bearer {tok}"}).json()
        if role == Role.admin and team is None:
            assert set(got) == {"status", "schema_revision", "embedded_worker", "jobs"}, got
        else:
            assert got == {"status": "ok"}, (role, team, got)


@pytest.mark.parametrize("header", [
    None,                                   # no Authorization header
    "Bearer ebm_not-a-token",               # well formed, unknown
    "Bearer ",                              # empty token
    "Basic dXNlcjpwYXNz",                   # another scheme
], ids=["missing", "unknown", "empty", "basic"])
def test_every_route_rejects_a_missing_or_wrong_token(client, tokens, header):
    headers = {} if header is None else {"Authorization": header}
    ops = _protected(client)
    assert ops
    for method, template in ops:
        r = client.request(method, _url(template), headers=headers)
        _assert_401(r, f"{method} {template} with {header!r}")


def test_revoked_token_is_401(client, tokens, sessions):
    with sessions() as s:
        s.execute(text("UPDATE tokens SET revoked_at = CURRENT_TIMESTAMP WHERE token_sha256 = :h"),
                  {"h": hashlib.sha256(tokens["admin"].encode()).hexdigest()})
        s.commit()
    for method, template in _protected(client):
        _assert_401(client.request(method, _url(template), headers=auth(tokens["admin"])),
                    f"{method} {template} with a revoked token")


def test_reader_may_get_but_not_post(client, tokens):
    ops = _protected(client)
    assert {m for m, _ in ops} <= {"GET", "POST"}, "a new method: decide which role it needs and test it here"
    for method, template in ops:
        r = client.request(method, _url(template), headers=auth(tokens["reader"]))
        what = f"reader {method} {template}: {r.status_code} {r.text}"
        if method == "GET":
            assert r.status_code not in (401, 403), what
            assert r.status_code in (200, 404, 409), what
        else:
            assert r.status_code == 403, what
            body = r.json()
            assert body["status"] == 403 and isinstance(body["message"], str) and body["message"], what
            assert "reader" in body["message"], what


def test_uploader_may_post_except_aircraft(client, tokens):
    aircraft = ("POST", f"{API_PREFIX}/aircraft")
    for method, template in _protected(client):
        r = client.request(method, _url(template), headers=auth(tokens["uploader"]))
        what = f"uploader {method} {template}: {r.status_code} {r.text}"
        if (method, template) == aircraft:
            assert r.status_code == 403, what
            body = r.json()
            assert body["status"] == 403 and "admin" in body["message"], what
        else:
            assert r.status_code not in (401, 403), what
            assert r.status_code < 500, what


def test_admin_may_do_everything(client, tokens):
    for method, template in _protected(client):
        r = client.request(method, _url(template), headers=auth(tokens["admin"]))
        what = f"admin {method} {template}: {r.status_code} {r.text}"
        assert r.status_code not in (401, 403), what
        assert r.status_code < 500, what


def test_token_table_holds_only_hashes(sessions, tokens):
    engine = sessions.kw["bind"]
    cols = [c["name"] for c in inspect(engine).get_columns("tokens")]
    assert "token_sha256" in cols
    with sessions() as s:
        rows = s.execute(text("SELECT * FROM tokens")).mappings().all()
        stored = set(s.execute(text("SELECT token_sha256 FROM tokens")).scalars())
    assert len(rows) == len(tokens)
    assert stored == {hashlib.sha256(t.encode("utf-8")).hexdigest() for t in tokens.values()}
    for token in tokens.values():
        secret = token.removeprefix("ebm_")
        for row in rows:
            for col, value in row.items():
                assert token not in str(value) and secret not in str(value), f"tokens.{col} holds the token text"
    # nor anywhere else in the database
    with sessions() as s:
        for table in inspect(engine).get_table_names():
            for row in s.execute(text(f'SELECT * FROM "{table}"')).all():
                for value in row:
                    v = value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)
                    assert not any(t.removeprefix("ebm_") in v for t in tokens.values()), table


def test_tokens_are_compared_in_constant_time(sessions, tokens, monkeypatch):
    """The stored digest is checked again with secrets.compare_digest after the index lookup."""
    from service import auth as auth_module

    calls = []
    real = auth_module.secrets.compare_digest
    monkeypatch.setattr(auth_module.secrets, "compare_digest", lambda a, b: calls.append((a, b)) or real(a, b))
    with sessions() as s:
        assert auth_module.lookup_token(s, tokens["reader"]) is not None
        assert auth_module.lookup_token(s, tokens["reader"] + "x") is None
    assert calls == [(hashlib.sha256(tokens["reader"].encode()).hexdigest(),) * 2]


@pytest.mark.parametrize("name", ["../../escape.csv", "/tmp/ebm-absolute.csv", "..\\\\windows.csv", "a/b/c.csv",
                                  "nul\x00byte.csv"])
def test_an_uploads_file_name_never_becomes_a_path(client, tokens, settings, name, tmp_path):
    """The bytes go into the database under their hash; the name is only a label, and nothing is written
    on the file system where the name points (or anywhere under the data folder but the database)."""
    from pathlib import Path

    from tests.service.test_bad_inputs import BAD

    admin = {"Authorization": f"Bearer {tokens['admin']}"}
    ac = client.post("/api/v1/aircraft", content=(BAD / "aircraft-good.json").read_bytes(), headers=admin).json()["id"]
    cid = client.post("/api/v1/campaigns", json={"name": "names", "aircraft_id": ac}, headers=admin).json()["id"]
    before = {p for p in Path(settings.data_dir).rglob("*")}
    data = b"\n".join(line for line in (BAD / "good.csv").read_bytes().split(b"\n")
                      if not line.startswith(b"# maneuver:"))  # the maneuver then takes its name from the file's
    r = client.post(f"/api/v1/campaigns/{cid}/maneuvers", files={"file": (name, data)}, headers=admin)
    assert r.status_code in (202, 422), r.text
    after = {p for p in Path(settings.data_dir).rglob("*")}
    assert {p.name for p in after - before} <= {"ebm.sqlite3-wal", "ebm.sqlite3-shm", "ebm.sqlite3-journal"}
    assert not Path("/tmp/ebm-absolute.csv").exists() and not (Path(settings.data_dir).parent / "escape.csv").exists()
    if r.status_code == 202:
        m = client.get(f"/api/v1/campaigns/{cid}", headers=admin).json()["maneuvers"][0]
        assert "/" not in m["name"] and "\\" not in m["name"] and ".." not in m["name"], m
