"""Upload -> estimate -> model -> query through the API, against `ebm run` on the same bytes (issue 5)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from sqlalchemy import func, select

from ebm.aircraft import aircraft_to_dict
from ebm.coefficients import coefficient_history
from ebm.flighttest import simulate_campaign
from ebm.io import (
    coefficients_table,
    format_maneuver_log,
    format_smoothed,
    jsonable,
    parse_maneuver_log,
    validation_table,
)
from ebm.model import AeroModel
from ebm.pipeline import run
from service.models import Blob, Job, JobEvent, ManeuverRow
from service.queue import claim

from .conftest import auth

API = "/api/v1"


@pytest.fixture(scope="module")
def campaign():
    return simulate_campaign(n_maneuvers=3, seed=1)


@pytest.fixture(scope="module")
def logs(campaign):
    return [(m.log.name + ".csv", format_maneuver_log(m.log).encode()) for m in campaign.maneuvers]


def _setup(client, tokens, campaign):
    admin = auth(tokens["admin"])
    r = client.post(f"{API}/aircraft", content=json.dumps(aircraft_to_dict(campaign.aircraft)), headers=admin)
    assert r.status_code == 201, r.text
    r = client.post(f"{API}/campaigns", json={"name": "flight 12", "aircraft_id": r.json()["id"]}, headers=admin)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _upload(client, token, cid, filename, data, **form):
    return client.post(f"{API}/campaigns/{cid}/maneuvers", files={"file": (filename, data)}, data=form,
                       headers=auth(token))


def test_upload_estimate_model_query_equals_ebm_run(client, tokens, worker, campaign, logs):
    """Coefficient tables, validation, model.json and smoothed tables through the API equal ebm's own run."""
    cid = _setup(client, tokens, campaign)
    up = tokens["uploader"]
    for name, data in logs:
        r = _upload(client, up, cid, name, data)
        assert r.status_code == 202, r.text
        assert set(r.json()) >= {"maneuver_id", "job_id"}
    holdout = [campaign.maneuvers[-1].log.name]
    r = client.post(f"{API}/campaigns/{cid}/models", json={"holdout": holdout}, headers=auth(up))
    assert r.status_code == 202, r.text
    model_id, job_id = r.json()["model_id"], r.json()["job_id"]
    r = client.get(f"{API}/models/{model_id}/coefficients", headers=auth(tokens["reader"]))
    assert r.status_code == 409 and "not ready" in r.json()["message"]

    assert worker.drain() == len(logs) + 1
    job = client.get(f"{API}/jobs/{job_id}", headers=auth(tokens["reader"])).json()
    assert job["state"] == "succeeded" and job["progress"] == 1.0 and job["attempts"] == 1, job

    # the same bytes through ebm directly
    aircraft = campaign.aircraft
    maneuvers = [parse_maneuver_log(d, source=n, controls=aircraft.controls) for n, d in logs]
    result = run(maneuvers, aircraft, holdout)
    expected = jsonable(coefficients_table(result))
    reader = auth(tokens["reader"])
    got = client.get(f"{API}/models/{model_id}/coefficients", headers=reader).json()["fits"]
    want = [(s["id"], c, f) for s in expected["subspaces"] for c, f in s["coefficients"].items()]
    assert len(got) == len(want) > 0
    by_key = {(g["subspace"], g["coefficient"]): g for g in got}
    for sid, coef, f in want:
        g = by_key[(sid, coef)]
        for k, v in f.items():
            assert g[k] == v, (sid, coef, k)
    one = client.get(f"{API}/models/{model_id}/coefficients?coefficient=Cm&subspace=A2", headers=reader).json()["fits"]
    assert [(f["subspace"], f["coefficient"]) for f in one] == [("A2", "Cm")]
    assert client.get(f"{API}/models/{model_id}/validation", headers=reader).json() == jsonable(validation_table(result))
    counts = client.get(f"{API}/models/{model_id}/subspaces", headers=reader).json()
    assert counts["counts"] == jsonable(result.counts.as_dict())["counts"] and "Table 1" in counts["table"]
    model = AeroModel.from_dict(client.get(f"{API}/models/{model_id}/model.json", headers=reader).json())
    pt = {"alpha": 0.08, "beta": 0.01, "p_hat": 0.0, "q_hat": 0.0, "r_hat": 0.0, "de": 0.0, "da": 0.0, "dr": 0.0}
    assert model.evaluate(pt)["Cm"][0] == result.model.evaluate(pt)["Cm"][0]

    # smoothed tables: the CSV is what `ebm estimate` writes; JSON carries the same numbers
    camp = client.get(f"{API}/campaigns/{cid}", headers=reader).json()
    assert [m["state"] for m in camp["maneuvers"]] == ["succeeded"] * len(logs)
    mid = camp["maneuvers"][0]["id"]
    sh = result.smoothed[0]
    csv_text = client.get(f"{API}/maneuvers/{mid}/smoothed?format=csv", headers=reader)
    assert csv_text.headers["content-type"].startswith("text/csv")
    assert csv_text.text == format_smoothed(sh, coefficient_history(sh, aircraft))
    js = client.get(f"{API}/maneuvers/{mid}/smoothed", headers=reader).json()
    assert js["units"]["alpha"] == "rad" and np.allclose(js["columns"]["q"], sh.state("q"), rtol=0, atol=0)
    inn = client.get(f"{API}/maneuvers/{mid}/innovations", headers=reader).json()
    assert len(inn["columns"]["t"]) == sh.t.size


def test_bad_log_is_422_with_only_its_bytes_kept_and_a_repeat_is_200(client, tokens, sessions, campaign, logs):
    cid = _setup(client, tokens, campaign)
    up = tokens["uploader"]
    bad = b"t [s],q [deg/s]\n0.0,1.0\n0.05,oops\n"
    r = _upload(client, up, cid, "bad.csv", bad)
    assert r.status_code == 422 and "bad.csv" in r.json()["message"] and r.json()["status"] == 422
    with sessions() as s:
        assert s.execute(select(Blob.content).where(Blob.filename == "bad.csv")).scalar_one() == bad
        assert s.execute(select(func.count()).select_from(ManeuverRow)).scalar_one() == 0
        assert s.execute(select(func.count()).select_from(Job)).scalar_one() == 0
    name, data = logs[0]
    first = _upload(client, up, cid, name, data)
    again = _upload(client, up, cid, "renamed.csv", data)
    assert first.status_code == 202 and again.status_code == 200
    assert again.json()["maneuver_id"] == first.json()["maneuver_id"] and again.json()["existing"] is True
    # other bytes under a name the campaign has: a conflict that says what to do
    other = data.replace(b"# ", b"#  ", 1)
    r = _upload(client, up, cid, name, other)
    assert r.status_code == 409 and "name" in r.json()["message"]
    assert _upload(client, up, cid, name, other, name="01-again").status_code == 202


def test_mat_and_parquet_uploads_are_estimated_as_their_csv(client, tokens, worker, campaign):
    """The same log uploaded as CSV, MATLAB .mat and Parquet (three campaigns): the smoothed tables served are
    the same text."""
    from ebm.io.formats import format_log

    log = campaign.maneuvers[0].log
    reader = auth(tokens["reader"])
    tables = []
    aircraft_id = client.get(f"{API}/campaigns/{_setup(client, tokens, campaign)}", headers=reader).json()["aircraft_id"]
    for fmt in ("csv", "mat", "parquet"):
        r = client.post(f"{API}/campaigns", json={"name": f"as {fmt}", "aircraft_id": aircraft_id},
                        headers=auth(tokens["admin"]))
        cid = r.json()["id"]
        r = _upload(client, tokens["uploader"], cid, f"flight.{fmt}", format_log(log, fmt))
        assert r.status_code == 202 and r.json()["name"] == log.name, r.text
        assert worker.drain() == 1
        mid = r.json()["maneuver_id"]
        tables.append(client.get(f"{API}/maneuvers/{mid}/smoothed?format=csv", headers=reader).text)
    assert "\nt [s]," in tables[0] and tables[1] == tables[0] and tables[2] == tables[0]


def test_oversized_upload_is_413(client, tokens, campaign, settings):
    cid = _setup(client, tokens, campaign)
    r = _upload(client, tokens["uploader"], cid, "big.csv", b"#" * (settings.max_upload_bytes + 1))
    assert r.status_code == 413 and "limit" in r.json()["message"]


def test_a_body_far_over_the_limit_is_refused_before_anything_even_without_a_token(client, tokens, campaign,
                                                                                  settings, sessions):
    """The 413 comes before authentication and before the form is parsed, so no one can make the server
    spool more than the limit; nothing is stored."""
    cid = _setup(client, tokens, campaign)
    with sessions() as s:
        before = s.execute(select(func.count()).select_from(Blob)).scalar_one()
    big = b"#" * (settings.max_upload_bytes + (2 << 20))
    for headers in ({}, auth(tokens["uploader"])):
        r = client.post(f"{API}/campaigns/{cid}/maneuvers", files={"file": ("big.csv", big)}, headers=headers)
        assert r.status_code == 413 and "larger than the limit" in r.json()["message"], r.text
    with sessions() as s:
        assert s.execute(select(func.count()).select_from(Blob)).scalar_one() == before


def test_a_model_says_per_maneuver_what_it_modeled_held_out_and_left_out_and_why(client, tokens, worker, campaign,
                                                                                   logs):
    """One log with its normal accelerometer wired with the wrong sign (its filter diverges): the model lists it as left
    out with the filter's verdict, the others as modeled and held out with their health, in the model's own
    resource, the campaign's, and the model page."""
    from ebm.maneuver import Maneuver

    cid = _setup(client, tokens, campaign)
    up, reader = tokens["uploader"], auth(tokens["reader"])
    good = campaign.maneuvers[0].log
    bad = campaign.maneuvers[1].log
    wired = Maneuver("wired-wrong", bad.t, {**bad.channels, "az": -bad["az"]},
                     bad.units, {**bad.metadata, "maneuver": "wired-wrong"}, column_order=bad.column_order)
    held = campaign.maneuvers[2].log
    for m in (good, wired, held):
        assert _upload(client, up, cid, m.name + ".csv", format_maneuver_log(m).encode()).status_code == 202
    r = client.post(f"{API}/campaigns/{cid}/models", json={"holdout": [held.name]}, headers=auth(up))
    model_id = r.json()["model_id"]
    assert client.get(f"{API}/models/{model_id}", headers=reader).json()["maneuvers"] is None  # not run yet
    assert worker.drain() == 4
    got = client.get(f"{API}/models/{model_id}", headers=reader).json()
    assert got["ready"] and got["job"]["state"] == "succeeded" and got["holdout"] == [held.name]
    roles = {m["name"]: m for m in got["maneuvers"]}
    assert [m["name"] for m in got["maneuvers"]] == [good.name, "wired-wrong", held.name]  # upload order
    assert roles[good.name]["role"] == "modeled" and roles[good.name]["reason"] is None
    assert roles[good.name]["health"].startswith("healthy")
    assert roles[held.name]["role"] == "held out"
    left = roles["wired-wrong"]
    assert left["role"] == "left out" and left["reason"].startswith("diverged when estimated: diverged: channel ")
    camp = client.get(f"{API}/campaigns/{cid}", headers=reader).json()
    assert camp["models"][0]["maneuvers"] == got["maneuvers"]
    assert client.get(f"{API}/models/999999", headers=reader).status_code == 404
    client.cookies.set("ebm_token", tokens["reader"])
    page = client.get(f"/models/{model_id}").text
    assert 'id="maneuvers"' in page and "wired-wrong" in page and "left out" in page


def test_a_log_the_worker_could_not_estimate_is_refused_at_upload(client, tokens, campaign):
    """A log naming an aircraft file of its own (a campaign has one aircraft), or with mass metadata that is not
    a number, is a 422 at upload naming the field, not a job that fails later; its own mass is accepted."""
    from dataclasses import replace

    cid = _setup(client, tokens, campaign)
    up = tokens["uploader"]
    log = campaign.maneuvers[0].log
    for extra, words in (({"aircraft_file": "other.json"}, "aircraft_file = 'other.json'"),
                         ({"mass": "heavy"}, "mass = 'heavy'")):
        m = replace(log, name=f"odd-{len(words)}", metadata={**log.metadata, **extra, "maneuver": f"odd-{len(words)}"})
        r = _upload(client, up, cid, f"{m.name}.csv", format_maneuver_log(m).encode())
        assert r.status_code == 422 and words in r.json()["message"], r.text
    own = replace(log, metadata={**log.metadata, "mass": "640"})
    assert _upload(client, up, cid, "own-mass.csv", format_maneuver_log(own).encode()).status_code == 202


def test_a_model_waits_for_the_campaigns_estimates(client, tokens, worker, sessions, campaign, logs):
    """A model job claimed while an estimate of its campaign is running is given back, not run, not charged."""
    cid = _setup(client, tokens, campaign)
    up = tokens["uploader"]
    for name, data in logs[:2]:
        assert _upload(client, up, cid, name, data).status_code == 202
    with sessions() as s:  # another worker holds the first estimate
        other = claim(s, "other-worker", 60.0)
    assert other is not None and other.kind == "estimate"
    r = client.post(f"{API}/campaigns/{cid}/models", json={}, headers=auth(up))
    model_job = r.json()["job_id"]
    worker.run_once()  # the second estimate
    worker.run_once()  # the model: released
    j = client.get(f"{API}/jobs/{model_job}", headers=auth(tokens["reader"])).json()
    assert j["state"] == "queued" and j["attempts"] == 0 and "waiting for 1 estimation" in j["stage"]
    assert [e["event"] for e in j["events"]] == ["queued", "claimed", "released"]
    with sessions() as s:
        assert s.execute(select(func.count()).select_from(JobEvent).where(JobEvent.event == "succeeded")).scalar_one() == 1


def test_errors_are_json_a_person_can_act_on(client, tokens, campaign):
    reader, up = auth(tokens["reader"]), auth(tokens["uploader"])
    r = client.get(f"{API}/models/99/figures", headers=reader)
    assert r.status_code == 404 and "no route" in r.json()["message"]
    r = client.get(f"{API}/models/99", headers=reader)
    assert r.status_code == 404 and r.json() == {"message": "no model with id 99", "status": 404}
    r = client.get(f"{API}/models/99/coefficients", headers=reader)
    assert r.status_code == 404 and r.json() == {"message": "no model with id 99", "status": 404}
    cid = _setup(client, tokens, campaign)
    r = client.post(f"{API}/campaigns/{cid}/models", json={}, headers=up)
    assert r.status_code == 409 and "upload logs first" in r.json()["message"]
    r = client.post(f"{API}/campaigns/{cid}/models", json={"options": {"f_enter": 4, "f_remove": 9}}, headers=up)
    assert r.status_code == 422 and "f_remove" in r.json()["message"]
    r = client.post(f"{API}/campaigns", json={"name": "x", "aircraft_id": 1, "color": "red"}, headers=up)
    assert r.status_code == 422 and "color" in r.json()["message"]
    r = client.post(f"{API}/campaigns", json={"name": "flight 12", "aircraft_id": 1}, headers=up)
    assert r.status_code == 409 and "exists" in r.json()["message"]
    r = client.get(f"{API}/models/1/coefficients?coefficient=CQ", headers=reader)
    assert r.status_code == 422 and "coefficient" in r.json()["message"]
    r = client.post(f"{API}/aircraft", content=b'{"name": "x"}', headers=auth(tokens["admin"]))
    assert r.status_code == 422 and "aircraft file" in r.json()["message"]
    for r in (client.get(f"{API}/jobs/1", headers=reader), client.get(f"{API}/maneuvers/1/smoothed", headers=reader)):
        assert "Traceback" not in r.text


def test_the_model_options_offer_every_selection_rule():
    """ModelOptions.selection lists exactly ebm.regression.SELECTIONS, its default the library's."""
    import typing

    from ebm.regression import SELECTIONS, RegressionConfig
    from service.schemas import ModelOptions

    assert typing.get_args(ModelOptions.model_fields["selection"].annotation) == tuple(SELECTIONS)
    assert ModelOptions().selection == RegressionConfig().selection
