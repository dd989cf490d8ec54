"""Sweeps under faults: a worker killed in the middle of a run is retried or recorded as an
error with the reason, never lost or duplicated; a killed campaign resumes and completes; the
process-pool fallback works without Dask and ``--scheduler`` then says what to install."""
from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import faulty_tasks
import pytest

from vsgen.studies import sweep_exec
from vsgen.studies.sweep import run_campaign, sweep_main
from vsgen.studies.sweep_run import run_one
from vsgen.studies.sweep_spec import build_campaign

RUNS = 5


def journal(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines()]


def check_faulty_campaign(out: Path, faults: Path, reason: str) -> None:
    recs = journal(out)
    assert sorted(r["index"] for r in recs) == list(range(RUNS))   # none lost, none twice
    by = {r["index"]: r for r in recs}
    poison, once = by[faulty_tasks.POISON], by[faulty_tasks.ONCE]
    assert poison["status"] == "error" and reason in poison["error"], poison
    assert once["status"] != "error", once                          # retried, then finished
    # retried: 2 attempts, or more if a worker died holding its result before it was fetched
    assert faulty_tasks.attempts(faults, faulty_tasks.ONCE) >= 2
    clean = run_one(build_campaign("S1", RUNS, 1, T=0.3).task(faulty_tasks.ONCE))
    assert once["rms_final"] == pytest.approx(clean["rms_final"], rel=1e-12)
    assert all(r["status"] != "error" for i, r in by.items() if i != faulty_tasks.POISON)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and summary["status_counts"]["error"] == 1


@pytest.mark.integration
def test_process_pool_survives_a_killed_worker(tmp_path, monkeypatch):
    faults = tmp_path / "faults"
    faults.mkdir()
    monkeypatch.setenv("VSGEN_FAULT_DIR", str(faults))
    out = tmp_path / "c"
    res = run_campaign(build_campaign("S1", RUNS, 1, T=0.3), out, workers=2, progress=False,
                       use_dask=False, task=faulty_tasks.faulty)
    assert res.complete
    check_faulty_campaign(out, faults, "worker process died 3 times")
    # the poison run was tried MAX_ATTEMPTS times; it never blamed its neighbours. A pool that
    # breaks blames every run in flight, and one may not have started yet: ONCE's single death
    # can count for POISON without leaving its attempt file
    tried = faulty_tasks.attempts(faults, faulty_tasks.POISON)
    assert sweep_exec.MAX_ATTEMPTS - 1 <= tried <= sweep_exec.MAX_ATTEMPTS
    assert json.loads((out / "summary.json").read_text())["executor"] == "processes"


@pytest.mark.integration
def test_dask_worker_killed_mid_run_is_retried_or_recorded(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import cloudpickle
    import dask
    from distributed import LocalCluster
    faults = tmp_path / "faults"
    faults.mkdir()
    monkeypatch.setenv("VSGEN_FAULT_DIR", str(faults))
    cloudpickle.register_pickle_by_value(faulty_tasks)   # the workers need not import it
    try:
        # the product's local-cluster setting: a death blames only the run being executed
        config = {**sweep_exec.LOCAL_DASK_CONFIG, "distributed.scheduler.allowed-failures": 1}
        with dask.config.set(config), \
                LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                             host="127.0.0.1", dashboard_address=":0",
                             silence_logs=logging.CRITICAL) as cluster:
            out = tmp_path / "c"
            res = run_campaign(build_campaign("S1", RUNS, 1, T=0.3), out,
                               scheduler=cluster.scheduler_address, progress=False,
                               task=faulty_tasks.faulty)
    finally:
        cloudpickle.unregister_pickle_by_value(faulty_tasks)
    assert res.complete
    check_faulty_campaign(out, faults, "KilledWorker")


@pytest.mark.integration
def test_the_local_cluster_gives_each_worker_only_the_run_it_executes():
    """Dask blames a worker's death on every task it holds, queued ones too (seen in CI: a
    run killed once was failed after a neighbour killed the worker it was queued on)."""
    pytest.importorskip("distributed")
    with sweep_exec.open_runner(workers=1) as runner:
        saturation = runner.client.run_on_scheduler(lambda dask_scheduler:
                                                    dask_scheduler.WORKER_SATURATION)
    assert saturation == 1.0


def _index(task):
    return {"index": task["index"]}


@pytest.mark.integration
def test_a_taken_dask_result_is_released_so_a_dying_worker_cannot_make_it_rerun():
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=1, processes=False, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        runs = sweep_exec.DaskRunner(client, "local").results(
            [(i, {"index": i}) for i in range(3)], _index, lambda i, why: {})
        assert sorted(next(runs)[0] for _ in range(3)) == [0, 1, 2]   # the generator still open
        held = 3
        for _ in range(100):
            held = client.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks))
            if held == 0:
                break
            time.sleep(0.05)
        runs.close()
    assert held == 0


NO_DASK = ("import sys; sys.modules['distributed'] = None; sys.modules['dask'] = None; "
           "from vsgen.cli import main; sys.exit(main(sys.argv[1:]))")


@pytest.mark.integration
def test_killed_campaign_on_processes_resumes_and_completes(tmp_path):
    out = tmp_path / "k"
    args = ["sweep", "S1", "--T", "1.0", "--seed", "3", "--runs", "16", "--workers", "1",
            "--no-progress", "--out", str(out)]
    hide = tmp_path / "hide"                       # `python -m vsgen` with Dask unimportable
    (hide / "distributed").mkdir(parents=True)
    (hide / "distributed" / "__init__.py").write_text("raise ImportError('hidden by the test')\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(hide), *filter(None, [os.environ.get("PYTHONPATH")])]))
    proc = subprocess.Popen([sys.executable, "-m", "vsgen", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True, env=env)
    lines = out / "results.jsonl"
    running = False
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if lines.exists() and lines.read_bytes().count(b"\n") >= 2:
                break
            time.sleep(0.05)
    finally:
        running = proc.poll() is None
        if running:
            os.killpg(proc.pid, signal.SIGKILL)     # the campaign and its workers
        proc.wait()
    assert running, "the campaign ended (or never journaled 2 runs) before it could be killed"
    before = journal(out)
    assert 2 <= len(before) < 16                    # 14 runs left: seconds of work
    done = subprocess.run([sys.executable, "-c", NO_DASK, *args], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    after = journal(out)
    assert after[:len(before)] == before
    assert sorted(r["index"] for r in after) == list(range(16))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and summary["executor"] == "processes"


def test_scheduler_without_dask_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)
    out = tmp_path / "s"
    rc = sweep_main(["S1", "--runs", "2", "--T", "0.3", "--scheduler", "tcp://127.0.0.1:1",
                     "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--scheduler" in err and "vsgen[sweep]" in err and "not installed" in err
    assert not out.exists()


def test_without_dask_the_runner_is_the_process_pool(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    assert not sweep_exec.have_dask()
    with sweep_exec.open_runner(workers=2) as runner:
        assert isinstance(runner, sweep_exec.ProcessRunner) and runner.workers == 2
