"""A session's images decoded when the calibration reads them, a bounded number kept."""

from __future__ import annotations

import collections
import threading
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from rig.records import SessionError

# The decoded frames kept between reads: every frame of a 24-frame session at 1024^2 (24 MiB)
# stays decoded and is read from its file once; a larger session is read again where the
# calibration comes back to a frame (42 ms a frame decoded at 2048^2), and the budget still
# holds the groups the tracking threads are working on, whose base frame each of their moves
# reads again.
DECODED_FRAMES_BUDGET_BYTES = 32 * 2**20


def read_image(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise SessionError(f"{path} cannot be read as an image; the session is damaged")
    return image


class DecodedFrames:
    """The most recently read frames, decoded, up to ``budget_bytes`` (least recently used
    dropped first); shared by the tracking threads."""

    def __init__(self, budget_bytes: int | None = None) -> None:
        self.budget_bytes = DECODED_FRAMES_BUDGET_BYTES if budget_bytes is None else budget_bytes
        self._images: collections.OrderedDict[Path, np.ndarray] = collections.OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.reads = 0  # how often a file was decoded

    def image(self, path: Path) -> np.ndarray:
        with self._lock:
            cached = self._images.get(path)
            if cached is not None:
                self._images.move_to_end(path)
                return cached
        image = read_image(path)
        image.flags.writeable = False  # shared by every reader of the frame
        with self._lock:
            self.reads += 1
            if path not in self._images and image.nbytes <= self.budget_bytes:
                self._images[path] = image
                self._bytes += image.nbytes
                while self._bytes > self.budget_bytes:
                    _, dropped = self._images.popitem(last=False)
                    self._bytes -= dropped.nbytes
        return image

    def prefetch(self, paths: Sequence[Path]) -> threading.Thread:
        """Begin decoding ``paths`` in order on a thread of its own, as many as the budget
        holds, while the caller does other work (``rig calibrate`` imports its solvers
        meanwhile: PNG decoding runs outside Python's lock). A file that cannot be read is
        left for the reader that needs it to report."""

        def decode() -> None:
            for path in paths:
                try:
                    image = self.image(path)
                except (SessionError, OSError, cv2.error):
                    return
                with self._lock:
                    full = self._bytes + image.nbytes > self.budget_bytes
                if full:
                    return

        thread = threading.Thread(target=decode, name="frame-prefetch", daemon=True)
        thread.start()
        return thread
