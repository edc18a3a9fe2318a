"""Batch estimation (ebm.batch, `ebm batch`): on a pool of two processes and on a Dask LocalCluster with two
workers the estimates, and so the model, are bit for bit those of the sequential `pipeline.run`; a failing
maneuver comes back as a failure; `ebm batch` writes `ebm run`'s results folder and reports bad files."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ebm.aircraft import aircraft_to_dict
from ebm.batch import dask_mapper, guarded, process_mapper
from ebm.flighttest import simulate_campaign
from ebm.io import format_maneuver_log, jsonable, validation_table
from ebm.pipeline import run

EBM = str(Path(sys.executable).with_name("ebm"))


@pytest.fixture(scope="module")
def campaign():
    return simulate_campaign(n_maneuvers=4, seed=5, maneuver_seconds=5.0, trim_seconds=2.0)


@pytest.fixture(scope="module")
def sequential(campaign):
    return run([m.log for m in campaign.maneuvers], campaign.aircraft)


def _assert_same(a, b):
    assert [s.name for s in a.smoothed] == [s.name for s in b.smoothed] and len(a.smoothed) == 4
    for x, y in zip(a.smoothed, b.smoothed):
        assert np.array_equal(x.x, y.x) and np.array_equal(x.sigma, y.sigma)
    assert json.dumps(jsonable(a.model.to_dict())) == json.dumps(jsonable(b.model.to_dict()))
    assert json.dumps(jsonable(validation_table(a))) == json.dumps(jsonable(validation_table(b)))


def test_a_pool_of_two_processes_gives_the_sequential_result(campaign, sequential):
    with process_mapper(2) as mapper:
        result = run([m.log for m in campaign.maneuvers], campaign.aircraft, mapper=mapper)
    _assert_same(sequential, result)


def test_a_dask_local_cluster_of_two_workers_gives_the_sequential_result(campaign, sequential):
    pytest.importorskip("distributed")
    with dask_mapper(workers=2) as mapper:
        result = run([m.log for m in campaign.maneuvers], campaign.aircraft, mapper=mapper)
    _assert_same(sequential, result)


def _explode(x):
    if x == 2:
        raise ZeroDivisionError("no good")
    return x * 10


def test_any_error_of_a_task_comes_back_as_its_message():
    assert guarded(_explode)(3) == 30
    assert guarded(_explode)(2) == "ZeroDivisionError: no good"
    with process_mapper(2) as mapper:
        assert list(mapper(_explode, [1, 2, 3])) == [10, "ZeroDivisionError: no good", 30]


def test_workers_must_be_positive():
    with pytest.raises(ValueError, match="at least 1"):
        with process_mapper(0):
            pass


def test_ebm_batch_writes_ebm_runs_results_and_names_the_bad_files(tmp_path, campaign):
    logs = tmp_path / "logs"
    logs.mkdir()
    for m in campaign.maneuvers:
        (logs / f"{m.log.name}.csv").write_text(format_maneuver_log(m.log))
    ac = tmp_path / "aircraft.json"
    ac.write_text(json.dumps(aircraft_to_dict(campaign.aircraft)))
    ref = tmp_path / "run"
    subprocess.run([EBM, "run", "--aircraft", str(ac), str(logs), "--out", str(ref), "--no-figures", "--no-diagnose",
                    "--quiet"], check=True)
    (logs / "zz-garbage.csv").write_bytes(b"\x00\x01garbage")
    out = tmp_path / "batch"
    done = subprocess.run([EBM, "batch", "--aircraft", str(ac), str(logs), "--out", str(out), "--workers", "2", "--quiet"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 1, done.stderr
    assert "1 of 5 maneuvers failed" in done.stderr and "zz-garbage.csv" in done.stderr and "binary" in done.stderr
    assert "Traceback" not in done.stderr
    for name in ("model.json", "coefficients.json", "validation.json", "coefficients.csv", "validation.csv"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    for f in (ref / "smoothed").iterdir():
        assert (out / "smoothed" / f.name).read_bytes() == f.read_bytes(), f.name


def test_ebm_batch_refuses_zero_workers_and_an_unreachable_scheduler(tmp_path, campaign):
    logs = tmp_path / "logs"
    logs.mkdir()
    m = campaign.maneuvers[0]
    (logs / f"{m.log.name}.csv").write_text(format_maneuver_log(m.log))
    zero = subprocess.run([EBM, "batch", "--aircraft", "schweizer-2-32", str(logs), "--out", str(tmp_path / "a"),
                           "--workers", "0"], capture_output=True, text=True, timeout=120)
    assert zero.returncode == 2 and "--workers 0: must be at least 1" in zero.stderr
    gone = subprocess.run([EBM, "batch", "--aircraft", "schweizer-2-32", str(logs), "--out", str(tmp_path / "b"),
                           "--scheduler", "tcp://127.0.0.1:9"], capture_output=True, text=True, timeout=120)
    assert gone.returncode == 2 and "--scheduler tcp://127.0.0.1:9" in gone.stderr and "Traceback" not in gone.stderr
