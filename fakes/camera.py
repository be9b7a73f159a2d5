"""A camera that renders the simulated world from wherever the fake stage has put it."""

from __future__ import annotations

import collections
import itertools
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np

from drivers.camera import Frame
from fakes.render import Renderer
from fakes.world import World

RENDER_TIMEOUT_S = 120.0


class PendingFrame(Frame):
    """A frame whose image is still being rendered, on the camera's worker thread: reading
    ``image`` waits for it. The world is snapshotted at the grab, so the render shows where
    the stage was then; meanwhile the caller can already command the next move (a real
    camera's exposure is over when grab returns, and only the transfer remains)."""

    _image: Future[np.ndarray]

    def __init__(self, image: Future[np.ndarray], timestamp_s: float, metadata: dict[str, Any]) -> None:
        # Frame is frozen: its fields are set as its own __init__ would.
        object.__setattr__(self, "_image", image)
        object.__setattr__(self, "timestamp_s", timestamp_s)
        object.__setattr__(self, "metadata", metadata)

    @property
    def image(self) -> np.ndarray:
        return self._image.result(timeout=RENDER_TIMEOUT_S)


class FakeCamera:
    """Implements ``drivers.camera.Camera``: each ``grab()`` renders ``world`` at its current
    ``stage_position_mm`` (which the stage simulators move), with fresh sensor noise.

    ``buffered_frames`` makes it behave like a USB camera with a frame buffer: a grab hands
    back the frame taken that many grabs earlier (the buffer starts full of views from where
    the stage first was). ``flush_frames`` is the driver's answer: each grab first takes and
    drops that many frames, as ``drivers.opencv_camera.OpenCVCamera`` does. ``repeat_grabs``
    lists grabs (counted from 0) that hand back the previous grab's frame again, as a driver
    that returns its last buffer when no new frame has arrived. Frames are ``PendingFrame``:
    rendered in grab order on one worker thread, overlapping whatever the caller does next."""

    def __init__(
        self,
        world: World,
        camera_id: str = "fake-0",
        buffered_frames: int = 0,
        flush_frames: int = 0,
        repeat_grabs: tuple[int, ...] = (),
    ) -> None:
        self.world = world
        self.camera_id = camera_id
        self.flush_frames = flush_frames
        self.repeat_grabs = set(repeat_grabs)
        self._grabs = 0
        self._last: Frame | None = None
        self._renderer = Renderer(world)
        self._render_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"render-{camera_id}")
        self._counter = itertools.count()
        self._buffer: collections.deque[Frame] = collections.deque()
        self._buffered_frames = buffered_frames
        self._closed = False

    @property
    def exposure(self) -> float:
        """Relative exposure (1.0 maps albedo 1 to full scale)."""
        return self.world.photometry.exposure

    @exposure.setter
    def exposure(self, value: float) -> None:
        self.world.photometry = self.world.photometry.model_copy(update={"exposure": float(value)})

    def grab(self) -> Frame:
        if self._closed:
            raise RuntimeError(f"camera {self.camera_id} is closed")
        grab, self._grabs = self._grabs, self._grabs + 1
        if grab in self.repeat_grabs and self._last is not None:
            return self._last
        for _ in range(self.flush_frames):
            self._next()
        self._last = self._next()
        return self._last

    def _next(self) -> Frame:
        while len(self._buffer) < self._buffered_frames:
            self._buffer.append(self._render())
        self._buffer.append(self._render())
        return self._buffer.popleft()

    def _render(self) -> Frame:
        """A frame of the world as it is now; its metadata says where the stage was."""
        snapshot = self.world.model_copy(deep=True)  # the stage moves on while the frame renders
        position = tuple(snapshot.stage_position_mm)
        return PendingFrame(
            self._render_thread.submit(self._renderer.render, snapshot),
            timestamp_s=time.monotonic(),
            metadata={
                "camera_id": self.camera_id,
                "frame_index": next(self._counter),
                "stage_position_mm": position,
                "exposure": self.exposure,
            },
        )

    def close(self) -> None:
        self._closed = True
        self._render_thread.shutdown(wait=True)  # frames already grabbed still render

    def __enter__(self) -> FakeCamera:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
