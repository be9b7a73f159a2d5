"""One frame from each camera, taken together, and how far apart they were exposed.

GenICam cameras are triggered together (software triggers back to back, or the one hardware
line they share) and their offsets are read from the device timestamps on the host's clock;
views further apart than the stated bound are dropped by name and taken again. Other cameras
(OpenCV) are grabbed one after the other and their offsets are the differences of the host's
arrival times: recorded and reported, so that free-running cameras out of step are seen."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from drivers.camera import Camera, CameraError, Frame
from drivers.genicam import GenicamCamera, grab_together

MAX_DROPPED_IN_A_ROW = 10


@dataclass(frozen=True)
class Views:
    frames: list[Frame]
    offsets_ms: list[float]  # each camera's exposure (or arrival) less camera 0's
    timebase: Literal["device", "host"]

    @property
    def skew_ms(self) -> float:
        """The latest exposure (or arrival) less the earliest."""
        return max(self.offsets_ms) - min(self.offsets_ms)


def grab_views(cameras: Sequence[Camera]) -> Views:
    if all(isinstance(camera, GenicamCamera) for camera in cameras):
        frames = grab_together([camera for camera in cameras if isinstance(camera, GenicamCamera)])
    else:
        frames = [camera.grab() for camera in cameras]
    exposed = [frame.metadata.get("exposed_host_ns") for frame in frames]
    if all(ns is not None for ns in exposed):
        return Views(frames, [(ns - exposed[0]) / 1e6 for ns in exposed], "device")  # type: ignore[operator]
    return Views(frames, [1000.0 * (frame.timestamp_s - frames[0].timestamp_s) for frame in frames], "host")


def grab_views_in_step(cameras: Sequence[Camera], max_skew_ms: float, index: int, log: logging.Logger) -> Views:
    """Views exposed within ``max_skew_ms`` of each other by the device clocks (views timed
    only by the host are taken as they come); views further apart are dropped, said in the
    session's log, and taken again, ten times in a row at most."""
    skews = []
    for _ in range(MAX_DROPPED_IN_A_ROW):
        views = grab_views(cameras)
        if views.timebase == "host" or views.skew_ms <= max_skew_ms:
            return views
        skews.append(views.skew_ms)
        offsets = ", ".join(f"{offset:+.3f}" for offset in views.offsets_ms[1:])
        log.warning(f"frame {index} dropped: the cameras exposed {offsets} ms after camera 0 (max_pair_skew_ms = {max_skew_ms:g})")
    raise CameraError(
        f"the cameras were not exposed together: {len(skews)} frames in a row {min(skews):.3f} to"
        f" {max(skews):.3f} ms apart (max_pair_skew_ms = {max_skew_ms:g}): trigger them all from one line or by"
        " software, and check that their clocks are synchronised (PTP)"
    )
