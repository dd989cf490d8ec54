"""``vsgen plot RUN_FOLDER [--out DIR]``: redraw every figure of a run folder.

Reads the folder's ``trajectory.npz``, ``summary.json`` and ``scenario.json``
(:func:`~vsgen.runtime.io.run_files.load_run`) and writes the figures of
:func:`~vsgen.runtime.io.plots.write_figures` into ``--out`` (default: the run folder itself).
A folder that is not a run folder: one line on stderr, exit 2.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

from vsgen.errors import OutputError
from vsgen.runtime.io.cli_args import Parser, guarded, streams

__all__ = ["plot_main"]




def _parser() -> Parser:
    p = Parser(prog="vsgen plot", description="Redraw every figure of a run folder written "
                "by `vsgen simulate`.")
    p.add_argument("folder", help="a run folder (trajectory.npz, summary.json, scenario.json)")
    p.add_argument("--out", default=None, help="where to write the PNGs (default: the run folder)")
    return p


def plot_main(argv: Sequence[str] | None = None, stdout: TextIO | None = None,
              stderr: TextIO | None = None) -> int:
    """``vsgen plot``; returns the exit code (0 written, 2 bad folder or usage)."""
    args_, out, err = streams(argv, stdout, stderr)
    done, code = guarded(_parser(), args_, out, err, _redraw)
    if done is None:
        return code or 0
    target, paths = done
    out.write(f"vsgen plot: wrote {len(paths)} figures to {target}: "
              + ", ".join(p.name for p in paths) + "\n")
    return 0


def _redraw(args: argparse.Namespace) -> tuple[Path, list[Path]]:
    """Read the run folder and write its figures: (where, the files)."""
    from vsgen.runtime.io.run_files import load_run
    result = load_run(args.folder)
    target = Path(args.out) if args.out else Path(args.folder)
    if target.exists() and not target.is_dir():
        raise OutputError(target, "exists and is not a folder")
    from vsgen.runtime.io.plots import run_info, write_figures
    traj, info = run_info(result)
    try:
        return target, write_figures(traj, info, target)
    except OSError as e:
        raise OutputError(target, f"cannot write the figures ({e.strerror or e})") from None
