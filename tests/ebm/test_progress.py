"""Progress of long work (ebm.progress): the callback protocol the pipeline follows, and how it is shown."""
from __future__ import annotations

import io

from ebm.progress import Progress, nested


def test_plain_lines_when_not_a_terminal_and_nothing_when_quiet():
    out = io.StringIO()
    p = Progress(out)  # a StringIO is not a terminal
    p("estimate", "01-a", 0, 2)
    p("estimate", "02-b", 1, 2)
    nested(p, "vane-lag: ")("validate", "01-a", 0, 1)
    lines = [line.split() for line in out.getvalue().splitlines()]
    assert [line[:3] for line in lines] == [["estimate", "1/2", "01-a"], ["estimate", "2/2", "02-b"],
                                            ["vane-lag:", "validate", "1/1"]]
    quiet = io.StringIO()
    q = Progress(quiet, quiet=True)
    q("estimate", "01-a", 0, 2)
    q.close()
    assert quiet.getvalue() == ""
    assert nested(None, "x") is None


def test_a_bar_per_stage_on_a_terminal_left_complete():
    out = io.StringIO()
    with Progress(out, terminal=True) as p:
        for k, name in enumerate(("01-a", "02-b", "03-c")):
            p("estimate", name, k, 3)
        p("validate", "01-a", 0, 1)
    text = out.getvalue()
    assert "\r" in text
    finished = [seg for seg in text.replace("\n", "\r").split("\r") if seg.strip()]
    assert any(seg.startswith("estimate") and "3/3" in seg and "done" in seg for seg in finished), finished
    assert finished[-1].startswith("validate") and "1/1" in finished[-1]


def test_the_pipeline_reports_every_stage_of_every_maneuver_in_order():
    """run() calls progress(stage, maneuver, done, total): estimate, coefficients, model, validate, each with
    its count from 0 and the stage's total."""
    from ebm.flighttest import simulate_campaign
    from ebm.pipeline import run

    campaign = simulate_campaign(n_maneuvers=2, seed=1)
    calls = []
    run([m.log for m in campaign.maneuvers], campaign.aircraft, progress=lambda *a: calls.append(a))
    names = [m.log.name for m in campaign.maneuvers]
    want = ([("estimate", n, k, 2) for k, n in enumerate(names)] + [("coefficients", n, k, 2) for k, n in enumerate(names)]
            + [("model", "2 maneuvers", 0, 1)] + [("validate", n, k, 2) for k, n in enumerate(names)])
    assert calls == want


def test_diagnose_reports_its_hypotheses(default_run):
    """diagnose() reports each hypothesis of its first pass, counted over the library it was given."""
    from ebm.diagnosis import DiagnosisConfig, diagnose

    calls = []
    diagnose(default_run, DiagnosisConfig(hypotheses=("unlogged-input", "ixz-error")), progress=lambda *a: calls.append(a))
    assert calls[:2] == [("hypotheses", "unlogged-input", 0, 2), ("hypotheses", "ixz-error", 1, 2)]
