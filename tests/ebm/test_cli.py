"""The ebm command line: simulate writes the contract's files, prints Table 1, explains itself, fails cleanly."""
import json
import subprocess
import sys

import numpy as np
import pytest

from ebm.builtin_aircraft import builtin_aircraft
from ebm.cli import main
from ebm.io import load_aircraft, read_maneuver_log


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """`ebm simulate --maneuvers 2 --seed 4` into a fresh folder; its output and exit status."""
    out = tmp_path_factory.mktemp("sim") / "campaign"
    proc = subprocess.run([sys.executable, "-m", "ebm.cli", "simulate", "--maneuvers", "2", "--seed", "4", "--out", str(out)],
                          capture_output=True, text=True)
    return out, proc


def test_simulate_writes_aircraft_logs_and_truth(simulated):
    """aircraft.json, logs/*.csv (Maneuver log v1) and truth/ with campaign.json."""
    out, proc = simulated
    assert proc.returncode == 0, proc.stderr
    assert load_aircraft(out / "aircraft.json") == builtin_aircraft()
    logs = sorted((out / "logs").glob("*.csv"))
    assert [p.name for p in logs] == ["01-elevator-pumping.csv", "02-dutch-roll.csv"]
    m = read_maneuver_log(logs[0])
    assert m.name == "01-elevator-pumping" and m.trim_seconds == 3.0 and m.n == 561
    for ch in ("t", "ax", "ay", "az", "pdot", "qdot", "rdot", "p", "q", "r", "V", "alpha_r", "alpha_l", "beta_r", "h", "de", "da", "dr"):
        assert ch in m
    truth = read_truth(out / "truth" / "01-elevator-pumping.csv")
    assert np.allclose(truth["t"], m.t)
    assert {"u", "q0", "z", "X_ddot", "N", "b_p", "beta_r_bias", "CX", "Cn", "CL", "CD", "alpha", "beta"} <= set(truth)
    meta = json.loads((out / "truth" / "campaign.json").read_text())
    assert meta["seed"] == 4 and meta["effects"] == [] and len(meta["maneuvers"]) == 2
    assert sum(meta["sample_counts"]["counts"].values()) + meta["sample_counts"]["outside"] == 2 * 561


def read_truth(path):
    """Truth tables use the Maneuver-log layout; read them as plain columns."""
    import csv

    lines = [l for l in path.read_text().splitlines() if not l.startswith("#")]
    rows = list(csv.reader(lines))
    names = [h.split(" [")[0] for h in rows[0]]
    data = np.array(rows[1:], dtype=float)
    return {n: data[:, j] for j, n in enumerate(names)}


def test_simulate_prints_the_table1_counts(simulated):
    """The printed summary has the Table-1 layout: alpha columns, beta rows A..E."""
    _, proc = simulated
    text = proc.stdout
    assert "Number of samples in each subspace" in text
    assert "-2..2" in text and "26..30" in text
    for row in ("A  0..2 deg", "B  2..5 deg", "C  5..8 deg", "D  8..12 deg", "E  12..17 deg"):
        assert row in text
    assert "01-elevator-pumping" in text


def test_simulate_refuses_to_overwrite_without_force(simulated, capsys):
    """A second run into the same folder stops with a one-line error; --force replaces."""
    out, _ = simulated
    before = (out / "logs" / "01-elevator-pumping.csv").read_bytes()
    assert main(["simulate", "--maneuvers", "1", "--seed", "9", "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "--force" in err and err.count("\n") == 1 and "Traceback" not in err
    assert (out / "logs" / "01-elevator-pumping.csv").read_bytes() == before


def test_bad_arguments_give_one_line_errors(tmp_path, capsys):
    """Unknown effect, bad parameter, missing aircraft file: exit 1 and one line naming the problem."""
    cases = [
        (["--effect", "wobble"], "unknown effect 'wobble'"),
        (["--effect", "vane-lag:tau=x"], "not a number"),
        (["--aircraft", str(tmp_path / "none.json")], "no such file and not a built-in aircraft"),
    ]
    for extra, message in cases:
        code = main(["simulate", "--out", str(tmp_path / "o"), "--quiet", *extra])
        err = capsys.readouterr().err
        assert code == 1 and message in err and err.count("\n") == 1, (extra, err)
    with pytest.raises(SystemExit) as e:
        main(["simulate", "--out", str(tmp_path / "o"), "--maneuvers", "0"])
    assert e.value.code == 2
    assert "need at least 1" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--help"], ["simulate", "--help"]])
def test_help_explains_itself(argv, capsys):
    """`ebm --help` and `ebm simulate --help` describe the commands, outputs and options."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert "simulate" in text
    if argv[0] == "simulate":
        for word in ("--aircraft", "--seed", "--maneuvers", "--effect", "--out", "OUT/logs", "Table 1", "separation-lag"):
            assert word in text


def test_no_command_prints_help(capsys):
    """`ebm` alone prints the help and exits with status 2."""
    assert main([]) == 2
    assert "commands:" in capsys.readouterr().out
