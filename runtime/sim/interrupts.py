"""Ctrl-C held back over a few lines of bookkeeping, so that a run interrupted by the user keeps
its log and its figures consistent (a KeyboardInterrupt between storing a chunk's rows and
counting them would leave one ahead of the other)."""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

__all__ = ["sigint_held"]


@contextlib.contextmanager
def sigint_held() -> Iterator[None]:
    """SIGINT received inside the block raises KeyboardInterrupt at its end (main thread only;
    elsewhere, and when another handler than Python's default is installed, nothing changes)."""
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return
    got: list[int] = []

    def hold(signum: int, frame: FrameType | None) -> None:
        got.append(signum)

    signal.signal(signal.SIGINT, hold)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if got:
        raise KeyboardInterrupt
