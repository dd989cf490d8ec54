"""Sweeps under faults: a worker killed in the middle of a run is retried or recorded as an
error with the reason, never lost or duplicated; a killed campaign resumes and completes; the
process-pool fallback works without Dask and ``--scheduler`` then says what to install."""
from __future__ import annotations

import json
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


def check_faulty_campaign(out: Path, faults: Path, reason: str, neighbours_safe: bool) -> None:
    """Every run once; the poison run an error with ``reason``; the run killed once retried.

    ``neighbours_safe``: no other run may be blamed (the process pool's promise). Dask counts a
    death against every run its worker held: normally only the one executed (the local
    cluster submits one run a worker thread), but while a killed worker restarts the other may
    hold two, so a neighbour can end as an error, recorded with the same reason."""
    recs = journal(out)
    assert sorted(r["index"] for r in recs) == list(range(RUNS))   # none lost, none twice
    by = {r["index"]: r for r in recs}
    poison = by[faulty_tasks.POISON]
    assert poison["status"] == "error" and reason in poison["error"], poison
    if by[faulty_tasks.ONCE]["status"] != "error":   # killed once, then retried: 2 attempts,
        assert faulty_tasks.attempts(faults, faulty_tasks.ONCE) >= 2   # more if recomputed
    campaign = build_campaign("S1", RUNS, 1, T=0.3)
    errors = [i for i, r in by.items() if r["status"] == "error"]
    for i, r in by.items():
        if r["status"] == "error":
            assert reason in r["error"], r                                   # recorded, why
        else:                                                                # the true result
            assert r["rms_final"] == pytest.approx(run_one(campaign.task(i))["rms_final"],
                                                   rel=1e-12)
    if neighbours_safe:
        assert errors == [faulty_tasks.POISON]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and summary["status_counts"]["error"] == len(errors)


@pytest.mark.integration
def test_process_pool_survives_a_killed_worker(tmp_path, monkeypatch):
    faults = tmp_path / "faults"
    faults.mkdir()
    monkeypatch.setenv("VSGEN_FAULT_DIR", str(faults))
    out = tmp_path / "c"
    res = run_campaign(build_campaign("S1", RUNS, 1, T=0.3), out, workers=2, progress=False,
                       use_dask=False, task=faulty_tasks.faulty)
    assert res.complete
    check_faulty_campaign(out, faults, "worker process died 3 times", neighbours_safe=True)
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
    faults = tmp_path / "faults"
    faults.mkdir()
    monkeypatch.setenv("VSGEN_FAULT_DIR", str(faults))
    cloudpickle.register_pickle_by_value(faulty_tasks)   # the workers need not import it
    try:
        # the campaign's own local cluster, one retry: a death blames only the run executed
        with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
            out = tmp_path / "c"
            res = run_campaign(build_campaign("S1", RUNS, 1, T=0.3), out, workers=2,
                               progress=False, task=faulty_tasks.faulty)
    finally:
        cloudpickle.unregister_pickle_by_value(faulty_tasks)
    assert res.complete
    assert json.loads((out / "summary.json").read_text())["executor"] == "local"
    check_faulty_campaign(out, faults, "KilledWorker", neighbours_safe=False)


@pytest.mark.integration
def test_the_local_cluster_holds_no_more_runs_than_worker_threads(monkeypatch):
    """Dask blames a worker's death on every task it holds, queued ones too (seen in CI: a
    run killed once was failed after a neighbour killed the worker it was queued on)."""
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster
    with sweep_exec.open_runner(workers=1) as runner:
        assert isinstance(runner, sweep_exec.DaskRunner) and runner.window == 1
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        submit, made, most = client.submit, [], [0]

        def counted(*a, **k):       # runs not finished yet, with the one being submitted
            most[0] = max(most[0], 1 + sum(not f.done() for f in made))
            made.append(submit(*a, **k))
            return made[-1]

        monkeypatch.setattr(client, "submit", counted)
        got = [i for i, _ in sweep_exec.DaskRunner(client, "local", window=2).results(
            [(i, {"index": i}) for i in range(7)], _index, lambda i, why: {})]
    assert sorted(got) == list(range(7)) and len(made) == 7 and most[0] == 2


@pytest.mark.integration
def test_an_interrupted_campaign_does_not_wait_for_the_runs_in_flight():
    """Worker processes ignore Ctrl-C and never see a SIGTERM sent to the campaign alone:
    they are terminated, not waited for (a run may last far longer than a grace period)."""
    import multiprocessing
    import threading

    from vsgen.studies.interrupts import Terminated, interrupts
    timer = threading.Timer(3.0, os.kill, (os.getpid(), signal.SIGTERM))
    t0 = time.monotonic()
    with pytest.raises(Terminated), interrupts(), \
            sweep_exec.open_runner(workers=1, use_dask=False) as runner:
        timer.start()
        list(runner.results([(0, {"index": 0})], faulty_tasks.hangs, lambda i, why: {}))
    timer.cancel()
    assert time.monotonic() - t0 < 60 and not multiprocessing.active_children()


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
