"""vsgen report --quick: report.md with every section, every linked file present, atomic folder."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pytestmark = pytest.mark.e2e

from vsgen.studies.report import SECTIONS, report_main  # noqa: E402


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "rep"
    rc = report_main(["--quick", "--out", str(out), "--workers", "2"])
    return rc, out


def test_quick_report_has_every_section_and_its_files(report):
    rc, out = report
    assert rc == 0
    md = (out / "report.md").read_text(encoding="utf-8")
    for title in SECTIONS:
        assert f"\n## {title}\n" in md
    assert "This section failed" not in md
    links = re.findall(r"\]\(([^)]+)\)", md)
    figures = [ln for ln in links if ln.endswith(".png")]
    assert len(figures) >= 8
    for ln in links:
        assert (out / ln).is_file() and (out / ln).stat().st_size > 0, ln
    assert not Path(str(out) + ".partial").exists()


def test_quick_report_content_is_measured(report):
    _, out = report
    md = (out / "report.md").read_text(encoding="utf-8")

    def sec(i):
        return md.split(f"## {SECTIONS[i]}")[1].split("\n## ")[0]

    assert "fails (erratum" in sec(1) and "erratum 8" in sec(0)
    for law in ("adaptive law", "IBVS, true calibration", "IBVS, wrong calibration",
                "transpose law, Θ̂ frozen"):
        assert sec(2).count(law) == 2  # S1 and S2
    for claim in ("‖e(t)‖ → 0", "‖Θ̃(t)‖ → 0", "PE (50)", "PE (51)", "V non-increasing"):
        assert claim in sec(3)
    claims = sec(3).split("### 4.1")[0]
    assert "| holds |" not in claims and "not shown" in claims     # limit claims over [0, T]
    assert "### 4.5 What adaptation buys" in sec(3) and sec(3).count("- S") >= 2
    assert "119 of 120" in sec(4)  # Θ is identifiable only up to scale
    assert (out / "montecarlo" / "results.csv").read_text().count("\n") == 5  # header + 4 runs


def test_a_foreign_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "keep.txt").write_text("not a report")
    assert report_main(["--quick", "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "not a report"
