"""Two GenICam cameras exposed together: software triggers sent back to back, each frame's
exposure read from its device timestamp on the host's clock, so a pair's skew is measured, not
guessed (two simulated GigE Vision cameras, on 127.0.0.1 and 127.0.0.2)."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.camera import CameraError
from fakes.world import WorldCamera, default_world
from tests.genicam_support import second_loopback_address

# Every test here drives Aravis's fake GigE Vision camera.
pytestmark = pytest.mark.genicam


@pytest.fixture
def world():
    world = default_world(3)
    world.camera = WorldCamera(width_px=320, height_px=256, fu=320.0, fv=320.0, skew=0.0, u0=159.5, v0=127.5)
    return world


def pair_skews_ms(world, right_clock_offset_ns: int, pairs: int = 5) -> list[float]:
    from drivers.genicam import GenicamCamera, grab_together
    from fakes.genicam_sim import GenicamSimulator

    address = second_loopback_address()
    with (
        GenicamSimulator(world, serial="LEFT1"),
        GenicamSimulator(world, serial="RIGHT1", address=address, clock_offset_ns=right_clock_offset_ns),
        GenicamCamera(serial="LEFT1") as left,
        GenicamCamera(serial="RIGHT1") as right,
    ):
        grab_together([left, right])  # the streams' first frames (set-up) are not what is measured
        skews = []
        for _ in range(pairs):
            left_frame, right_frame = grab_together([left, right])
            assert left_frame.metadata["camera_id"] == "genicam-LEFT1" and right_frame.metadata["camera_id"] == "genicam-RIGHT1"
            skews.append((right_frame.metadata["exposed_host_ns"] - left_frame.metadata["exposed_host_ns"]) / 1e6)
    return skews


def test_a_pair_triggered_together_is_exposed_within_a_few_milliseconds(world):
    skews = pair_skews_ms(world, 0)
    # The simulated cameras poll their trigger register every few ms (more on a loaded
    # machine); real ones latch it in µs.
    assert abs(np.median(skews)) < 20.0, skews


def test_a_camera_exposing_late_shows_in_the_measured_skew(world):
    in_step = pair_skews_ms(world, 0)
    late = pair_skews_ms(world, 200_000_000)  # the right camera's frames stamped 200 ms later
    assert abs(np.median(late) - np.median(in_step) - 200.0) < 40.0, (in_step, late)


def test_free_running_needs_a_clock_it_can_relate_to_the_host(world):
    from drivers.genicam import GenicamCamera
    from fakes.genicam_sim import GenicamSimulator

    hour = 3600 * 10**9
    with (
        GenicamSimulator(world, serial="CLOCK1", clock_offset_ns=hour),
        GenicamCamera(serial="CLOCK1", trigger="free-running") as camera,
        pytest.raises(CameraError, match=r'cannot be told fresh from stale.*use trigger = "software"'),
    ):
        camera.grab()
