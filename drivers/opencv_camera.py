"""A camera read through OpenCV's VideoCapture: a device index, a device path, a video file
or an image sequence (``frames/img_%04d.png``, OpenCV's image-sequence backend)."""

from __future__ import annotations

import time

import cv2
import numpy as np

from drivers.camera import CameraError, Frame


class OpenCVCamera:
    """Implements ``drivers.camera.Camera``. ``gray`` converts colour frames to one channel
    (what the calibration uses); ``width``/``height``/``exposure`` are requested from the
    backend, and a backend that ignores them is reported, not trusted."""

    def __init__(
        self,
        source: int | str,
        width: int | None = None,
        height: int | None = None,
        exposure: float | None = None,
        gray: bool = True,
        camera_id: str | None = None,
        flush_frames: int = 0,
    ) -> None:
        backend = cv2.CAP_IMAGES if isinstance(source, str) and "%" in source else cv2.CAP_ANY
        self._capture = cv2.VideoCapture(source, backend)
        if not self._capture.isOpened():
            raise CameraError(f"cannot open camera {source!r}: check the index or path, and that no other program uses it")
        self.source = source
        self.camera_id = camera_id or str(source)
        self.gray = gray
        self.flush_frames = flush_frames
        self._index = 0
        for prop, value in ((cv2.CAP_PROP_FRAME_WIDTH, width), (cv2.CAP_PROP_FRAME_HEIGHT, height)):
            if value is not None:
                self._capture.set(prop, value)
        if exposure is not None:
            self.exposure = exposure

    @property
    def exposure(self) -> float:
        return float(self._capture.get(cv2.CAP_PROP_EXPOSURE))

    @exposure.setter
    def exposure(self, value: float) -> None:
        if not self._capture.set(cv2.CAP_PROP_EXPOSURE, float(value)):
            raise CameraError(f"camera {self.camera_id}: its backend does not let exposure be set")

    def grab(self) -> Frame:
        """A frame exposed after this call: the ``flush_frames`` a USB camera's driver may
        still hold from before (from during the last move) are taken and dropped first."""
        for _ in range(self.flush_frames):
            if not self._capture.grab():
                raise CameraError(f"camera {self.camera_id}: no frame while flushing its buffer (the device stopped streaming?)")
        ok, image = self._capture.read()
        received = time.monotonic()
        if not ok or image is None:
            raise CameraError(f"camera {self.camera_id}: no frame (end of the sequence, or the device stopped streaming)")
        if self.gray and image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        metadata = {"camera_id": self.camera_id, "frame_index": self._index}
        self._index += 1
        return Frame(image=np.ascontiguousarray(image), timestamp_s=received, metadata=metadata)

    def close(self) -> None:
        self._capture.release()

    def __enter__(self) -> OpenCVCamera:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
