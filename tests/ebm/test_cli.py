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


def test_estimate_writes_smoothed_and_innovations(simulated, tmp_path, capsys):
    """`ebm estimate` on simulated logs: smoothed/ and innovations/ per maneuver, the printed summary, exit 0."""
    out, _ = simulated
    res = tmp_path / "est"
    code = main(["estimate", "--aircraft", str(out / "aircraft.json"), str(out / "logs"), "--out", str(res)])
    captured = capsys.readouterr()
    text = captured.out
    assert code == 0
    # progress: not a terminal here, so one plain line per maneuver on stderr, none in the summary
    progress = [line.split() for line in captured.err.splitlines()]
    assert [p[:3] for p in progress] == [["estimate", "1/2", "01-elevator-pumping"], ["estimate", "2/2", "02-dutch-roll"]]
    assert "estimate  " not in text
    for name in ("01-elevator-pumping", "02-dutch-roll"):
        sm = read_truth(res / "smoothed" / f"{name}.csv")
        assert {"t", "u", "q0", "X", "N_ddot", "b_r", "beta_r_bias", "sigma_M", "alpha", "beta", "V"} <= set(sm)
        assert np.all(sm["sigma_M"] > 0) and len(sm["t"]) == 561
        inn = read_truth(res / "innovations" / f"{name}.csv")
        assert {"ax", "sigma_ax", "alpha_r", "sigma_h"} <= set(inn)
        assert f"{name}: 561 samples" in text
    assert "innovation RMS / predicted sigma" in text and "calibrations" in text and "healthy" in text
    assert "2 of 2 maneuvers smoothed" in text


def test_estimate_reports_a_diverged_log_and_exits_1(simulated, tmp_path, capsys):
    """A log with sign-swapped alpha vanes: a one-line diverged report, no smoothed file, exit status 1.

    The elevator pumping moves alpha by several degrees, so the swap contradicts the kinematics throughout
    (in the Dutch roll alpha hardly moves, and a swapped vane is a vane bias the filter takes on in a few
    seconds: kept, with the excursion reported)."""
    out, _ = simulated
    src = (out / "logs" / "01-elevator-pumping.csv").read_text().splitlines()
    header = src[[i for i, l in enumerate(src) if not l.startswith("#")][0]].split(",")
    cols = [j for j, h in enumerate(header) if h.startswith("alpha_")]
    rows = []
    for line in src:
        if line.startswith("#") or line.startswith("t "):
            rows.append(line)
            continue
        cells = line.split(",")
        for j in cols:
            cells[j] = repr(-float(cells[j]))
        rows.append(",".join(cells))
    bad = tmp_path / "swapped.csv"
    bad.write_text("\n".join(rows) + "\n")
    res = tmp_path / "est"
    code = main(["estimate", "--aircraft", str(out / "aircraft.json"), str(bad), "--out", str(res), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "diverged" in err and "no smoothed file" in err
    assert not (res / "smoothed" / "01-elevator-pumping.csv").exists()
    assert (res / "innovations" / "01-elevator-pumping.csv").exists()


def test_estimate_refuses_an_unreadable_log_cleanly(tmp_path, capsys):
    """A broken log is one error line naming the file; the exit status is 1."""
    bad = tmp_path / "broken.csv"
    bad.write_text("t;ax;ay\n0;1;2\n")
    code = main(["estimate", "--aircraft", "schweizer-2-32", str(bad), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "broken.csv" in err and "semicolons" in err and "Traceback" not in err


def test_estimate_refuses_duplicate_maneuver_names_and_a_file_as_out(simulated, tmp_path, capsys):
    """Two logs of the same maneuver, or --out naming a file: exit 2 before any work, naming the problem."""
    out, _ = simulated
    log = out / "logs" / "01-elevator-pumping.csv"
    copy = tmp_path / "copy.csv"
    copy.write_bytes(log.read_bytes())
    with pytest.raises(SystemExit) as e:
        main(["estimate", "--aircraft", str(out / "aircraft.json"), str(log), str(copy), "--out", str(tmp_path / "o")])
    assert e.value.code == 2 and "both maneuver '01-elevator-pumping'" in capsys.readouterr().err
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(SystemExit) as e:
        main(["estimate", "--aircraft", "schweizer-2-32", str(log), "--out", str(afile)])
    assert e.value.code == 2 and "is a file, not a folder" in capsys.readouterr().err


def test_a_diverged_rerun_removes_the_old_smoothed_file(simulated, tmp_path, capsys):
    """With --force, a maneuver that now diverges loses its earlier smoothed file instead of keeping a stale one."""
    out, _ = simulated
    log = out / "logs" / "01-elevator-pumping.csv"
    res = tmp_path / "est"
    assert main(["estimate", "--aircraft", str(out / "aircraft.json"), str(log), "--out", str(res), "--quiet"]) == 0
    assert (res / "smoothed" / "01-elevator-pumping.csv").exists()
    lines = log.read_text().splitlines()
    header_at = [i for i, l in enumerate(lines) if not l.startswith("#")][0]
    j = lines[header_at].split(",").index("alpha_r [rad]")
    k = lines[header_at].split(",").index("alpha_l [rad]")
    for i in range(header_at + 1, len(lines)):
        cells = lines[i].split(",")
        cells[j], cells[k] = repr(-float(cells[j])), repr(-float(cells[k]))
        lines[i] = ",".join(cells)
    bad = tmp_path / "01-elevator-pumping.csv"
    bad.write_text("\n".join(lines) + "\n")
    assert main(["estimate", "--aircraft", str(out / "aircraft.json"), str(bad), "--out", str(res), "--quiet", "--force"]) == 1
    assert not (res / "smoothed" / "01-elevator-pumping.csv").exists()
    assert "diverged" in capsys.readouterr().err


def test_run_then_evaluate(simulated, tmp_path, capsys):
    """`ebm run` on two logs writes the results folder; `ebm evaluate` reads its model.json with units in brackets."""
    out, _ = simulated
    res = tmp_path / "res"
    code = main(["run", "--aircraft", str(out / "aircraft.json"), str(out / "logs"), "--out", str(res), "--no-figures", "--no-diagnose"])
    text = capsys.readouterr().out
    assert code == 0, text
    for name in ("model.json", "coefficients.json", "validation.json"):
        assert (res / name).exists()
    assert "Samples per subspace used for modeling" in text and "validation (Theil U" in text
    _csv_tables_hold_the_json(res)
    pts = tmp_path / "points.csv"
    pts.write_text("alpha [deg],beta [deg],p_hat,q_hat,r_hat,de [deg],da,dr\n3.0,0.5,0,0,0,1.0,0,0\n5.0,-1.0,0.01,0,0,0.5,0,0\n")
    cfile = tmp_path / "C.csv"
    assert main(["evaluate", str(res / "model.json"), "--points", str(pts), "--out", str(cfile)]) == 0
    C = read_truth(cfile)
    assert len(C["CL"]) == 2 and 0.3 < C["CL"][0] < 1.2 and C["alpha"][0] == pytest.approx(np.radians(3.0))
    with pytest.raises(SystemExit):  # no overwrite without --force
        main(["evaluate", str(res / "model.json"), "--points", str(pts), "--out", str(cfile)])
    capsys.readouterr()
    bad = tmp_path / "bad.csv"
    bad.write_text("alpha,beta\n0.1,0.0\n")
    assert main(["evaluate", str(res / "model.json"), "--points", str(bad), "--out", str(tmp_path / "C2.csv")]) == 1
    assert "p_hat" in capsys.readouterr().err


def _csv_tables_hold_the_json(res):
    """coefficients.csv and validation.csv, read by Python's csv module, carry every term and channel of the
    JSON tables with the same numbers."""
    import csv
    import json

    def num(cell):  # an empty cell is a value the JSON has as null
        return float(cell) if cell else None

    def rows(name):
        lines = [line for line in (res / name).read_text().splitlines() if not line.startswith("#")]
        return list(csv.DictReader(lines))

    coefficients = json.loads((res / "coefficients.json").read_text())
    got = {(r["subspace"], r["coefficient"], r["term"]): r for r in rows("coefficients.csv")}
    n = 0
    for e in coefficients["subspaces"]:
        for coef, f in e["coefficients"].items():
            for term, value, se in [("mean", f["mean"], f["mean_se"])] + [(t["term"], t["value"], t["se"])
                                                                           for t in f["terms"]]:
                r = got[(e["id"], coef, term)]
                assert num(r["value"]) == value and num(r["se"]) == se, (r, value, se)
                assert num(r["alpha_lo [deg]"]) == e["alpha_deg"][0] and num(r["samples"]) == e["samples"]
                n += 1
    assert n == len(got) > 0
    validation = json.loads((res / "validation.json").read_text())
    got = {(r["maneuver"], r["channel"]): r for r in rows("validation.csv")}
    want = [(v["maneuver"], ch, c) for v in validation["maneuvers"] for ch, c in v["channels"].items()]
    assert len(got) == len(want) > 0
    for man, ch, c in want:
        r = got[(man, ch)]
        assert num(r["rms"]) == c["rms"] and num(r["theil"]) == c["theil"]
    assert got[(want[0][0], "q")]["unit"] == "rad/s" and got[(want[0][0], "V")]["unit"] == "m/s"


def test_run_regression_thresholds_reach_the_fits(simulated, tmp_path, capsys):
    """--f-enter / --f-remove / --max-lack-of-fit go into the fits and model.json; inconsistent ones are refused."""
    import json

    out, _ = simulated
    terms = {}
    for f_enter, f_remove in ((20.0, 15.0), (4.0, 3.0)):
        res = tmp_path / f"res{f_enter:g}"
        assert main(["run", "--aircraft", str(out / "aircraft.json"), str(out / "logs"), "--out", str(res), "--no-figures",
                     "--quiet", "--f-enter", str(f_enter), "--f-remove", str(f_remove), "--max-lack-of-fit", "3",
                     "--no-diagnose"]) == 0
        model = json.loads((res / "model.json").read_text())
        assert model["regression"]["f_enter"] == f_enter and model["regression"]["max_lack_of_fit"] == 3.0
        fitted = [f for f in model["fits"] if f["status"] == "fitted"]
        assert all(f["adequate"] == (not f["lack_of_fit"] > 3.0) for f in fitted)
        terms[f_enter] = sum(len(f["terms"]) for f in fitted)
    assert terms[4.0] > terms[20.0]
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(["run", "--aircraft", str(out / "aircraft.json"), str(out / "logs"), "--out", str(tmp_path / "r"),
              "--f-enter", "4", "--f-remove", "5"])
    assert e.value.code == 2 and "--f-remove" in capsys.readouterr().err


def test_run_selection_settings_reach_the_fits_and_the_kept_inputs(simulated, tmp_path, capsys):
    """--selection, --maneuver-offsets and --bonferroni-primary go into every fit, model.json and run.json (which
    ebm diagnose repeats the run from); without them the fits are 'robust' with the primary terms' own test."""
    import json

    from ebm.io import read_inputs

    out, _ = simulated
    res = tmp_path / "res"
    assert main(["run", "--aircraft", str(out / "aircraft.json"), str(out / "logs"), "--out", str(res), "--no-figures",
                 "--quiet", "--no-diagnose", "--selection", "effective", "--maneuver-offsets",
                 "--bonferroni-primary"]) == 0
    reg = json.loads((res / "model.json").read_text())["regression"]
    assert reg["selection"] == "effective" and reg["maneuver_offsets"] is True and reg["primary_uncorrected"] is False
    assert {f["selection"] for f in json.loads((res / "model.json").read_text())["fits"] if f["status"] == "fitted"} \
        <= {"effective"}
    kept = read_inputs(res)[3]
    assert kept["selection"] == "effective" and kept["maneuver_offsets"] is True and kept["primary_uncorrected"] is False
    plain = tmp_path / "plain"
    assert main(["run", "--aircraft", str(out / "aircraft.json"), str(out / "logs"), "--out", str(plain),
                 "--no-figures", "--quiet", "--no-diagnose"]) == 0
    reg = json.loads((plain / "model.json").read_text())["regression"]
    assert reg["selection"] == "robust" and reg["maneuver_offsets"] is False and reg["primary_uncorrected"] is True


def test_run_refuses_an_unknown_holdout(simulated, tmp_path, capsys):
    """--holdout naming no maneuver is a one-line error listing the maneuvers."""
    out, _ = simulated
    code = main(["run", "--aircraft", str(out / "aircraft.json"), str(out / "logs"), "--out", str(tmp_path / "r"),
                 "--holdout", "nope", "--quiet", "--no-diagnose"])
    err = capsys.readouterr().err
    assert code == 1 and "nope" in err and "01-elevator-pumping" in err


@pytest.mark.slow
def test_demo_leaves_the_whole_results_folder(tmp_path, capsys):
    """`ebm demo` (what `make demo` runs): campaign and results folder with every file DESIGN.md lists."""
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for p in ("campaign/aircraft.json", "results/model.json", "results/coefficients.json", "results/validation.json",
              "results/diagnosis.json", "results/run.json", "results/inputs/aircraft.json", "results/report.html",
              "results/coefficients.csv", "results/validation.csv"):
        assert (out / p).exists(), p
    assert len(list((out / "results" / "figures").glob("fig*.png"))) == 11
    assert len(list((out / "results" / "smoothed").glob("*.csv"))) == 16
    assert len(list((out / "results" / "inputs" / "logs").glob("*.csv"))) == 16
    assert "identified vs true derivatives" in text
    # the default campaign hides no effect: nothing may be claimed
    assert json.loads((out / "results" / "diagnosis.json").read_text())["claimed"] == []
    # the report: every section, every figure embedded, nothing fetched
    html = (out / "results" / "report.html").read_text()
    for section in ("summary", "subspaces", "figures", "coefficients", "validation", "diagnosis"):
        assert f'<section id="{section}">' in html, section
    pngs = len(list((out / "results" / "figures").glob("*.png")))
    assert html.count('src="data:image/png;base64,') == pngs and "<script" not in html and 'src="http' not in html


def test_run_keeps_its_inputs_and_diagnose_finds_a_concealed_vane_lag(tmp_path, capsys):
    """`ebm run` keeps the logs byte for byte in inputs/; `ebm diagnose` repeats the run from them, claims the
    vane lag injected into the simulation (tau within 25 %) and writes diagnosis.json, its figure and the
    augmented model; a second diagnose needs --force."""


    from ebm.io import load_model

    sim = tmp_path / "sim"
    assert main(["simulate", "--maneuvers", "5", "--seed", "3", "--effect", "vane-lag:tau=0.08", "--out", str(sim),
                 "--quiet"]) == 0
    res = tmp_path / "res"
    # the lag makes the lateral maneuvers' vane innovations fail the health check: those are left out of the
    # model (exit status 1), and the diagnosis still uses them
    assert main(["run", "--aircraft", str(sim / "aircraft.json"), str(sim / "logs"), "--out", str(res),
                 "--holdout", "05-stall-1", "--no-figures", "--no-diagnose", "--quiet"]) in (0, 1)
    for log in (sim / "logs").glob("*.csv"):
        assert (res / "inputs" / "logs" / log.name).read_bytes() == log.read_bytes()
    capsys.readouterr()
    assert main(["diagnose", str(res), "--hypotheses", "vane-lag", "engine-gyro"]) == 0
    out = capsys.readouterr().out
    d = json.loads((res / "diagnosis.json").read_text())
    assert d["claimed"] == ["vane-lag"], out
    top = d["findings"][0]
    assert top["effect"] == "vane-lag" and top["rank"] == 1 and top["held_out_maneuvers"] == ["05-stall-1"]
    assert abs(top["parameters"]["tau"]["value"] - 0.08) < 0.02 and top["improvement"] >= 0.3
    assert (res / "figures" / "diagnosis-vane-lag.png").exists()
    assert load_model(res / top["augmented_model"]).fits
    assert "vane-lag" in out and "CLAIMED" in out
    assert main(["diagnose", str(res)]) == 1
    assert "--force" in capsys.readouterr().err


def test_diagnose_refuses_a_folder_that_is_not_a_results_folder(tmp_path, capsys):
    """No run.json: one line that names the file and says what to do; a missing folder is a usage error."""
    (tmp_path / "res").mkdir()
    assert main(["diagnose", str(tmp_path / "res")]) == 1
    err = capsys.readouterr().err
    assert "run.json" in err and "ebm run" in err
    with pytest.raises(SystemExit) as e:
        main(["diagnose", str(tmp_path / "nope")])
    assert e.value.code == 2
    with pytest.raises(SystemExit):
        main(["diagnose", str(tmp_path / "res"), "--hypotheses", "gremlins"])
    assert "gremlins" in capsys.readouterr().err


@pytest.mark.slow
def test_diagnose_finds_an_unlogged_airbrake_and_keeps_its_schedule(tmp_path, capsys):
    """An airbrake no channel records (the spoiler effect, open 5-9 s and 17-21 s of each maneuver): `ebm
    diagnose` claims step-input with dCL, dCD, dCm within 25 %, keeps each maneuver's inferred deployments
    in diagnosis.json, and the augmented folder holds the logs with the `step_input` channel its model
    fits (equal to the kept schedule)."""
    from ebm.hypotheses import _indicator
    from ebm.io import load_model

    sim = tmp_path / "sim"
    assert main(["simulate", "--seed", "0", "--effect", "spoiler", "--out", str(sim), "--quiet"]) == 0
    res = tmp_path / "res"
    assert main(["run", "--aircraft", str(sim / "aircraft.json"), str(sim / "logs"), "--out", str(res),
                 "--holdout", "05-stall-1", "--no-figures", "--no-diagnose", "--quiet"]) in (0, 1)
    assert main(["diagnose", str(res), "--hypotheses", "step-input", "ixz-error"]) == 0
    d = json.loads((res / "diagnosis.json").read_text())
    assert d["claimed"][0] == "step-input"
    top = d["findings"][0]
    for name, value in (("dCL", -0.12), ("dCD", 0.04), ("dCm", -0.015)):
        assert abs(top["parameters"][name]["value"] - value) < 0.25 * abs(value), top["parameters"]
    schedule = top["setup"]["schedule"]
    assert top["dof"] == 3 + 4 * sum(len(w) for n, w in schedule.items() if n in top["fit_maneuvers"])
    assert len(schedule["01-elevator-pumping"]) >= 2 and "05-stall-1" in schedule
    logs = sorted((res / "augmented" / "step-input" / "logs").glob("*.csv"))
    assert len(logs) == len(list((sim / "logs").glob("*.csv")))
    aircraft = load_aircraft(res / "inputs" / "aircraft.json")
    m = read_maneuver_log(logs[0], aircraft.controls)
    assert np.array_equal(m["step_input"], _indicator(m.t, schedule.get(m.name, ())))
    model = load_model(res / top["augmented_model"])
    assert any(t.term.name == "step_input" for f in model.fits.values() for t in f.terms)
    assert (res / "figures" / "diagnosis-step-input.png").exists()
