"""Frames to disk on a worker thread, each record after its images."""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Sequence

from drivers.camera import Frame
from rig.records import FrameRecord, SessionDirectory, WandFrameRecord
from rig.storage import write_png_atomic

# Given the sha256 of each image as written, the record that accounts for them.
Seal = Callable[[list[str]], FrameRecord | WandFrameRecord]


class FrameWriter:
    """Writes frames on a worker thread, in order, so PNG encoding (10-35 ms a frame here)
    overlaps the next move. A record is appended only after all its images are durable;
    ``close()`` waits for every queued frame, so nothing grabbed is lost on an interrupt or
    a fault. A write error is re-raised in the acquisition loop."""

    def __init__(self, session: SessionDirectory, depth: int = 4) -> None:
        self._session = session
        self._queue: queue.Queue[tuple[Sequence[tuple[str, Frame]], Seal] | None] = queue.Queue(maxsize=depth)
        self.error: BaseException | None = None
        self.written = 0
        self._thread = threading.Thread(target=self._run, name="frame-writer", daemon=True)
        self._thread.start()

    def submit(self, images: Sequence[tuple[str, Frame]], seal: Seal) -> None:
        """Queue the images of one record (session-relative names); a frame's ``image`` is
        first read on the worker thread (a simulated camera may still be rendering it)."""
        if self.error is not None:
            raise self.error
        self._queue.put((images, seal))

    def submit_frame(self, frame: Frame, record: FrameRecord) -> None:
        """One frame and its record, whose sha256 the writer fills in."""

        def seal(hashes: list[str]) -> FrameRecord:
            record.sha256 = hashes[0]
            return record

        self.submit([(record.image, frame)], seal)

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self.error is not None:
                continue
            images, seal = item
            try:
                hashes = [write_png_atomic(self._session.root / name, frame.image) for name, frame in images]
                self._session.append(seal(hashes))
                self.written += 1
            except BaseException as error:  # handed to the acquisition loop, which re-raises it
                self.error = error

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()
        if self.error is not None:
            raise self.error
