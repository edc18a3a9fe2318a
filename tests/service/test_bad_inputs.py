"""The bad-input corpus (tests/data/bad, issue 10) through the library, the CLI and the API.

Each case names the piece of the error message it must produce, or null for a file that is valid (a
byte-order mark, CRLF lines, a column without a unit) and must be accepted.  Through the library the
error is a LogError or AircraftError; through the CLI a one-line message per file and a non-zero exit,
never a traceback; through the API a 4xx JSON body naming the problem.  Afterwards the database holds
what it held before, plus the bytes of every upload (stored before they are parsed, valid or not).
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from sqlalchemy import func, select

from ebm.aircraft import AircraftError
from ebm.builtin_aircraft import builtin_aircraft
from ebm.io import LogError, load_aircraft
from ebm.io.formats import read_log
from service.models import AircraftRow, Blob, Campaign, Job, ManeuverRow
from service.storage import sha256_hex

from .conftest import auth
from .live import EBM

BAD = Path(__file__).resolve().parents[1] / "data" / "bad"
CASES = json.loads((BAD / "cases.json").read_text())
LOGS = [c for c in CASES if c["kind"] == "log"]
AIRCRAFT = [c for c in CASES if c["kind"] == "aircraft"]


def test_the_corpus_has_thirty_bad_inputs():
    assert sum(c["error"] is not None for c in CASES) >= 30
    assert all((BAD / c["file"]).exists() for c in CASES)


@pytest.mark.parametrize("case", CASES, ids=[c["file"] for c in CASES])
def test_the_library_refuses_each_with_its_message(case):
    path = BAD / case["file"]
    if case["kind"] == "log":
        load = lambda: read_log(path, controls=builtin_aircraft().controls)  # noqa: E731
        error = LogError
    else:
        load = lambda: load_aircraft(path)  # noqa: E731
        error = AircraftError
    if case["error"] is None:
        load()
        return
    with pytest.raises(error) as e:
        load()
    assert case["error"] in str(e.value) and case["file"] in str(e.value), str(e.value)


def test_the_cli_says_one_line_per_bad_log_and_estimates_the_rest(tmp_path):
    out = subprocess.run([EBM, "estimate", "--aircraft", "schweizer-2-32", *[str(BAD / c["file"]) for c in LOGS],
                          "--out", str(tmp_path / "out"), "--quiet"], capture_output=True, text=True, timeout=600)
    assert out.returncode != 0 and "Traceback" not in out.stderr, out.stderr
    lines = out.stderr.strip().splitlines()
    for c in LOGS:
        said = [line for line in lines if c["file"] in line]
        if c["error"] is None:
            assert not said, said
            assert (tmp_path / "out" / "smoothed" / f"{Path(c['file']).stem}.csv").exists() or any(
                p.name.endswith(".csv") for p in (tmp_path / "out" / "smoothed").iterdir())
        else:
            assert len(said) == 1 and c["error"] in said[0], (c["file"], said)


@pytest.mark.parametrize("case", [c for c in AIRCRAFT if c["error"]], ids=[c["file"] for c in AIRCRAFT if c["error"]])
def test_the_cli_stops_on_a_bad_aircraft_file_in_one_line(case, tmp_path):
    out = subprocess.run([EBM, "estimate", "--aircraft", str(BAD / case["file"]), str(BAD / "good.csv"),
                          "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and case["error"] in lines[0], out.stderr
    assert not (tmp_path / "out" / "smoothed").exists()


def _counts(sessions):
    with sessions() as s:
        return {t.__name__: s.scalar(select(func.count()).select_from(t))
                for t in (AircraftRow, Campaign, ManeuverRow, Job, Blob)}


def test_the_api_answers_each_with_a_4xx_naming_the_problem_and_keeps_only_the_bytes(client, tokens, sessions):
    admin = auth(tokens["admin"])
    ac = client.post("/api/v1/aircraft", content=(BAD / "aircraft-good.json").read_bytes(), headers=admin)
    assert ac.status_code == 201, ac.text
    cid = client.post("/api/v1/campaigns", json={"name": "bad", "aircraft_id": ac.json()["id"]}, headers=admin).json()["id"]
    before = _counts(sessions)
    sent = set()
    for c in AIRCRAFT:
        if c["error"] is None:
            continue
        data = (BAD / c["file"]).read_bytes()
        r = client.post("/api/v1/aircraft", content=data, headers=admin)
        assert 400 <= r.status_code < 500 and r.json()["status"] == r.status_code, (c["file"], r.text)
        assert c["error"] in r.json()["message"], (c["file"], r.json())
        sent.add(sha256_hex(data))
    after = _counts(sessions)  # a refused aircraft file leaves only its bytes (stored before they are parsed)
    assert after == {**before, "Blob": before["Blob"] + len(sent)}, (before, after)
    before = after
    accepted, refused = [], []
    for c in LOGS:
        data = (BAD / c["file"]).read_bytes()
        r = client.post(f"/api/v1/campaigns/{cid}/maneuvers", files={"file": (c["file"], data)}, headers=admin)
        if c["error"] is None:
            assert r.status_code == 202, (c["file"], r.text)
            accepted.append(sha256_hex(data))
        else:
            assert r.status_code == 422 and r.json()["status"] == 422, (c["file"], r.text)
            assert c["error"] in r.json()["message"], (c["file"], r.json())
            refused.append(sha256_hex(data))
    after = _counts(sessions)
    assert after["ManeuverRow"] == before["ManeuverRow"] + len(accepted)
    assert after["Job"] == before["Job"] + len(accepted)
    assert after["Blob"] == before["Blob"] + len(set(accepted) | set(refused))  # every upload's bytes, once
    with sessions() as s:
        kept = set(s.scalars(select(Blob.sha256)))
    assert set(refused) <= kept and set(accepted) <= kept


def test_an_upload_over_the_size_limit_is_refused_and_not_stored(client, tokens, sessions, settings):
    admin = auth(tokens["admin"])
    ac = client.post("/api/v1/aircraft", content=(BAD / "aircraft-good.json").read_bytes(), headers=admin).json()["id"]
    cid = client.post("/api/v1/campaigns", json={"name": "big", "aircraft_id": ac}, headers=admin).json()["id"]
    before = _counts(sessions)
    big = (BAD / "good.csv").read_bytes() * (settings.max_upload_bytes // (BAD / "good.csv").stat().st_size + 1)
    r = client.post(f"/api/v1/campaigns/{cid}/maneuvers", files={"file": ("big.csv", big)}, headers=admin)
    assert r.status_code == 413 and str(settings.max_upload_bytes) in r.json()["message"], r.text
    assert _counts(sessions) == before
