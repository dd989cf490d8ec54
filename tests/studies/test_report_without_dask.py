"""`vsgen report` on the README's first install (no extras): with Dask hidden, the Monte Carlo
section runs on local worker processes and no section fails."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

NO_DASK = ("import sys; sys.modules['distributed'] = None; sys.modules['dask'] = None; "
           "from vsgen.cli import main; sys.exit(main(sys.argv[1:]))")


@pytest.mark.e2e
def test_quick_report_without_dask_has_no_failed_section(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    done = subprocess.run([sys.executable, "-c", NO_DASK, "report", "--quick", "--out", str(out),
                           "--workers", "2"], capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stderr[-4000:]
    md = (out / "report.md").read_text()
    assert "Failed sections" not in md and "failed" not in done.stdout
    assert "## 6. Monte Carlo summary" in md and "runs/min" in md
    summary = json.loads((out / "montecarlo" / "summary.json").read_text())
    assert summary["complete"] is True and summary["executor"] == "processes"
    assert summary["runs"] == 4


def test_report_scheduler_without_dask_is_refused_first(tmp_path: Path, monkeypatch, capsys) -> None:
    from vsgen.studies.report import report_main
    monkeypatch.setitem(sys.modules, "distributed", None)
    out = tmp_path / "rep"
    assert report_main(["--quick", "--out", str(out), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert "vsgen[sweep]" in err and "--scheduler" in err
    assert not out.exists()
