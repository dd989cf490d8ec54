"""Ctrl-C and SIGTERM for the journaled campaigns (``vsgen sweep``, ``vsgen compare``).

Both signals raise in the main thread, SIGTERM as :class:`Terminated`, so that the command
summarises the finished runs as incomplete and exits 130 / 143. :meth:`Interrupts.held` defers
them over a few statements: a finished run is journaled and counted together or not at all (a
signal between the two left a summary one run short of its journal).

Blocking the signals with ``pthread_sigmask`` would not do: Dask's threads would still take
them, and Python runs the handler in the main thread wherever it then is.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

from vsgen.errors import EXIT_CTRL_C, EXIT_SIGTERM, Terminated

__all__ = ["Terminated", "Interrupts", "interrupts", "EXIT_CODES", "stopped_by"]


EXIT_CODES = {KeyboardInterrupt: EXIT_CTRL_C, Terminated: EXIT_SIGTERM}


def stopped_by(exc: BaseException) -> tuple[str, int]:
    """What a command says of a Ctrl-C or SIGTERM, and its exit code."""
    return ("terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted",
            EXIT_CODES[type(exc)])


def _raise(signum: int) -> None:
    raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt


class Interrupts:
    """The handler of SIGINT and SIGTERM while installed; :meth:`held` defers them."""

    def __init__(self) -> None:
        self._depth = 0
        self._pending: int | None = None

    def handler(self, signum: int, frame: FrameType | None) -> None:
        if self._depth and self._pending is None:
            self._pending = signum
            return
        self._pending = None     # a second signal is not deferred: a stuck block can be left
        _raise(signum)

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        """A signal arriving inside the block is raised when the block ends."""
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
            if not self._depth and self._pending is not None:
                signum, self._pending = self._pending, None
                _raise(signum)


@contextlib.contextmanager
def interrupts() -> Iterator[Interrupts]:
    """Install the handlers for the block (main thread only: elsewhere the signals keep theirs
    and :meth:`Interrupts.held` defers nothing, since no signal reaches the block's thread)."""
    guard = Interrupts()
    if threading.current_thread() is not threading.main_thread():
        yield guard
        return
    signums = (signal.SIGINT, signal.SIGTERM)
    # None: a handler set outside Python, which cannot be put back; the default is the nearest
    previous = {s: signal.getsignal(s) or signal.SIG_DFL for s in signums}
    try:
        for s in signums:
            signal.signal(s, guard.handler)
        yield guard
    finally:
        with guard.held():       # a signal while the handlers are put back: raised after
            for s, h in previous.items():
                signal.signal(s, h)
