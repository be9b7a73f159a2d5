"""A device simulator behind a real pseudo-terminal: the driver opens the tty path exactly
as it would open a USB serial port."""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from typing_extensions import Self


class PtyDevice:
    """Runs ``tick(now)`` and ``receive(data)`` of a subclass on its own thread.

    Replies go through ``send``, optionally delayed (``reply_delay_s``); ``received`` keeps
    every byte the driver wrote, for tests that assert what was (not) sent. ``mute`` drops
    replies, ``disconnect()`` closes the pty as an unplugged cable would.
    """

    def __init__(self, tick_s: float = 0.001) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self.received = bytearray()
        self.reply_delay_s = 0.0
        self.mute = False
        self._outgoing: list[tuple[float, bytes]] = []
        self._tick_s = tick_s
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._connected = True
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)

    def start(self) -> Self:
        self._thread.start()
        return self

    def send(self, data: bytes) -> None:
        if not self.mute:
            self._outgoing.append((time.monotonic() + self.reply_delay_s, data))

    def disconnect(self) -> None:
        with self._lock:
            if self._connected:
                self._connected = False
                os.close(self._master)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.disconnect()
        with contextlib.suppress(OSError):
            os.close(self._slave)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # Subclasses implement these two.
    def receive(self, data: bytes) -> None:
        raise NotImplementedError

    def tick(self, now: float) -> None:
        raise NotImplementedError

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                if not self._connected:
                    return
                readable, _, _ = select.select([self._master], [], [], 0)
                if readable:
                    try:
                        data = os.read(self._master, 4096)
                    except OSError:
                        data = b""
                    if data:
                        self.received += data
                        self.receive(data)
                now = time.monotonic()
                self.tick(now)
                if not self._connected:
                    # A fault in receive() or tick() pulled the cable: the master's fd number is
                    # free, and the next file opened anywhere in the process may already hold it.
                    return
                due = [item for item in self._outgoing if item[0] <= now]
                self._outgoing = [item for item in self._outgoing if item[0] > now]
                for _, payload in due:
                    try:
                        os.write(self._master, payload)
                    except OSError:
                        return
            if not self._connected:
                return
            try:
                select.select([self._master], [], [], self._tick_s)
            except (OSError, ValueError):
                return
