"""Teams (issue 10, access): a campaign of a team, and everything in it, is seen only by that team's tokens
and by admin tokens of no team; to every other token it is a 404 exactly like an id that was never made."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from sqlalchemy import text

from ebm.aircraft import aircraft_to_dict
from ebm.flighttest import simulate_campaign
from ebm.io import format_maneuver_log
from service.auth import create_token
from service.models import Role

from .conftest import auth

API = "/api/v1"


@pytest.fixture(scope="module")
def log():
    m = simulate_campaign(n_maneuvers=1, seed=2, maneuver_seconds=5.0).maneuvers[0].log
    return m, format_maneuver_log(m).encode()


@pytest.fixture
def team_tokens(sessions):
    """Tokens by (team, role): teams 'red' and 'blue', and None (no team)."""
    out = {}
    with sessions() as s:
        for team in ("red", "blue", None):
            for role in Role:
                out[(team, role.value)] = create_token(s, role, f"{team} {role.value}", team=team)
    return out


def _aircraft(client, tok, log):
    from ebm.builtin_aircraft import builtin_aircraft

    r = client.post(f"{API}/aircraft", content=json.dumps(aircraft_to_dict(builtin_aircraft())),
                    headers=auth(tok[(None, "admin")]))
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _red_campaign(client, tok, log):
    """A campaign made by red's uploader (so of team red), with one maneuver and a model queued."""
    aid = _aircraft(client, tok, log)
    r = client.post(f"{API}/campaigns", json={"name": "red flight 1", "aircraft_id": aid}, headers=auth(tok[("red", "uploader")]))
    assert r.status_code == 201 and r.json()["team"] == "red", r.text
    cid = r.json()["id"]
    r = client.post(f"{API}/campaigns/{cid}/maneuvers", files={"file": ("m.csv", log[1])}, headers=auth(tok[("red", "uploader")]))
    assert r.status_code == 202, r.text
    up = r.json()
    r = client.post(f"{API}/campaigns/{cid}/models", json={}, headers=auth(tok[("red", "uploader")]))
    assert r.status_code == 202, r.text
    return aid, cid, up["maneuver_id"], up["job_id"], r.json()["model_id"], r.json()["job_id"]


def test_another_teams_token_gets_the_404_of_an_id_never_made_on_every_route(client, team_tokens, log):
    tok = team_tokens
    aid, cid, mid, job, model, model_job = _red_campaign(client, tok, log)
    big = 2**31 - 1  # the largest id a path takes (service.routes._common.MAX_ROW_ID)
    gets = {f"/campaigns/{cid}": f"/campaigns/{big}", f"/jobs/{job}": f"/jobs/{big}",
            f"/jobs/{model_job}": f"/jobs/{big}",
            f"/maneuvers/{mid}/smoothed": f"/maneuvers/{big}/smoothed",
            f"/maneuvers/{mid}/innovations": f"/maneuvers/{big}/innovations",
            **{f"/models/{model}/{p}": f"/models/{big}/{p}"
               for p in ("coefficients", "subspaces", "validation", "model.json")}}
    outsiders = [tok[("blue", r)] for r in ("reader", "uploader", "admin")] + [tok[(None, "reader")], tok[(None, "uploader")]]
    insiders = [tok[("red", r)] for r in ("reader", "uploader", "admin")] + [tok[(None, "admin")]]
    for path, never in gets.items():
        for t in outsiders:
            r = client.get(API + path, headers=auth(t))
            ref = client.get(API + never, headers=auth(t))
            assert r.status_code == 404 and ref.status_code == 404, (path, r.text)
            assert r.json()["message"] == ref.json()["message"].replace(str(big), path.split("/")[2]), (r.json(), ref.json())
        for t in insiders:
            r = client.get(API + path, headers=auth(t))
            assert r.status_code in (200, 409), (path, r.status_code, r.text)  # 409: results not made yet (no worker)
    # writes: an outsider can neither upload into it nor start a model of it
    for t in (tok[("blue", "uploader")], tok[(None, "uploader")]):
        r = client.post(f"{API}/campaigns/{cid}/maneuvers", files={"file": ("x.csv", log[1] + b"\n")}, headers=auth(t))
        assert r.status_code == 404 and r.json()["message"] == f"no campaign with id {cid}", r.text
        r = client.post(f"{API}/campaigns/{cid}/models", json={}, headers=auth(t))
        assert r.status_code == 404 and r.json()["message"] == f"no campaign with id {cid}", r.text
    assert client.get(f"{API}/campaigns/{cid}", headers=auth(tok[("red", "reader")])).json()["team"] == "red"


def test_an_outsiders_upload_keeps_nothing(client, team_tokens, log, sessions):
    """The 404 comes before the bytes are kept: not even they are stored."""
    tok = team_tokens
    _, cid, *_ = _red_campaign(client, tok, log)
    with sessions() as s:
        before = s.execute(text("SELECT count(*) FROM blobs")).scalar_one()
    r = client.post(f"{API}/campaigns/{cid}/maneuvers", files={"file": ("y.csv", log[1] + b"\n\n")},
                    headers=auth(tok[("blue", "uploader")]))
    assert r.status_code == 404
    with sessions() as s:
        assert s.execute(text("SELECT count(*) FROM blobs")).scalar_one() == before


def test_who_may_make_a_campaign_of_which_team(client, team_tokens, log):
    tok = team_tokens
    aid = _aircraft(client, tok, log)

    def make(token, name, **team):
        return client.post(f"{API}/campaigns", json={"name": name, "aircraft_id": aid, **team}, headers=auth(token))

    assert make(tok[("red", "uploader")], "a").json()["team"] == "red"  # the token's team by default
    assert make(tok[("red", "uploader")], "b", team="red").status_code == 201
    r = make(tok[("red", "uploader")], "c", team="blue")
    assert r.status_code == 403 and "team 'red'" in r.json()["message"]
    assert make(tok[("red", "admin")], "d", team=None).status_code == 403  # not even its admin can open it to all
    r = make(tok[(None, "uploader")], "e", team="blue")
    assert r.status_code == 403 and "admin" in r.json()["message"]
    assert make(tok[(None, "uploader")], "f").json()["team"] is None
    assert make(tok[(None, "admin")], "g", team="blue").json()["team"] == "blue"
    r = make(tok[(None, "admin")], "h", team="../blue")
    assert r.status_code == 422 and "team" in r.json()["message"]
    # the teamless campaign is seen by every token; blue's only by blue and the teamless admin
    cid_f = make(tok[(None, "admin")], "f2").json()["id"]
    cid_g = make(tok[(None, "admin")], "g2", team="blue").json()["id"]
    for t in (tok[("red", "reader")], tok[("blue", "reader")], tok[(None, "reader")]):
        assert client.get(f"{API}/campaigns/{cid_f}", headers=auth(t)).status_code == 200
    assert client.get(f"{API}/campaigns/{cid_g}", headers=auth(tok[("blue", "reader")])).status_code == 200
    assert client.get(f"{API}/campaigns/{cid_g}", headers=auth(tok[("red", "admin")])).status_code == 404


def test_a_name_taken_in_another_team_is_free_in_mine(client, team_tokens, log):
    """Names are unique within a team (and among campaigns of no team): another team's names cannot be probed."""
    tok = team_tokens
    aid, *_ = _red_campaign(client, tok, log)

    def make(token, name, **team):
        return client.post(f"{API}/campaigns", json={"name": name, "aircraft_id": aid, **team}, headers=auth(token))

    r = make(tok[("blue", "uploader")], "red flight 1")
    assert r.status_code == 201 and r.json()["team"] == "blue", r.text
    r = make(tok[(None, "uploader")], "red flight 1")
    assert r.status_code == 201 and r.json()["team"] is None, r.text
    for token, where in ((tok[("red", "uploader")], "in team 'red'"), (tok[("blue", "admin")], "in team 'blue'"),
                         (tok[(None, "admin")], "among the campaigns of no team")):
        r = make(token, "red flight 1")
        assert r.status_code == 409 and where in r.json()["message"], r.text


def test_the_pages_list_and_open_only_what_the_team_sees(client, team_tokens, log):
    tok = team_tokens
    _, cid, _, _, model, _ = _red_campaign(client, tok, log)

    def page(token, path):
        client.cookies.clear()
        client.cookies.set("ebm_token", token)
        r = client.get(path, follow_redirects=False)
        client.cookies.clear()
        return r

    assert "red flight 1" in page(tok[("red", "reader")], "/").text
    assert "red flight 1" in page(tok[(None, "admin")], "/").text
    assert "red flight 1" not in page(tok[("blue", "reader")], "/").text
    assert "red flight 1" not in page(tok[(None, "reader")], "/").text
    for path in (f"/campaigns/{cid}", f"/models/{model}", f"/models/{model}/files/model.json"):
        assert page(tok[("blue", "admin")], path).status_code == 404, path
        assert page(tok[("red", "reader")], path).status_code in (200, 409), path


def test_token_create_takes_a_team_and_refuses_a_bad_one(tmp_path):
    env_cmd = [sys.executable, "-m", "ebm.cli", "token", "create", "--role", "reader"]
    import os

    env = {**os.environ, "EBM_DATA_DIR": str(tmp_path / "data")}
    env.pop("EBM_DATABASE_URL", None)
    ok = subprocess.run(env_cmd + ["--team", "flight-test.2"], env=env, capture_output=True, text=True)
    assert ok.returncode == 0 and ok.stdout.startswith("ebm_"), ok.stderr
    bad = subprocess.run(env_cmd + ["--team", "a team"], env=env, capture_output=True, text=True)
    assert bad.returncode == 2 and "--team" in bad.stderr and "Traceback" not in bad.stderr
    import sqlite3

    with sqlite3.connect(tmp_path / "data" / "ebm.sqlite3") as db:
        assert db.execute("SELECT role, team FROM tokens").fetchall() == [("reader", "flight-test.2")]
