"""Ctrl-C and SIGTERM as an exception the acquisition can end on."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from types import FrameType


class Interrupted(Exception):
    """Ctrl-C or SIGTERM during an acquisition; ``str()`` is the signal's name."""


@contextlib.contextmanager
def signals_raise_interrupted() -> Iterator[None]:
    """SIGTERM (and SIGINT) raise Interrupted in the main thread for the duration."""

    def handler(signum: int, frame: FrameType | None) -> None:
        raise Interrupted(signal.Signals(signum).name)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
