"""A camera pair's frames taken together, and how far apart they were exposed.

GenICam cameras are triggered together (software triggers back to back, or the one hardware
line they share) and their skew is read from the device timestamps on the host's clock; a pair
further apart than the stated bound is dropped by name and taken again. Other cameras (OpenCV)
are grabbed one after the other and their skew is the difference of the host's arrival times:
recorded and reported, so that free-running cameras out of step are seen."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

from drivers.camera import Camera, CameraError, Frame
from drivers.genicam import GenicamCamera, grab_together

MAX_DROPPED_IN_A_ROW = 10


@dataclass(frozen=True)
class Pair:
    left: Frame
    right: Frame
    skew_ms: float  # the right camera's exposure (or arrival) less the left's
    timebase: Literal["device", "host"]


def grab_pair(left: Camera, right: Camera) -> Pair:
    if isinstance(left, GenicamCamera) and isinstance(right, GenicamCamera):
        left_frame, right_frame = grab_together([left, right])
    else:
        left_frame, right_frame = left.grab(), right.grab()
    exposed = left_frame.metadata.get("exposed_host_ns"), right_frame.metadata.get("exposed_host_ns")
    if exposed[0] is not None and exposed[1] is not None:
        return Pair(left_frame, right_frame, (exposed[1] - exposed[0]) / 1e6, "device")
    return Pair(left_frame, right_frame, 1000.0 * (right_frame.timestamp_s - left_frame.timestamp_s), "host")


def grab_pair_in_step(left: Camera, right: Camera, max_skew_ms: float, index: int, log: logging.Logger) -> Pair:
    """A pair exposed within ``max_skew_ms`` of each other by the device clocks (a pair timed
    only by the host is taken as it comes); a pair further apart is dropped, said in the
    session's log, and taken again, ten times in a row at most."""
    skews = []
    for _ in range(MAX_DROPPED_IN_A_ROW):
        pair = grab_pair(left, right)
        if pair.timebase == "host" or abs(pair.skew_ms) <= max_skew_ms:
            return pair
        skews.append(pair.skew_ms)
        log.warning(f"pair {index} dropped: the cameras exposed {pair.skew_ms:+.3f} ms apart (max_pair_skew_ms = {max_skew_ms:g})")
    raise CameraError(
        f"the cameras were not exposed together: {len(skews)} pairs in a row {min(map(abs, skews)):.3f} to"
        f" {max(map(abs, skews)):.3f} ms apart (max_pair_skew_ms = {max_skew_ms:g}): trigger both from one line or by"
        " software, and check that their clocks are synchronised (PTP)"
    )
