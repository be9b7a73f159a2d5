"""A session's images decoded when the calibration reads them, a bounded number kept."""

from __future__ import annotations

import collections
import json
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeGuard

import cv2
import numpy as np

from rig.errors import RigError

# This module imports no pydantic model (rig.records is imported where an error is raised):
# ``rig calibrate`` starts decoding a session's frames before its records and solvers are
# imported, so that the decoding runs on the second core while the main thread imports.

# The decoded frames kept between reads: every frame of a 24-frame session at 1024^2 (24 MiB)
# stays decoded and is read from its file once; a larger session is read again where the
# calibration comes back to a frame (42 ms a frame decoded at 2048^2), and the budget still
# holds the groups the tracking threads are working on, whose base frame each of their moves
# reads again.
DECODED_FRAMES_BUDGET_BYTES = 32 * 2**20


def is_calibration_frame(group: int | None, role: str) -> TypeGuard[int]:
    """Whether a recorded frame belongs to the self-calibration (a script may grab frames
    outside its groups, as extras); a frame that does has a group."""
    return group is not None and role != "extra"


def read_image(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        from rig.records import SessionError

        raise SessionError(f"{path} cannot be read as an image; the session is damaged")
    return image


def recorded_calibration_images(session: Path) -> list[Path]:
    """The image files of a session's self-calibration frames, in recorded order, read from
    frames.jsonl without validating it (the calibration validates it, and checks every file
    against its sha256, before it uses one); empty when the file cannot be read so."""
    try:
        lines = (session / "frames.jsonl").read_text().splitlines()
        records = [json.loads(line) for line in lines if line.strip()]
        return [session / r["image"] for r in records if is_calibration_frame(r.get("group"), r.get("role", ""))]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return []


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
        holds, while the caller does other work (PNG decoding runs outside Python's lock). A
        file that cannot be read is left for the reader that needs it to report."""
        return self._start(lambda: paths)

    def prefetch_session(self, session: Path) -> threading.Thread:
        """``prefetch`` of a session's self-calibration frames, frames.jsonl read on the
        thread too; started before the main thread imports the records and the solvers."""
        return self._start(lambda: recorded_calibration_images(Path(session)))

    def _start(self, paths: Callable[[], Sequence[Path]]) -> threading.Thread:
        def decode() -> None:
            for path in paths():
                try:
                    image = self.image(path)
                except (RigError, OSError, cv2.error):  # the session's SessionError among rig's
                    return
                with self._lock:
                    full = self._bytes + image.nbytes > self.budget_bytes
                if full:
                    return

        thread = threading.Thread(target=decode, name="frame-prefetch", daemon=True)
        thread.start()
        return thread
