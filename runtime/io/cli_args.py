"""The command lines' shared argument parsing: argparse that raises instead of exiting, so that
each command prints one line and returns its exit code."""
from __future__ import annotations

import argparse
from collections.abc import Sequence

from vsgen.errors import UsageError

__all__ = ["ArgumentError", "Parser", "asks_help"]


class ArgumentError(UsageError):
    """A command line that argparse rejected, or a malformed option value."""


class Parser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` raising :class:`ArgumentError` on a bad command line."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise ArgumentError(message)


def asks_help(argv: Sequence[str]) -> bool:
    """True if the command line asks for ``-h`` / ``--help``."""
    return any(a in ("-h", "--help") for a in argv)
