"""vsgen sweep: local and loopback-cluster campaigns, resume, bad input before any run, failing runs."""
from __future__ import annotations

import csv
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vsgen.runtime.sim.monitors import STATUSES

pytest.importorskip("distributed")
from distributed import LocalCluster

from vsgen.studies import sweep_run
from vsgen.studies.sweep import sweep_main
from vsgen.studies.sweep_figures import FIGURES, wilson
from vsgen.studies.sweep_run import Journal, run_one
from vsgen.studies.sweep_spec import SweepError, build_campaign, load_sweep_file, parse_dist, row_seed

BASE = ["S1", "--T", "0.3", "--seed", "1", "--no-progress"]
RESULT_COLS = ("run", "seed", "status", "t_1px", "rms_final", "pred_rms_final", "max_abs_u",
               "events", "error")


def rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def journal_lines(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def cluster():
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0", silence_logs=logging.ERROR) as c:
        yield c


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    assert sweep_main([*BASE, "--runs", "6", "--workers", "2", "--out", str(out)]) == 0
    return out


# ---------------------------------------------------------------- campaigns
@pytest.mark.integration
def test_local_campaign_writes_table_spec_and_figures(local_run):
    table = rows(local_run)
    assert [r["run"] for r in table] == [str(i) for i in range(6)]
    for col in RESULT_COLS + ("start.q0.0", "estimate.R_c_angle_deg", "estimate.fku_scale"):
        assert col in table[0]
    assert all(r["status"] in STATUSES for r in table)
    spec = json.loads((local_run / "campaign.json").read_text())
    assert spec["seed"] == 1 and spec["runs"] == 6 and spec["backend"] == "c" and spec["T"] == 0.3
    assert spec["distributions"]["estimate.R_c_angle_deg"] == "uniform(0.0, 60.0)"
    assert spec["default_campaign"] is True
    for f in FIGURES:
        assert (local_run / f).stat().st_size > 1000
    summ = json.loads((local_run / "summary.json").read_text())
    assert summ["runs"] == 6 and summ["complete"] is True
    assert len(journal_lines(local_run)) == 6
    assert (local_run / "results.parquet").exists() == sweep_run.have_parquet()
    if sweep_run.have_parquet():
        import pyarrow.parquet as pq
        assert pq.read_table(local_run / "results.parquet").num_rows == 6


@pytest.mark.integration
def test_a_run_is_reproducible_from_its_row(local_run):
    rec = journal_lines(local_run)[0]
    c = build_campaign("S1", 6, 1, T=0.3)
    row = c.rows[rec["index"]]
    assert row["seed"] == rec["seed"] == row_seed(1, rec["index"])
    again = run_one(c.task(rec["index"]))
    assert again["status"] == rec["status"]
    assert again["rms_final"] == pytest.approx(rec["rms_final"], rel=1e-12)


@pytest.mark.integration
def test_same_campaign_on_a_loopback_cluster(cluster, local_run, tmp_path):
    out = tmp_path / "remote"
    rc = sweep_main([*BASE, "--runs", "6", "--scheduler", cluster.scheduler_address,
                     "--out", str(out)])
    assert rc == 0
    a, b = rows(local_run), rows(out)
    assert [r["run"] for r in b] == [str(i) for i in range(6)]
    for ra, rb in zip(a, b, strict=False):
        assert ra["seed"] == rb["seed"] and ra["status"] == rb["status"]
        assert float(ra["rms_final"]) == pytest.approx(float(rb["rms_final"]), rel=1e-12)
    assert json.loads((out / "summary.json").read_text())["scheduler"] == cluster.scheduler_address


# ---------------------------------------------------------------- resume
@pytest.mark.integration
def test_resume_extends_without_repeating(cluster, tmp_path):
    out = tmp_path / "c"
    args = [*BASE, "--scheduler", cluster.scheduler_address, "--out", str(out)]
    assert sweep_main([*args, "--runs", "3"]) == 0
    first = (out / "results.jsonl").read_bytes()
    assert sweep_main([*args, "--runs", "6"]) == 0
    assert (out / "results.jsonl").read_bytes().startswith(first)
    idx = [r["index"] for r in journal_lines(out)]
    assert sorted(idx) == list(range(6)) and len(idx) == 6
    assert [r["run"] for r in rows(out)] == [str(i) for i in range(6)]
    assert sweep_main([*args, "--runs", "6"]) == 0  # nothing left: no run is repeated
    assert len(journal_lines(out)) == 6


@pytest.mark.integration
def test_torn_last_line_is_ignored_on_resume(cluster, tmp_path):
    out = tmp_path / "c"
    args = [*BASE, "--scheduler", cluster.scheduler_address, "--out", str(out)]
    assert sweep_main([*args, "--runs", "2"]) == 0
    with open(out / "results.jsonl", "ab") as fh:
        fh.write(b'{"index": 2, "seed": 12')
    assert sweep_main([*args, "--runs", "3"]) == 0
    recs = journal_lines(out)  # every line parses: the torn one was cut off
    assert sorted(r["index"] for r in recs) == [0, 1, 2]


@pytest.mark.integration
def test_killed_campaign_continues_where_it_stopped(cluster, tmp_path):
    out = tmp_path / "k"
    cmd = [sys.executable, "-m", "vsgen.cli", "sweep", "S1", "--T", "1.0", "--seed", "3",
           "--runs", "20", "--workers", "1", "--no-progress", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    journal = out / "results.jsonl"
    running = False
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.exists() and journal.read_bytes().count(b"\n") >= 2:
                break
            time.sleep(0.05)
    finally:
        running = proc.poll() is None
        if running:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert running, "the campaign ended (or never journaled 2 runs) before it could be killed"
    before = journal_lines(out)
    assert 2 <= len(before) < 20  # killed mid-way (18 runs left, several seconds of work)
    rc = sweep_main(["S1", "--T", "1.0", "--seed", "3", "--runs", "20", "--no-progress",
                     "--scheduler", cluster.scheduler_address, "--out", str(out)])
    assert rc == 0
    after = journal_lines(out)
    assert after[:len(before)] == before
    assert sorted(r["index"] for r in after) == list(range(20))


@pytest.mark.integration
def test_a_different_spec_in_the_same_folder_is_refused(local_run, capsys):
    before = (local_run / "results.jsonl").read_bytes()
    assert sweep_main([*BASE[:-3], "--seed", "2", "--runs", "6", "--out", str(local_run)]) == 2
    assert "different campaign" in capsys.readouterr().err
    assert sweep_main([*BASE, "--runs", "6", "--vary", "controller.k=loguniform(1e-5,1e-4)",
                       "--out", str(local_run)]) == 2
    assert "distributions" in capsys.readouterr().err
    assert (local_run / "results.jsonl").read_bytes() == before


# ---------------------------------------------------------------- bad input
@pytest.mark.integration
@pytest.mark.parametrize("extra, names", [
    (["--vary", "estimate.bogus=uniform(0,1)"], ["estimate.bogus", "unknown key"]),
    (["--vary", "camera.fku=uniform(-100,800)"], ["camera.fku", "run ", "positive"]),
    (["--vary", "estimate.fku_scale=normal(1,2)"], ["estimate.fku_scale", "run "]),
    (["--vary", "controller.k=loguniform(-1,1)"], ["controller.k", "0 < low"]),
    (["--vary", "controller.k=gauss(0,1)"], ["controller.k", "unknown distribution"]),
    (["--vary", "start.q0.9=uniform(0,1)"], ["start.q0.9", "out of range"]),
    (["--scheduler", "tcp://127.0.0.1:1", "--timeout", "1"], ["scheduler", "127.0.0.1:1"]),
])
def test_bad_input_fails_before_any_run(tmp_path, capsys, extra, names):
    out = tmp_path / "bad"
    assert sweep_main([*BASE, "--runs", "20", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    for n in names:
        assert n in err
    assert not out.exists()


@pytest.mark.integration
def test_a_failing_run_is_recorded_and_the_campaign_goes_on(tmp_path, monkeypatch):
    real = sweep_run._sim.simulate

    def fake(s, backend="c", controller=None, progress=False, **kw):
        if s.controller.k > 1.5e-4:
            raise RuntimeError("boom in the simulator")
        return real(s, backend=backend, controller=controller, progress=progress, **kw)
    monkeypatch.setattr(sweep_run._sim, "simulate", fake)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                      dashboard_address=":0", silence_logs=logging.ERROR) as c:
        out = tmp_path / "f"
        rc = sweep_main([*BASE, "--runs", "6", "--vary", "controller.k=choice(1e-4, 2e-4)",
                         "--scheduler", c.scheduler_address, "--out", str(out)])
    assert rc == 0
    table = rows(out)
    assert len(table) == 6
    bad = [r for r in table if float(r["controller.k"]) == 2e-4]
    good = [r for r in table if float(r["controller.k"]) == 1e-4]
    assert bad and good
    assert all(r["status"] == "error" and "boom in the simulator" in r["error"] for r in bad)
    assert all(r["status"] != "error" and r["error"] == "" for r in good)
    summ = json.loads((out / "summary.json").read_text())
    assert summ["status_counts"]["error"] == len(bad)


# ---------------------------------------------------------------- pieces
def test_distributions_and_rows():
    assert parse_dist("f", "uniform(0, 60)").text() == "uniform(0.0, 60.0)"
    assert parse_dist("f", "choice(a, 'b c', 3)").args == ("a", "b c", 3)
    assert parse_dist("f", {"dist": "normal", "args": [0.25, 0.1]}).kind == "normal"
    assert parse_dist("f", "1e-4").args == (1e-4,)
    assert parse_dist("f", "[1, 1, 0]").args == ([1, 1, 0],)
    for bad in ("uniform(2, 1)", "normal(0, -1)", "randint(0.5, 2)", "choice()", "uniform(1)"):
        with pytest.raises(SweepError) as ei:
            parse_dist("x.y", bad)
        assert ei.value.field == "x.y"
    small = build_campaign("S1", 3, 5, {"start.q0.5": "normal(0.53, 0.01)",
                                        "controller.k": "loguniform(1e-5, 1e-4)"})
    big = build_campaign("S1", 6, 5, {"start.q0.5": "normal(0.53, 0.01)",
                                      "controller.k": "loguniform(1e-5, 1e-4)"})
    assert small.rows == big.rows[:3]  # a row does not depend on the number of runs
    assert all(1e-5 <= r["values"]["controller.k"] <= 1e-4 for r in big.rows)
    assert small.identity() == big.identity()
    lo, hi = wilson(3, 3)
    assert hi == 1.0 and 0 < lo < 1


def test_sweep_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('scenario = "S2"\nruns = 4\nseed = 9\n[vary]\n'
                 '"estimate.R_c_angle_deg" = "uniform(0, 30)"\n'
                 'controller.k = {dist = "choice", args = [1e-4, 2e-4]}\n')
    d = load_sweep_file(f)
    assert d["scenario"] == "S2" and set(d["vary"]) == {"estimate.R_c_angle_deg", "controller.k"}
    c = build_campaign(d["scenario"], d["runs"], d["seed"], d["vary"])
    assert c.configuration == "fixed_camera" and len(c.rows) == 4
    f.write_text('scenario = "S1"\nrunz = 4\n')
    with pytest.raises(SweepError, match="runz"):
        load_sweep_file(f)


def test_journal_cuts_a_torn_line(tmp_path):
    j = Journal(tmp_path / "r.jsonl")
    j.append({"index": 0, "seed": 1})
    j.append({"index": 1, "seed": 2})
    j.close()
    with open(tmp_path / "r.jsonl", "ab") as fh:
        fh.write(b'{"index": 2, "se')
    j2 = Journal(tmp_path / "r.jsonl")
    assert sorted(j2.read()) == [0, 1] and j2.torn
    j2.append({"index": 2, "seed": 3})
    j2.close()
    assert sorted(Journal(tmp_path / "r.jsonl").read()) == [0, 1, 2]
