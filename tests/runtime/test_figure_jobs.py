"""Figures drawn by a process forked before the run (its own process group) and its own
child: every figure is written, a failure in either marks the run folder partial, Ctrl-C while
they draw stops both and keeps the folder marked, a figure process given no run leaves
nothing, and one core draws in the command. (The CLI runs are in-process, a few seconds each
with the numpy backend.)"""
from __future__ import annotations

import io
import os
import time

import pytest
from PIL import Image

from vsgen.runtime.io import figure_jobs, plots, simulate_cli
from vsgen.runtime.io.output import PARTIAL_MARKER, TMP_PREFIX
from vsgen.runtime.io.plots import FIGURES
from vsgen.runtime.io.simulate_cli import simulate_main

pytestmark = pytest.mark.integration   # draws every figure, in a forked child too

RUN = ["S1", "--T", "0.05", "--quiet", "--backend", "numpy"]
two_cores = pytest.mark.skipif(figure_jobs._usable_cores() < 2 or not hasattr(os, "fork"),
                               reason="the child process needs two usable cores and fork")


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
    assert len(list(part.glob("*.png"))) < len(FIGURES)   # stopped before the end


@two_cores
def test_a_drawer_closed_without_a_run_leaves_nothing(tmp_path) -> None:
    d = figure_jobs.Drawer("camera_in_hand")
    pid = d.pid
    assert pid is not None
    d.close()
    assert d.pid is None and _gone(pid)
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)


def test_one_core_draws_every_figure_here(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(figure_jobs, "_usable_cores", lambda: 1)
    forks: list[int] = []
    monkeypatch.setattr(figure_jobs.os, "fork", lambda: forks.append(1) or os.getpid())
    rc, _, err = run_cli([*RUN, "--out", str(tmp_path / "run")])
    assert rc == 0, err
    assert not forks
    assert _complete_pngs(tmp_path / "run") == set(FIGURES)
