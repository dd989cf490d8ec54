"""Figures drawn by this process and a forked child: every figure is written, a failure in
either process marks the run folder partial, and Ctrl-C stops the child and keeps the folder
marked. (The CLI runs are in-process, a few seconds each with the numpy backend.)"""
from __future__ import annotations

import io
import os

import pytest
from PIL import Image

from vsgen.runtime.io import figure_jobs, plots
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


@two_cores
def test_ctrl_c_while_drawing_stops_the_child_and_keeps_the_folder_marked(tmp_path,
                                                                         monkeypatch) -> None:
    real = figure_jobs._here

    def interrupted(*a, **k):
        real(*a, **k)
        raise KeyboardInterrupt
    monkeypatch.setattr(figure_jobs, "_here", interrupted)
    forked: list[int] = []
    real_fork = os.fork

    def fork() -> int:
        pid = real_fork()
        if pid:
            forked.append(pid)
        return pid
    monkeypatch.setattr(figure_jobs.os, "fork", fork)
    rc, _, err = run_cli([*RUN, "--out", str(tmp_path / "run")])
    part = tmp_path / "run.partial"
    assert rc == 130 and "interrupted" in err
    assert (part / PARTIAL_MARKER).is_file() and not (tmp_path / "run").exists()
    _complete_pngs(part)                                  # whatever is there is whole
    assert not [p for p in part.iterdir() if p.name.startswith(TMP_PREFIX)]
    assert forked
    for pid in forked:                                    # the child was waited for (other
        with pytest.raises(ChildProcessError):            # tests' children may still live)
            os.waitpid(pid, os.WNOHANG)
