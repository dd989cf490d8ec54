"""Drawing a run's figures while the user waits as little as possible.

* :func:`preload` imports matplotlib and the figure modules in a thread while the run goes on
  (the C kernel releases the GIL, so the import takes the other core);
* :func:`draw` splits the figures between this process and one forked child (on a machine
  with two or more usable cores), each writing its PNGs atomically into the run folder.

The run folder's guarantees do not change: the folder stays ``<out>.partial`` with its
``PARTIAL`` marker until the caller has every file, a figure that failed in either process is
a problem the caller marks the folder partial for, and on Ctrl-C or an error here the child is
stopped (SIGINT: its temporary file is removed) and waited for before the error goes on.
"""
from __future__ import annotations

import contextlib
import importlib
import os
import signal
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["preload", "draw", "CHILD_FIGURES"]

# the forked child's share: about half of the drawing time of an S1 run
CHILD_FIGURES = ("camera_velocity", "camera_path_3d", "conditioning", "depths")


def preload() -> threading.Thread:
    """Import the figure code in a daemon thread (a failure is left to the real import)."""
    def load() -> None:
        with contextlib.suppress(Exception):
            importlib.import_module("vsgen.runtime.io.plots")
    th = threading.Thread(target=load, name="vsgen-figure-import", daemon=True)
    th.start()
    return th


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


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


def _wait(pid: int, r: int) -> str | None:
    """Wait for the child; its problem in words, or None."""
    chunks = []
    while chunk := os.read(r, 65536):
        chunks.append(chunk)
    msg = b"".join(chunks).decode(errors="replace")
    _, status = os.waitpid(pid, 0)
    code = os.waitstatus_to_exitcode(status)
    if code == 0:
        return None
    return msg or f"the figure process ended with code {code}"


def _stop(pid: int) -> None:
    with contextlib.suppress(OSError):
        os.kill(pid, signal.SIGINT)
    with contextlib.suppress(OSError):
        os.waitpid(pid, 0)


def draw(traj: Mapping[str, Any], info: Mapping[str, Any], out: Path) -> list[str]:
    """Write every figure of the run into ``out``; the problems (none: an empty list)."""
    from vsgen.runtime.io.plots import FIGURES
    if _usable_cores() < 2 or not hasattr(os, "fork"):
        return _here(traj, info, out, FIGURES)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:                                      # pragma: no cover (the child)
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
