"""Runs under faults: colliding names, file-system errors, logs that would not fit, signals,
degenerate inputs. Each fault ends with one line naming the path or field, and nothing
half-written outside ``.partial/``."""
from __future__ import annotations

import errno
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.io import output
from vsgen.runtime.io.output import PARTIAL_MARKER, RunFolder
from vsgen.runtime.io.simulate_cli import simulate_main
from vsgen.runtime.scenario import ScenarioError
from vsgen.runtime.sim import resources
from vsgen.runtime.sim.simulation import Simulation, simulate

QUICK = ["--T", "0.02", "--quiet", "--no-figures", "--backend", "numpy"]


def run_cli(argv):
    out, err = io.StringIO(), io.StringIO()
    rc = simulate_main(list(argv), stdout=out, stderr=err)
    return rc, out.getvalue(), err.getvalue()


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


# ------------------------------------------------------------------ unique names
def test_a_taken_name_moves_on_to_the_next_suffix(tmp_path):
    base = tmp_path / "S1-20260101-000000"
    with RunFolder(base, unique=True) as a:
        with RunFolder(base, unique=True) as b:        # started while a is running
            b.write_text("x.txt", "b")
        a.write_text("x.txt", "a")
    with RunFolder(base, unique=True) as c:            # a and b have finished
        c.write_text("x.txt", "c")
    assert (a.final_path.name, b.final_path.name, c.final_path.name) == \
        (base.name, base.name + "-2", base.name + "-3")
    assert [(p / "x.txt").read_text() for p in (a.final_path, b.final_path, c.final_path)] == \
        ["a", "b", "c"]


def test_an_explicit_out_is_not_renamed(tmp_path):
    out = tmp_path / "mine"
    with RunFolder(out, unique=False) as a:
        with pytest.raises(output.OutputError, match="or one is running"):
            RunFolder(out)
        a.write_text("x.txt", "a")
    assert (out / "x.txt").read_text() == "a" and tree(out.parent) == {"mine", "mine/x.txt"}


@pytest.mark.integration
def test_four_simultaneous_runs_get_four_folders(tmp_path):
    cmd = [sys.executable, "-m", "vsgen", "simulate", "S1", *QUICK]
    procs = [subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(4)]
    results = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0, 0], results
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 4 and not any(r.name.endswith(".partial") for r in runs)
    for r in runs:
        assert json.loads((r / "summary.json").read_text())["samples"] == 21
        assert not (r / PARTIAL_MARKER).exists()


# ------------------------------------------------------------------ file-system errors
def test_out_under_a_regular_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    rc, _, err = run_cli(["S1", *QUICK, "--out", str(f / "run")])
    assert rc == 2 and str(f) in one_line(err) and "not a folder" in err
    assert tree(tmp_path) == {"file"}


def test_read_only_output_folder(tmp_path, monkeypatch):
    # as root chmod does not stop writes: the file system's answer is simulated
    real = os.mkdir

    def mkdir(path, *a, **k):
        if str(path).startswith(str(tmp_path / "ro")):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real(path, *a, **k)
    (tmp_path / "ro").mkdir()
    monkeypatch.setattr(os, "mkdir", mkdir)
    rc, _, err = run_cli(["S1", *QUICK, "--out", str(tmp_path / "ro" / "run")])
    line = one_line(err)
    assert rc == 2 and "read-only file system" in line and str(tmp_path / "ro") in line
    assert tree(tmp_path) == {"ro"}


def test_permission_denied(tmp_path, monkeypatch):
    real = os.mkdir

    def mkdir(path, *a, **k):
        raise OSError(errno.EACCES, os.strerror(errno.EACCES), str(path))
    monkeypatch.setattr(os, "mkdir", mkdir)
    rc, _, err = run_cli(["S1", *QUICK, "--out", str(tmp_path / "run")])
    assert rc == 2 and "permission denied" in one_line(err)
    monkeypatch.setattr(os, "mkdir", real)
    assert tree(tmp_path) == set()


def test_disk_full_while_writing_keeps_a_marked_partial_folder(tmp_path, monkeypatch):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(output.np, "savez", full)
    out = tmp_path / "run"
    rc, _, err = run_cli(["S1", *QUICK, "--out", str(out)])
    line = one_line(err)
    assert rc == 2 and "no space left on device" in line and "trajectory.npz" in line
    assert tree(tmp_path) == {"run.partial", f"run.partial/{PARTIAL_MARKER}"}
    assert "No space left" in (tmp_path / "run.partial" / PARTIAL_MARKER).read_text()


# ------------------------------------------------------------------ resources up front
def test_a_huge_horizon_is_refused_before_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, _, err = run_cli(["S1", "--T", "1e9", "--quiet", "--backend", "numpy"])
    line = one_line(err)
    assert rc == 2 and "--log-every" in line and "iB" in line and "memory" in line
    assert tree(tmp_path) == set()


def test_refusal_names_disk_and_a_factor_that_fits(tmp_path, monkeypatch):
    monkeypatch.setattr(resources, "free_disk", lambda path: 10_000_000)
    rc, _, err = run_cli(["S1", "--T", "100", "--quiet", "--backend", "numpy",
                          "--out", str(tmp_path / "r")])
    line = one_line(err)
    assert rc == 2 and "of disk" in line
    k = int(line.split("--log-every ")[1].split()[0])
    sim = Simulation(sc.with_overrides(sc.load("S1"), {"integrator.T": 100.0}), "numpy",
                     log_every=k)
    assert sim.log_size().disk <= 10_000_000 < Simulation(
        sc.with_overrides(sc.load("S1"), {"integrator.T": 100.0}), "numpy",
        log_every=k // 2).log_size().disk
    assert tree(tmp_path) == set()


def test_log_every_keeps_every_kth_sample_and_the_summary_of_all():
    s = sc.with_overrides(sc.load("S1"), {"integrator.T": 0.105})
    full = simulate(s, "numpy")
    dec = simulate(s, "numpy", log_every=10)
    t = dec.trajectory["t"]
    np.testing.assert_allclose(t, np.r_[np.arange(0, 101, 10), 105] * 1e-3, atol=1e-15)
    idx = np.r_[np.arange(0, 101, 10), 105]
    for k, v in dec.trajectory.items():
        np.testing.assert_array_equal(v, full.trajectory[k][idx], err_msg=k)
    skip = {"wall_s", "log_every"}
    assert {k: v for k, v in dec.summary.items() if k not in skip} == \
        {k: v for k, v in full.summary.items() if k not in skip}
    assert dec.summary["log_every"] == 10 and dec.summary["samples"] == 106


def test_log_every_must_be_positive():
    rc, _, err = run_cli(["S1", *QUICK, "--log-every", "0"])
    assert rc == 2 and "--log-every" in err
    with pytest.raises(ScenarioError, match="log_every"):
        Simulation("S1", "numpy", log_every=0)


def _long_decimated_run(tmp_path, T: int) -> None:
    out = tmp_path / "long"
    rc, _, err = run_cli(["S1", "--T", str(T), "--log-every", "100", "--quiet",
                          "--no-figures", "--out", str(out)])
    assert rc == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["samples"] == 1000 * T + 1 and summary["status"] in ("converged", "ok")
    with np.load(out / "trajectory.npz") as z:
        assert z["t"].size == 10 * T + 1 and z["t"][-1] == pytest.approx(float(T))


@pytest.mark.slow
def test_one_hour_at_1khz_with_decimated_log(tmp_path):
    """The full hour (3.6 million samples, 36,001 logged rows): about 15 min on 2 busy cores."""
    _long_decimated_run(tmp_path, 3600)


@pytest.mark.e2e
def test_two_minutes_at_1khz_with_decimated_log(tmp_path):
    """The same path at a horizon the test budget affords (120,001 samples, 1,201 rows)."""
    _long_decimated_run(tmp_path, 120)


# ------------------------------------------------------------------ signals
def _start_long_run(tmp_path, out):
    cmd = [sys.executable, "-m", "vsgen", "simulate", "S1", "--T", "600", "--quiet",
           "--no-figures", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    marker = out.with_name(out.name + ".partial") / PARTIAL_MARKER
    deadline = time.monotonic() + 120
    while not marker.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run never created its folder"
        time.sleep(0.05)
    # the folder is made just before the run; on C a 100-step chunk takes well under a millisecond
    # alone, so 2 s leave several logged chunks even when other work loads both cores
    time.sleep(2.0)
    return proc, marker


@pytest.mark.integration
def test_sigterm_writes_partial_results_and_exits_143(tmp_path):
    out = tmp_path / "run"
    proc, marker = _start_long_run(tmp_path, out)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "SIGTERM" in err and not out.exists()
    part = marker.parent
    summary = json.loads((part / "summary.json").read_text())
    assert summary["status"] == "interrupted" and 0 < summary["t_end"] < 600
    assert "SIGTERM" in marker.read_text()
    with np.load(part / "trajectory.npz") as z:
        assert z["t"].size == summary["samples"] > 1


@pytest.mark.integration
def test_kill_9_leaves_a_marked_folder(tmp_path):
    out = tmp_path / "run"
    proc, marker = _start_long_run(tmp_path, out)
    proc.kill()
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert marker.exists() and "in progress" in marker.read_text() and not out.exists()


# ------------------------------------------------------------------ semantics
def test_u_max_zero_is_refused_and_none_means_no_limit():
    s = sc.load("S1")
    with pytest.raises(ScenarioError, match="controller.u_max") as e:
        sc.with_overrides(s, {"controller.u_max": 0})
    assert '"none"' in str(e.value)
    free = sc.with_overrides(s, {"controller.u_max": "none", "integrator.T": 0.02})
    assert free.controller.u_max is None and free.to_dict()["controller"]["u_max"] == "none"
    r = simulate(free, "numpy")
    assert r.summary["u_max"] == "none" and r.summary["min_scale"] == 1.0
    with pytest.raises(ScenarioError, match="controller.u_max"):
        sc.with_overrides(s, {"controller.u_max": "unlimited"})


def test_old_run_files_with_u_max_zero_still_load():
    d = sc.load("S1").to_dict()
    d["controller"]["u_max"] = 0.0        # what runs wrote when 0 meant "no limit"
    assert sc.load(d).controller.u_max is None


def _with_points(rows):
    return sc.with_overrides(sc.load("S1"), {"points.x_p": rows})


def test_repeated_points_are_refused():
    X = sc.load("S1").x_p.T.tolist()
    with pytest.raises(ScenarioError, match="points.x_p") as e:
        _with_points([X[0], X[1], X[2], X[0]])
    assert "points 1 and 4" in str(e.value)


def test_interaction_matrix_of_rank_below_6_is_refused():
    X = sc.load("S1").x_p.T
    line = [(X[0] + t * (X[2] - X[0])).tolist() for t in (0.0, 0.3, 0.7, 1.0)]
    with pytest.raises(ScenarioError, match="points.x_p") as e:
        Simulation(_with_points(line), "numpy")
    assert "rank 5 < 6" in str(e.value)


def test_three_collinear_points_are_a_warning():
    X = sc.load("S1").x_p.T
    rows = [X[0].tolist(), ((X[0] + X[2]) / 2).tolist(), X[2].tolist(), X[3].tolist()]
    sim = Simulation(_with_points(rows), "numpy")
    ev = [e for e in sim.monitor.events if e["kind"] == "collinear_points"]
    assert len(ev) == 1 and "points 1, 2 and 3" in ev[0]["detail"]
    plain = Simulation("S1", "numpy")
    assert not [e for e in plain.monitor.events if e["kind"] == "collinear_points"]


# ------------------------------------------------------------------ provenance glue
def test_summary_carries_the_backends_provenance_when_it_has_one():
    from vsgen.runtime.backends import load_backend
    be = load_backend("camera_in_hand", backend="numpy")
    s = sc.with_overrides(sc.load("S1"), {"integrator.T": 0.01})

    class WithProvenance:
        def __init__(self, inner):
            self._inner = inner

        def __getattr__(self, name):
            return getattr(self._inner, name)

        def provenance(self):
            return {"vsgen_version": "x", "manifest_sha256": "ab"}
    assert simulate(s, WithProvenance(be)).summary["provenance"]["manifest_sha256"] == "ab"
    assert ("provenance" in simulate(s, be).summary) == hasattr(be, "provenance")
