"""The dashboard pages through the app (no browser): login with a token kept in a cookie, the same roles as the
API, upload from the page, a model's grid, a subspace's fits and figure, downloads and HTML errors."""
from __future__ import annotations

import json
import re

import pytest

from ebm.aircraft import aircraft_to_dict
from ebm.flighttest import simulate_campaign
from ebm.io import format_maneuver_log, parse_maneuver_log
from service.pages import COOKIE

from .conftest import auth

API = "/api/v1"


@pytest.fixture(scope="module")
def campaign():
    return simulate_campaign(n_maneuvers=2, seed=4)


def _login(client, token):
    client.cookies.clear()
    r = client.post("/login", data={"token": token, "next": "/"}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/"
    cookie = r.headers["set-cookie"]
    assert f"{COOKIE}=" in cookie and "HttpOnly" in cookie and "SameSite=strict" in cookie
    return r


def _campaign_id(client, tokens, campaign):
    admin = auth(tokens["admin"])
    ac = client.post(f"{API}/aircraft", content=json.dumps(aircraft_to_dict(campaign.aircraft)), headers=admin).json()
    return client.post(f"{API}/campaigns", json={"name": "pages", "aircraft_id": ac["id"]}, headers=admin).json()["id"]


def test_every_page_sends_a_stranger_to_the_login_and_back(client, tokens, campaign):
    cid = _campaign_id(client, tokens, campaign)
    for path in ("/", f"/campaigns/{cid}", "/models/1", "/models/1/subspaces/A1", "/models/1/files/model.json"):
        r = client.get(path, follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"] == f"/login?next={path}", path
    client.cookies.set(COOKIE, "ebm_not-a-token")
    assert client.get("/", follow_redirects=False).status_code == 303
    r = client.post("/login", data={"token": "ebm_wrong", "next": "/"})
    assert r.status_code == 401 and "unknown or revoked token" in r.text
    # after login the page asked for; a foreign 'next' is not followed
    r = client.post("/login", data={"token": tokens["reader"], "next": "//evil.example/"}, follow_redirects=False)
    assert r.headers["location"] == "/"
    client.cookies.clear()
    r = client.post("/login", data={"token": tokens["reader"], "next": f"/campaigns/{cid}"})
    assert r.status_code == 200 and "Campaign pages" in r.text


def test_a_reader_sees_but_cannot_upload(client, tokens, campaign):
    cid = _campaign_id(client, tokens, campaign)
    _login(client, tokens["reader"])
    page = client.get(f"/campaigns/{cid}")
    assert page.status_code == 200 and 'id="upload"' not in page.text
    r = client.post(f"/campaigns/{cid}/upload", files={"file": ("x.csv", b"t\n0\n")})
    assert r.status_code == 403 and "text/html" in r.headers["content-type"] and "uploader" in r.text


def test_upload_model_grid_subspace_figure_and_downloads(client, tokens, worker, campaign):
    cid = _campaign_id(client, tokens, campaign)
    _login(client, tokens["uploader"])
    logs = [format_maneuver_log(m.log).encode() for m in campaign.maneuvers]
    r = client.post(f"/campaigns/{cid}/upload", files={"file": ("first.csv", logs[0])}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].startswith(f"/campaigns/{cid}?uploaded=")
    page = client.get(r.headers["location"])
    assert "queued" in page.text and 'http-equiv="refresh"' in page.text  # it refreshes while the job waits
    # a bad log: the page says why, with the status the API would give
    bad = client.post(f"/campaigns/{cid}/upload", files={"file": ("bad.csv", b"t,ax\n0,1\n0.1,2\n")})
    assert bad.status_code == 422 and "missing required channel" in bad.text
    client.post(f"/campaigns/{cid}/upload", files={"file": ("second.csv", logs[1])})
    assert worker.drain() == 2
    page = client.get(f"/campaigns/{cid}")
    assert page.text.count('">succeeded') == 2 and 'http-equiv="refresh"' not in page.text
    name = campaign.maneuvers[1].log.name
    r = client.post(f"/campaigns/{cid}/model", data={"holdout": [name]}, follow_redirects=False)
    assert r.status_code == 303
    model_path = r.headers["location"]
    assert "not ready" in client.get(model_path).text
    assert worker.drain() == 1
    page = client.get(model_path).text
    mid = int(model_path.rsplit("/", 1)[1])
    cells = re.findall(rf'href="/models/{mid}/subspaces/([A-Z][0-9]+)"', page)
    assert cells and "Not diagnosed" in page
    sub = client.get(f"/models/{mid}/subspaces/{cells[0]}")
    assert sub.status_code == 200 and 'id="fit-Cm"' in sub.text and "partial F" in sub.text
    fig = client.get(f"/models/{mid}/subspaces/{cells[0]}/figure.png")
    assert fig.status_code == 200 and fig.headers["content-type"] == "image/png" and fig.content[:4] == b"\x89PNG"
    assert client.get(f"/models/{mid}/subspaces/Z99").status_code == 404
    model_json = client.get(f"/models/{mid}/files/model.json")
    assert model_json.json() == client.get(f"{API}/models/{mid}/model.json", headers=auth(tokens["reader"])).json()
    coefficients = client.get(f"/models/{mid}/files/coefficients.csv").text
    api = client.get(f"{API}/models/{mid}/coefficients", headers=auth(tokens["reader"])).json()["fits"]
    rows = [line for line in coefficients.splitlines() if not line.startswith("#")][1:]
    assert len(rows) == sum(1 + len(f["terms"]) for f in api)
    assert f"{api[0]['subspace']},{api[0]['alpha_deg'][0]!r}" in coefficients
    report = client.get(f"/models/{mid}/files/report.html")
    assert report.status_code == 200 and 'id="subspaces"' in report.text and "data:image/png;base64," in report.text
    # the noise section lists each modeled maneuver's sigmas as the command line's report does
    for m in campaign.maneuvers[:2]:
        assert f"<summary><b>{m.log.name}</b>" in report.text
    assert client.get(f"/models/{mid}/files/secrets.txt").status_code == 404
    # the same bytes the page sent are what ebm reads
    assert parse_maneuver_log(logs[0]).name == campaign.maneuvers[0].log.name
