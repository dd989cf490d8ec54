"""SIGTERM handled like Ctrl-C: while a run is going, the signal asks the loop to stop (the
samples so far are kept and written, status ``interrupted``) instead of killing the process."""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

__all__ = ["TermSignal", "sigterm_stops"]


class TermSignal:
    """A stop event for :meth:`Simulation.run` that SIGTERM sets."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.received = False

    def is_set(self) -> bool:
        return self._event.is_set()

    def handler(self, signum: int, frame: FrameType | None) -> None:
        self.received = True
        self._event.set()


@contextlib.contextmanager
def sigterm_stops() -> Iterator[TermSignal]:
    """Within the block SIGTERM sets the yielded event (main thread only; elsewhere the event
    is never set and the signal keeps its handler)."""
    term = TermSignal()
    if threading.current_thread() is not threading.main_thread():
        yield term
        return
    previous = signal.signal(signal.SIGTERM, term.handler)
    try:
        yield term
    finally:
        signal.signal(signal.SIGTERM, previous)
