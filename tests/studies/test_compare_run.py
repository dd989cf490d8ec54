"""vsgen compare end to end: a small comparison runs, writes its table, resumes and extends."""
from __future__ import annotations

import csv
import json

import pytest

from vsgen.studies.compare import MARKDOWN_FILE, compare_main, run_comparison
from vsgen.studies.compare_spec import build_comparison

pytestmark = pytest.mark.integration

LAWS = ("adaptive", "transpose_frozen")


def _lines(folder):
    return (folder / "results.jsonl").read_text().splitlines()


def test_small_comparison_end_to_end_resumes_and_extends(tmp_path, capsys):
    out = tmp_path / "cmp"
    args = ["S1", "--laws", ",".join(LAWS), "--runs", "3", "--T", "0.3", "--workers", "1",
            "--out", str(out), "--no-progress"]
    assert compare_main(args) == 0
    printed = capsys.readouterr().out
    assert "6/6 runs" in printed and "On S1 the best law is" in printed
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert len(rows) == 6 and {r["law"] for r in rows} == set(LAWS)
    by_draw: dict[str, set[str]] = {}
    for line in _lines(out):
        rec = json.loads(line)
        by_draw.setdefault(rec["draw"], set()).add(json.dumps([rec["seed"], rec["values"]]))
    assert all(len(v) == 1 for v in by_draw.values()) and len(by_draw) == 3   # paired draws
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] and summary["u_max"] == 1.0 and summary["runs_found"] == 6
    text = (out / MARKDOWN_FILE).read_text()
    assert "controller.u_max = 1 rad/s for every law" in text and "| `adaptive` |" in text
    assert (out / "compare_S1.png").stat().st_size > 1000
    # the same command again: nothing is run twice
    assert compare_main(args) == 0 and len(_lines(out)) == 6
    # more draws: only the new ones run, the first three are kept
    cmp_ = build_comparison(["S1"], LAWS, 4, overrides={"integrator.T": 0.3})
    res = run_comparison(cmp_, out, workers=1, progress=False, use_dask=False)
    assert res.new_runs == 2 and len(_lines(out)) == 8 and res.complete
    # a different budget in the same folder is refused before any run
    assert compare_main([*args, "--u-max", "0.5"]) == 2
    assert "u_max" in capsys.readouterr().err and len(_lines(out)) == 8


def test_sigterm_keeps_finished_runs_and_marks_the_summary_incomplete(tmp_path):
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "vsgen", "compare", "S1", "--laws", ",".join(LAWS), "--runs", "20",
           "--T", "1.0", "--workers", "1", "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "results.jsonl").is_file() and _lines(out):
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the comparison ended (or never journaled a run) before SIGTERM"
    proc.send_signal(signal.SIGTERM)            # 39 runs left: seconds of work
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 143, err
    assert "terminated (SIGTERM)" in err
    kept = len(_lines(out))
    summary = json.loads((out / "summary.json").read_text())
    assert 1 <= kept < 40 and summary["complete"] is False and summary["runs_found"] == kept
    assert "INCOMPLETE" in (out / MARKDOWN_FILE).read_text()



def _quick_run(task):
    return {"index": task["index"]}


def test_sigterm_while_fetching_a_dask_result_stops_and_never_records_the_run_as_failed(
        monkeypatch):
    """SIGTERM while the main thread fetches a finished run's result: the handler's exception
    must stop the campaign, not be taken for the run's own failure (which would put a false
    error row in the journal and go on: the run was seen with exit code 0 in CI)."""
    pytest.importorskip("distributed")
    import os
    import signal
    import time

    from distributed import Client, Future, LocalCluster

    from vsgen.studies.interrupts import Terminated, interrupts
    from vsgen.studies.sweep_exec import DaskRunner
    fetch = Future.result

    def signalled_fetch(self, *a, **k):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)               # the handler runs here, in the middle of the fetch
        return fetch(self, *a, **k)

    failures: list[int] = []
    with interrupts(), LocalCluster(n_workers=1, processes=False, dashboard_address=":0") \
            as cluster, Client(cluster) as client:
        runner = DaskRunner(client, "local")
        monkeypatch.setattr(Future, "result", signalled_fetch)
        with pytest.raises(Terminated):
            for _ in runner.results([(0, {"index": 0})], _quick_run,
                                    lambda i, why: failures.append(i) or {}):
                pass
        monkeypatch.undo()
    assert failures == []
