"""Drawing a run's figures while the user waits as little as possible.

* :class:`Drawer` forks a figure process *before* the run (on a machine with two or more
  usable cores): it imports matplotlib and the figure code, and draws a first throw-away
  figure (fonts, the mathtext grammar), on the other core while the simulation runs. Given the
  run (:meth:`Drawer.start`, from a thread: the command meanwhile writes its other files), it
  forks once more and the two processes draw half the figures each (:func:`draw`);
  :meth:`Drawer.finish` waits for them and returns their problems.
* without a second core, or on a system other than Linux, the figures are drawn in this
  process (:func:`draw`), matplotlib imported by a thread during the run (:func:`preload`).
  The design forks a process that has imported numpy and the compiled backend and does not
  exec: safe on Linux, not on macOS (system frameworks are not fork-safe, which is why Python
  defaults to spawn there) nor possible on Windows, so :func:`forking` says yes on Linux only.
  ``VSGEN_FIGURE_PROCESS=0`` turns the figure process off anywhere.

The run folder's guarantees do not change: the folder stays ``<out>.partial`` with its
``PARTIAL`` marker until the caller has every file, a figure that failed in either process is
a problem the caller marks the folder partial for, and on Ctrl-C or an error here the figure
processes are stopped (SIGINT: a half-written PNG is removed) and waited for before the error
goes on. The figure process has a process group of its own, so a Ctrl-C at the terminal
reaches the command only (which still draws the figures of an interrupted run, then stops);
the command stops the drawing with SIGINT, and SIGTERM ends a figure process at once. Each
figure process asks the kernel for SIGKILL when its parent dies (``PR_SET_PDEATHSIG``), so a
command killed with SIGKILL leaves no figure process behind either.
"""
from __future__ import annotations

import contextlib
import importlib
import io
import json
import math
import os
import pickle
import signal
import sys
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vsgen.runtime.backends.compile import usable_cores

__all__ = ["Drawer", "preload", "draw", "run_info", "forking", "CHILD_FIGURES"]

# the second drawing process's share: about half of the drawing time of an S1 run
CHILD_FIGURES = ("camera_velocity", "camera_path_3d", "conditioning", "depths", "joint_rates")


def run_info(result: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(trajectory, info) of a SimResult, as :func:`~vsgen.runtime.io.plots.write_figures`
    takes them (here, so that the command need not import matplotlib)."""
    s = result.scenario
    traj = dict(result.trajectory)
    if "V" in traj and not any(math.isfinite(v) for v in np.asarray(traj["V"]).tolist()):
        traj.pop("V")
    info = {"p_d": s.p_d, "width": s.width, "height": s.height, "events": result.events,
            "title": f"{s.name} {result.law}", "scenario": s}
    return traj, info


def preload() -> threading.Thread:
    """Import the figure code in a daemon thread (a failure is left to the real import)."""
    def load() -> None:
        with contextlib.suppress(Exception):
            importlib.import_module("vsgen.runtime.io.plots")
    th = threading.Thread(target=load, name="vsgen-figure-import", daemon=True)
    th.start()
    return th


def forking() -> bool:
    """Whether the figures are drawn by forked processes: Linux (fork without exec is safe
    there), two usable cores, and ``VSGEN_FIGURE_PROCESS`` not ``0``; else in the command."""
    return (sys.platform.startswith("linux") and hasattr(os, "fork") and usable_cores() >= 2
            and os.environ.get("VSGEN_FIGURE_PROCESS", "1").strip() != "0")


_PR_SET_PDEATHSIG = 1   # <linux/prctl.h>


def _die_with_parent(parent: int) -> None:
    """In a forked child: SIGKILL when ``parent`` dies (Linux prctl), and exit now if it
    already has (the request only covers a death after it)."""
    with contextlib.suppress(Exception):
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:
        os._exit(1)


def _child(traj: Mapping[str, Any], info: Mapping[str, Any], out: Path,
           names: Sequence[str], w: int) -> None:
    """The forked child: draw ``names``, report a failure through ``w``, never return."""
    code, msg = 0, b""
    try:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        from vsgen.runtime.io.plots import write_figures
        write_figures(traj, info, out, names)
    except KeyboardInterrupt:
        code = 130
    except BaseException as e:  # reported to the parent, which decides
        code, msg = 1, f"{type(e).__name__}: {e}".encode()
    finally:
        with contextlib.suppress(OSError):
            os.write(w, msg)
        os._exit(code)


def _read_all(fd: int) -> bytes:
    chunks = []
    while chunk := os.read(fd, 1 << 20):
        chunks.append(chunk)
    return b"".join(chunks)


def _wait(pid: int, r: int) -> str | None:
    """Wait for the child; its problem in words, or None."""
    msg = _read_all(r).decode(errors="replace")
    _, status = os.waitpid(pid, 0)
    code = os.waitstatus_to_exitcode(status)
    if code == 0:
        return None
    return msg or f"the figure process ended with code {code}"


def _stop(pid: int, sig: int = signal.SIGINT) -> None:
    with contextlib.suppress(OSError):
        os.kill(pid, sig)
    with contextlib.suppress(OSError):
        os.waitpid(pid, 0)


def draw(traj: Mapping[str, Any], info: Mapping[str, Any], out: Path) -> list[str]:
    """Write every figure of the run into ``out`` (this process and a forked child, half
    each, where there are two cores); the problems (none: an empty list)."""
    from vsgen.runtime.io.plots import FIGURES
    if not forking():
        return _here(traj, info, out, FIGURES)
    r, w = os.pipe()
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:                                      # pragma: no cover (the child)
        _die_with_parent(parent)
        os.close(r)
        _child(traj, info, out, CHILD_FIGURES, w)
    os.close(w)
    try:
        problems = _here(traj, info, out, [n for n in FIGURES if n not in CHILD_FIGURES])
        child = _wait(pid, r)
    except BaseException:
        _stop(pid)
        raise
    finally:
        with contextlib.suppress(OSError):
            os.close(r)
    return problems + ([f"figures failed: {child}"] if child else [])


def _here(traj: Mapping[str, Any], info: Mapping[str, Any], out: Path,
          names: Sequence[str]) -> list[str]:
    from vsgen.runtime.io.plots import write_figures
    try:
        write_figures(traj, info, out, names)
    except Exception as e:  # a plotting failure must not lose the run
        return [f"figures failed: {type(e).__name__}: {e}"]
    return []


def _warm(configuration: str | None) -> dict[str, Any]:
    """Import the figure code and draw one small figure (fonts, mathtext, PNG writer); the
    numpy backend the conditioning figure evaluates Π with, for :func:`draw`'s ``info``."""
    from vsgen.runtime.io.figures.base import DPI, log_y, new_figure
    ax = new_figure(2.0, 1.5).add_subplot()
    ax.plot([1.0, 2.0], [1.0, 10.0], label=r"$\hat z_1$")
    log_y(ax, np.array([1.0, 10.0]))
    ax.legend(fontsize=8, loc="best")
    ax.figure.savefig(io.BytesIO(), format="png", dpi=DPI, pil_kwargs={"compress_level": 1})
    if configuration is None:
        return {}
    from vsgen.runtime.backends import load_backend
    return {"numpy_backend": load_backend(configuration, backend="numpy")}


def _serve(job: int, result: int, configuration: str | None) -> None:
    """The figure process: warm up, wait for the run, draw it (:func:`draw`), report the
    problems through ``result`` as JSON; never returns."""
    code, msg = 0, b"[]"
    try:
        with contextlib.suppress(OSError):
            os.setpgid(0, 0)                 # a Ctrl-C at the terminal is the command's
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        extra: dict[str, Any] = {}
        with contextlib.suppress(Exception):  # a failure shows again when drawing
            extra = _warm(configuration)
        data = _read_all(job)
        if data:                                 # nothing: the command drew no figures
            traj, info, out = pickle.loads(data)
            msg = json.dumps(draw(traj, {**info, **extra}, Path(out))).encode()
    except KeyboardInterrupt:
        code = 130
    except BaseException as e:  # reported to the command, which decides
        code, msg = 1, json.dumps([f"figures failed: {type(e).__name__}: {e}"]).encode()
    finally:
        with contextlib.suppress(OSError):
            os.write(result, msg)
        os._exit(code)


class Drawer:
    """The figures of one run, drawn by a process forked now (see the module docstring).

    ``start(traj, info, out)`` hands the run over, ``finish()`` waits and returns the problems,
    ``close()`` (always, e.g. in a ``finally``) stops a figure process that is still there."""

    def __init__(self, configuration: str | None = None) -> None:
        self.pid: int | None = None
        self._job: tuple[Mapping[str, Any], Mapping[str, Any], Path] | None = None
        self._sender: threading.Thread | None = None
        if not forking():
            preload()
            return
        job_r, self._job_w = os.pipe()
        self._res_r, res_w = os.pipe()
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:                                  # pragma: no cover (the child)
            _die_with_parent(parent)
            os.close(self._job_w)
            os.close(self._res_r)
            _serve(job_r, res_w, configuration)
        os.close(job_r)
        os.close(res_w)
        with contextlib.suppress(OSError):
            os.setpgid(pid, pid)                      # as the child does, whichever is first
        self.pid = pid

    def start(self, traj: Mapping[str, Any], info: Mapping[str, Any], out: Path) -> None:
        """Hand the run over; the figure process starts drawing as soon as it has it."""
        self._job = (traj, info, out)
        if self.pid is None:
            return
        try:
            payload = pickle.dumps((dict(traj), dict(info), str(out)),
                                   protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:                              # not picklable: draw here
            self.close()
            return
        fd = self._job_w

        def send() -> None:
            with contextlib.suppress(OSError):        # gone: finish() reports it
                view = memoryview(payload)
                while view:
                    view = view[os.write(fd, view):]
            with contextlib.suppress(OSError):
                os.close(fd)
        self._sender = threading.Thread(target=send, name="vsgen-figure-job", daemon=True)
        self._sender.start()

    def finish(self) -> list[str]:
        """Wait for the figures; the problems (none: an empty list)."""
        if self._job is None:
            raise RuntimeError("Drawer.finish before start")
        if self.pid is None:
            return draw(*self._job)
        msg = _read_all(self._res_r)
        _, status = os.waitpid(self.pid, 0)
        self.pid = None
        self.close()
        code = os.waitstatus_to_exitcode(status)
        try:
            problems = [str(p) for p in json.loads(msg)] if msg else []
        except ValueError:
            problems = [msg.decode(errors="replace")]
        if code == 0 or problems:
            return problems
        return [f"figures failed: the figure process ended with code {code}"]

    def close(self) -> None:
        """Stop and wait for a figure process still there (SIGINT while it draws: whatever it
        writes is removed unfinished; SIGTERM before: nothing of it is on disk)."""
        if self.pid is not None:
            _stop(self.pid, signal.SIGINT if self._sender is not None else signal.SIGTERM)
            self.pid = None
        if self._sender is not None:
            self._sender.join()          # its write fails once the process is gone; it closes
        else:
            self._close("_job_w")
        self._close("_res_r")

    def _close(self, name: str) -> None:
        fd = getattr(self, name, -1)
        setattr(self, name, -1)
        if fd >= 0:
            with contextlib.suppress(OSError):
                os.close(fd)
