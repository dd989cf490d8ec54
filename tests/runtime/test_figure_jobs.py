"""Figures drawn by a process forked before the run (its own process group) and its own
child: every figure is written, a failure in either marks the run folder partial, Ctrl-C while
they draw stops both and keeps the folder marked, a figure process given no run leaves
nothing, and one core draws in the command. (The CLI runs are in-process, a few seconds each
with the numpy backend.)"""
from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from PIL import Image

from vsgen.runtime.io import figure_jobs, plots, simulate_cli
from vsgen.runtime.io.output import PARTIAL_MARKER, TMP_PREFIX
from vsgen.runtime.io.plots import FIGURES
from vsgen.runtime.io.simulate_cli import simulate_main

pytestmark = pytest.mark.integration   # draws every figure, in a forked child too

RUN = ["S1", "--T", "0.05", "--quiet", "--backend", "numpy"]
two_cores = pytest.mark.skipif(not figure_jobs.forking(),
                               reason="the figure process needs Linux and two usable cores")


def run_cli(argv):
    out, err = io.StringIO(), io.StringIO()
    rc = simulate_main(list(argv), stdout=out, stderr=err)
    return rc, out.getvalue(), err.getvalue()


def _complete_pngs(folder) -> set[str]:
    names = set()
    for p in folder.glob("*.png"):
        with Image.open(p) as im:
            im.load()                      # raises on a truncated file
        names.add(p.stem)
    return names


def test_the_work_is_split_between_two_processes() -> None:
    assert set(figure_jobs.CHILD_FIGURES) < set(FIGURES)


@two_cores
def test_every_figure_is_written(tmp_path) -> None:
    rc, _, err = run_cli([*RUN, "--out", str(tmp_path / "run")])
    assert rc == 0, err
    assert _complete_pngs(tmp_path / "run") == set(FIGURES)
    assert not (tmp_path / "run" / PARTIAL_MARKER).exists()


@two_cores
def test_a_failure_in_the_child_marks_the_folder_partial(tmp_path, monkeypatch) -> None:
    def broken(*a, **k):
        raise RuntimeError("drawing broke")
    monkeypatch.setitem(plots._GEOMETRY, "camera_path_3d", broken)   # inherited by the fork
    rc, _, err = run_cli([*RUN, "--out", str(tmp_path / "run")])
    part = tmp_path / "run.partial"
    assert rc == 1 and "drawing broke" in err
    assert "drawing broke" in (part / PARTIAL_MARKER).read_text()
    assert not (tmp_path / "run").exists()
    drawn = _complete_pngs(part)
    assert "camera_path_3d" not in drawn and "errors" in drawn     # the parent's share is there


def _drawers(monkeypatch) -> list[figure_jobs.Drawer]:
    """Every Drawer the command makes, kept for the assertions."""
    made: list[figure_jobs.Drawer] = []
    real = figure_jobs.Drawer.__init__

    def init(self, *a, **k):
        real(self, *a, **k)
        made.append(self)
    monkeypatch.setattr(figure_jobs.Drawer, "__init__", init)
    return made


def _gone(pid: int) -> bool:
    """No process is left in the figure process's group (it and the second drawer)."""
    try:
        os.killpg(pid, 0)
    except ProcessLookupError:
        return True
    return False


@two_cores
def test_the_figure_process_is_forked_before_the_run_in_its_own_group(tmp_path,
                                                                      monkeypatch) -> None:
    made = _drawers(monkeypatch)
    seen = []
    real_run = simulate_cli.Simulation.run

    def run(self, *a, **k):
        (d,) = made                                      # forked already
        seen.append((d.pid, os.getpgid(d.pid)))
        return real_run(self, *a, **k)
    monkeypatch.setattr(simulate_cli.Simulation, "run", run)
    rc, _, err = run_cli([*RUN, "--out", str(tmp_path / "run")])
    assert rc == 0, err
    (pid, group), = seen
    assert group == pid                  # a Ctrl-C at the terminal does not reach it
    assert _gone(pid) and made[0].pid is None
    assert _complete_pngs(tmp_path / "run") == set(FIGURES)


@two_cores
def test_ctrl_c_while_drawing_stops_the_figure_processes_and_keeps_the_folder_marked(
        tmp_path, monkeypatch) -> None:
    made = _drawers(monkeypatch)
    part = tmp_path / "run.partial"
    real = plots._GEOMETRY["camera_path_3d"]

    def slow(*a, **k):               # the child cannot finish before the Ctrl-C
        time.sleep(120)
        return real(*a, **k)
    monkeypatch.setitem(plots._GEOMETRY, "camera_path_3d", slow)   # inherited by the fork

    def interrupted(self):
        deadline = time.monotonic() + 60
        while not any(p.suffix == ".png" or p.name.startswith(TMP_PREFIX)
                      for p in part.iterdir()):
            assert time.monotonic() < deadline, "the figure process never drew"
            time.sleep(0.01)
        raise KeyboardInterrupt                          # Ctrl-C while they draw
    monkeypatch.setattr(figure_jobs.Drawer, "finish", interrupted)
    rc, _, err = run_cli([*RUN, "--out", str(tmp_path / "run")])
    assert rc == 130 and "interrupted" in err
    assert (part / PARTIAL_MARKER).is_file() and not (tmp_path / "run").exists()
    (d,) = made
    assert d.pid is None
    _complete_pngs(part)                                  # whatever is there is whole
    assert not [p for p in part.iterdir() if p.name.startswith(TMP_PREFIX)]
    assert "camera_path_3d" not in _complete_pngs(part)   # stopped before the end


@two_cores
def test_a_drawer_closed_without_a_run_leaves_nothing(tmp_path) -> None:
    d = figure_jobs.Drawer("camera_in_hand")
    pid = d.pid
    assert pid is not None
    d.close()
    assert d.pid is None and _gone(pid)
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)


def _assert_drawn_in_the_command(tmp_path, monkeypatch) -> None:
    """A run whose figures are all drawn without forking a figure process."""
    forks: list[int] = []
    monkeypatch.setattr(figure_jobs.os, "fork", lambda: forks.append(1) or os.getpid())
    rc, _, err = run_cli([*RUN, "--out", str(tmp_path / "run")])
    assert rc == 0, err
    assert not forks
    assert _complete_pngs(tmp_path / "run") == set(FIGURES)


def test_one_core_draws_every_figure_here(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(figure_jobs, "usable_cores", lambda: 1)
    _assert_drawn_in_the_command(tmp_path, monkeypatch)


def test_the_figure_process_is_linux_only_and_can_be_turned_off(monkeypatch) -> None:
    monkeypatch.setattr(figure_jobs, "usable_cores", lambda: 2)
    monkeypatch.setattr(figure_jobs.sys, "platform", "linux")
    monkeypatch.delenv("VSGEN_FIGURE_PROCESS", raising=False)
    assert figure_jobs.forking()
    monkeypatch.setenv("VSGEN_FIGURE_PROCESS", "0")
    assert not figure_jobs.forking()
    monkeypatch.delenv("VSGEN_FIGURE_PROCESS")
    for system in ("darwin", "win32"):         # spawn/forkserver systems: drawn in the command
        monkeypatch.setattr(figure_jobs.sys, "platform", system)
        assert not figure_jobs.forking()


def test_macos_draws_every_figure_in_the_command(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(figure_jobs.sys, "platform", "darwin")
    _assert_drawn_in_the_command(tmp_path, monkeypatch)


# --- real signals to a command-line run that draws its figures (Linux: /proc) --------------

def _children(pid: int) -> set[int]:
    try:
        return {int(x) for x in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()}
    except OSError:
        return set()


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_for(what: str, cond, proc, seconds: float = 120.0) -> None:
    deadline = time.monotonic() + seconds
    while not cond():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, what
        time.sleep(0.02)


# the command with the figure process's camera_path_3d held for 120 s (the fork inherits it)
HOLD_ONE_FIGURE = (
    "import sys, time; from vsgen.runtime.io import plots; real = plots._GEOMETRY['camera_path_3d']; "
    "plots._GEOMETRY['camera_path_3d'] = lambda *a, **k: (time.sleep(120), real(*a, **k))[1]; "
    "from vsgen.cli import main; sys.exit(main(sys.argv[1:]))")


def _long_run(tmp_path, hold: bool = False) -> tuple[subprocess.Popen[str], Path, set[int]]:
    """A 600 s run of the command with figures; once it integrates: (process, .partial, the
    figure process). ``hold``: one of the figure process's figures cannot finish."""
    out = tmp_path / "run"
    start = ["-c", HOLD_ONE_FIGURE] if hold else ["-m", "vsgen"]
    proc = subprocess.Popen([sys.executable, *start, "simulate", "S1", "--T", "600",
                             "--quiet", "--out", str(out)], cwd=tmp_path,     # C: it integrates
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # SIGINT's default disposition, as a terminal's foreground job has
                            # (a background job of a script inherits SIG_IGN)
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    part = tmp_path / "run.partial"
    _wait_for("the run never created its folder", (part / PARTIAL_MARKER).exists, proc)
    kids = _children(proc.pid)
    assert len(kids) == 1, kids                          # the figure process, forked already
    time.sleep(2.0)                      # let it integrate a little (chunks of 100 steps)
    return proc, part, kids


@two_cores
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_during_the_run_draws_the_partial_run_and_leaves_no_process(tmp_path, sig,
                                                                             code) -> None:
    proc, part, kids = _long_run(tmp_path)
    proc.send_signal(sig)                    # SIGINT: as a Ctrl-C reaches the command's group
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == code, err
    assert "interrupted" in (part / PARTIAL_MARKER).read_text()
    summary = json.loads((part / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["t_end"] < 600
    assert "errors" in _complete_pngs(part)               # the figures of what ran, whole
    assert not [p for p in part.iterdir() if p.name.startswith(TMP_PREFIX)]
    assert not [k for k in kids if _alive(k)]


@two_cores
def test_kill_9_while_drawing_leaves_no_figure_process(tmp_path) -> None:
    proc, part, kids = _long_run(tmp_path, hold=True)      # so the kill lands while drawing
    proc.send_signal(signal.SIGTERM)                     # the run stops, the drawing starts
    drawers: set[int] = set()

    def drawing() -> bool:
        drawers.update(kids, *(_children(k) for k in kids))
        return len(drawers) > len(kids) and any(p.suffix == ".png" or p.name.startswith(TMP_PREFIX)
                                                for p in part.iterdir())
    _wait_for("the figure processes never drew", drawing, proc)
    proc.kill()
    proc.communicate(timeout=60)
    deadline = time.monotonic() + 30
    while [k for k in drawers if _alive(k)] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [k for k in drawers if _alive(k)]          # they died with the command
    assert "camera_path_3d" not in _complete_pngs(part)   # killed, not left to finish


@two_cores
def test_two_runs_at_once_draw_into_their_own_folders(tmp_path) -> None:
    cmd = [sys.executable, "-m", "vsgen", "simulate", *RUN]
    procs = [subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(2)]
    results = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], results
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2 and not any(r.name.endswith(".partial") for r in runs)
    for r in runs:
        assert _complete_pngs(r) == set(FIGURES) and not (r / PARTIAL_MARKER).exists()


def test_ctrl_c_just_after_a_png_file_is_made_leaves_no_temporary_file(tmp_path, monkeypatch) -> None:
    """A Ctrl-C that lands as the temporary file is created (where ``tempfile.mkstemp`` would
    still be returning it) is removed with it."""
    from vsgen.runtime.io import output
    real_open = os.open

    def made_then_interrupted(*a, **k):
        os.close(real_open(*a, **k))
        raise KeyboardInterrupt
    monkeypatch.setattr(output.os, "open", made_then_interrupted)
    with pytest.raises(KeyboardInterrupt), output.atomic_target(tmp_path / "f.png") as fh:
        fh.write(b"never")
    assert list(tmp_path.iterdir()) == []
