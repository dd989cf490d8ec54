"""The command lines' shared argument parsing and error reporting: argparse that raises instead
of exiting, and :func:`guarded`, so that each command prints one line and returns its exit
code."""
from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import TextIO, TypeVar

from vsgen.errors import BackendError, UsageError, VsgenError

__all__ = ["ArgumentError", "Parser", "asks_help", "streams", "guarded"]

T = TypeVar("T")


class ArgumentError(UsageError):
    """A command line that argparse rejected, or a malformed option value."""


class Parser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` raising :class:`ArgumentError` on a bad command line."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise ArgumentError(message)


def asks_help(argv: Sequence[str]) -> bool:
    """True if the command line asks for ``-h`` / ``--help``."""
    return any(a in ("-h", "--help") for a in argv)


def streams(argv: Sequence[str] | None, stdout: TextIO | None, stderr: TextIO | None
            ) -> tuple[list[str], TextIO, TextIO]:
    """A command's arguments (``sys.argv[1:]`` by default) and its output and error streams."""
    return (list(sys.argv[1:] if argv is None else argv), stdout or sys.stdout,
            stderr or sys.stderr)


def guarded(parser: Parser, argv: Sequence[str], out: TextIO, err: TextIO,
            work: Callable[[argparse.Namespace], T],
            backend_of: Callable[[argparse.Namespace], str] | None = None
            ) -> tuple[T | None, int | None]:
    """Parse ``argv`` and run ``work(args)``: ``(result, None)``, or ``(None, exit code)`` when
    the command ends here: the help printed (0), or a bad command line (the usage and one line,
    2), bad input, an output problem or a backend failure (one line ``<prog>: message``; a
    backend's named by ``backend_of(args)``), with the exit code of its error class."""
    if asks_help(argv):
        out.write(parser.format_help())
        return None, 0
    args = None
    try:
        args = parser.parse_args(argv)
        return work(args), None
    except ArgumentError as e:
        err.write(f"{parser.format_usage()}{parser.prog}: {e}\n")
        return None, 2
    except VsgenError as e:
        where = f"backend {backend_of(args)!r}: " if isinstance(e, BackendError) and \
            backend_of is not None and args is not None else ""
        err.write(f"{parser.prog}: {where}{e}\n")
        return None, e.exit_code
