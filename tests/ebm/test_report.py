"""report.html (ebm.report, ebm.io.write_report): one self-contained page with every section, checked by
parsing it with the standard library's HTML parser against the run it reports."""
from __future__ import annotations

import base64
import json
from html.parser import HTMLParser

import numpy as np
import pytest


class _Page(HTMLParser):
    """The ids, images, links and table cells (by id) of a page."""

    def __init__(self):
        super().__init__()
        self.ids, self.images, self.links, self.cells, self.scripts = set(), [], [], {}, 0
        self._cell = None
        self._text = {}
        self._open: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
            self._open.append(a["id"])
            self._text[a["id"]] = []
        else:
            self._open.append(None)
        if tag == "img":
            self.images.append(a)
            self._open.pop()
        if tag in ("link", "script", "iframe"):
            self.scripts += 1
        if tag == "a" and "href" in a:
            self.links.append(a["href"])
        if tag == "td" and a.get("id", "").startswith("cell-"):
            self._cell = a["id"][5:]

    def handle_endtag(self, tag):
        if tag != "img" and self._open:
            self._open.pop()
        if tag == "td":
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self.cells[self._cell] = self.cells.get(self._cell, "") + data
        for i in self._open:
            if i is not None:
                self._text[i].append(data)

    def text(self, id_):
        return " ".join("".join(self._text.get(id_, [])).split())


@pytest.fixture(scope="module")
def report(default_run, tmp_path_factory):
    """The results folder of the default run with a (quick) diagnosis, and its report parsed."""
    from ebm.diagnosis import DiagnosisConfig, diagnose
    from ebm.io import write_diagnosis, write_report, write_run

    out = tmp_path_factory.mktemp("report")
    write_run(out, default_run)
    d = diagnose(default_run, DiagnosisConfig(hypotheses=("ixz-error", "unlogged-input")))
    write_diagnosis(out, d, default_run)
    path = write_report(out, default_run)
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return out, path, page, d


def test_every_section_is_there_and_nothing_is_fetched(report):
    out, path, page, _ = report
    assert {"summary", "subspaces", "figures", "coefficients", "validation", "diagnosis"} <= page.ids
    assert page.scripts == 0  # no scripts, stylesheets or frames to load
    assert all(h.startswith("#") for h in page.links), page.links  # links only within the page
    stems = sorted(p.stem for p in (out / "figures").glob("*.png"))
    assert len(page.images) == len(stems) >= 11
    for img in page.images:
        assert img["src"].startswith("data:image/png;base64,")
        png = base64.b64decode(img["src"].split(",", 1)[1])
        assert png.startswith(b"\x89PNG\r\n\x1a\n") and png == (out / "figures" / f"{img['alt']}.png").read_bytes()


def test_the_grid_holds_the_sample_counts(report, default_run):
    _, _, page, _ = report
    g = default_run.model.grid
    counts = np.asarray(default_run.counts.counts)
    for i in range(g.shape[0]):
        for j in range(g.shape[1]):
            assert int(page.cells[g.subspace_id(i, j)]) == counts[i, j]


def test_summary_coefficients_validation_and_diagnosis_carry_the_results(report, default_run):
    out, _, page, d = report
    summary = page.text("summary")
    for sh in default_run.smoothed:
        assert sh.name in summary
    assert "held out" in summary and default_run.aircraft.name in summary
    coefficients = json.loads((out / "coefficients.json").read_text())
    b4 = next(s for s in coefficients["subspaces"] if s["id"] == "B4")
    text = page.text("subspace-B4")
    assert "B4" in text and str(b4["samples"]) in text
    term = b4["coefficients"]["Cm"]["terms"][0]
    assert term["term"] in text and f"{term['value']:.4g}" in text
    validation = page.text("validation")
    first = default_run.validation[0]
    assert first.maneuver in validation and f"{first.channel('az').theil:.2g}" in validation
    diagnosis = page.text("diagnosis")
    for f in d.findings:
        assert f"finding-{f.effect}" in page.ids and f.effect in diagnosis
    assert ("No effect claimed" in diagnosis) == (not d.claimed)


def test_a_run_without_diagnosis_or_figures_says_so(default_run, tmp_path):
    from ebm.io import write_report, write_run

    write_run(tmp_path, default_run, figures=False)
    page = _Page()
    page.feed(write_report(tmp_path, default_run, diagnosed=False).read_text())
    assert "Not diagnosed" in page.text("diagnosis") and "no figures" in page.text("figures").lower()
    assert page.images == []


def test_the_noise_rows_give_a_bandwidth_factor_to_each_force_and_moment_process_only():
    """noise.json's process entries include u v w z (no bandwidth of their own): the page names X..N alone."""
    from ebm.report import _noise_rows

    entry = {"maneuver": "m1", "estimated": True, "channels": {}, "calibrations": {}, "excursions": [],
             "nll_start": 10.0, "nll_final": 4.0,
             "process": {"X_ddot": {"bandwidth_ratio": 1.5}, "M_ddot": {"bandwidth_ratio": 0.5},
                         "u": {"bandwidth_ratio": None}, "z": {"bandwidth_ratio": None}}}
    (row,) = _noise_rows({"maneuvers": [entry]})
    assert row["process"] == {"X_ddot": 1.5, "M_ddot": 0.5} and row["gain"] == 6.0
