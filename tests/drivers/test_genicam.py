"""The GenICam driver against a real GigE Vision device on loopback: Aravis's fake camera,
answering discovery, register access (GVCP) and streaming (GVSP) over UDP, its frames rendered
from the simulated world (fakes/genicam_sim.py)."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.camera import CameraError
from fakes.render import Renderer
from fakes.world import WorldCamera, default_world

# Every test here drives Aravis's fake GigE Vision camera.
pytestmark = pytest.mark.genicam


@pytest.fixture
def world():
    world = default_world(3)
    world.camera = WorldCamera(width_px=320, height_px=256, fu=320.0, fv=320.0, skew=0.0, u0=159.5, v0=127.5)
    return world


@pytest.fixture
def simulator(world):
    from fakes.genicam_sim import GenicamSimulator

    with GenicamSimulator(world, serial="TEST42") as simulator:
        yield simulator


def test_discovery_finds_the_camera_with_its_model_serial_and_address(simulator):
    from drivers.genicam import list_cameras

    found = [c for c in list_cameras() if c.serial == "TEST42"]
    assert len(found) == 1
    assert (found[0].vendor, found[0].model, found[0].address, found[0].protocol) == ("Aravis", "Fake", "127.0.0.1", "GigEVision")


def test_settings_round_trip_and_frames_carry_them(simulator):
    from drivers.genicam import GenicamCamera

    with GenicamCamera(serial="TEST42", exposure_us=5000, gain_db=3, pixel_format="Mono16", region=(16, 8, 128, 96)) as camera:
        assert (camera.exposure_us, camera.gain_db, camera.pixel_format, camera.region) == (5000.0, 3.0, "Mono16", (16, 8, 128, 96))
        frame = camera.grab()
    assert frame.image.shape == (96, 128) and frame.image.dtype == np.uint16 and frame.bit_depth == 16
    assert frame.metadata["exposure_us"] == 5000.0 and frame.metadata["gain_db"] == 3.0
    assert frame.metadata["pixel_format"] == "Mono16" and frame.metadata["trigger"] == "software"
    assert frame.image.max() > 255  # 16 bits kept, not squeezed into 8


def test_software_triggered_frames_show_the_world_where_the_stage_is_now(simulator, world):
    from drivers.genicam import GenicamCamera

    renderer = Renderer(world)
    with GenicamCamera(serial="TEST42") as camera:
        first = camera.grab()
        expected = renderer.render(world, noise=False).astype(float)
        assert np.abs(first.image - expected).mean() < 4.0  # the sensor noise only
        world.move_stage(np.add(world.stage_position_mm, (30.0, 0.0, 0.0)))
        moved = camera.grab()
        expected_moved = renderer.render(world, noise=False).astype(float)
        assert np.abs(moved.image - expected_moved).mean() < 4.0
        assert np.abs(moved.image - expected).mean() > 10.0  # not the frame from before the move
    assert moved.metadata["device_frame_id"] > first.metadata["device_frame_id"]
    assert moved.metadata["device_timestamp_ns"] > first.metadata["device_timestamp_ns"]
    assert moved.metadata["frame_index"] == first.metadata["frame_index"] + 1


def test_a_free_running_grab_takes_a_frame_begun_after_the_call(simulator, world):
    from drivers.genicam import GenicamCamera

    renderer = Renderer(world)
    with GenicamCamera(serial="TEST42", trigger="free-running") as camera:
        camera.grab()
        world.move_stage(np.add(world.stage_position_mm, (0.0, 25.0, 0.0)))
        after_move = camera.grab()
    expected = renderer.render(world, noise=False).astype(float)
    assert np.abs(after_move.image - expected).mean() < 4.0


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        (
            {"pixel_format": "Mono12"},
            "PixelFormat Mono12 is not offered; it offers BayerBG8, BayerGB8, BayerGR8, BayerRG8, Mono8, RGB8, Mono16",
        ),
        ({"exposure_us": 1.0}, "exposure time 1 us is outside what it offers, 10 to 1e+07 us"),
        ({"region": (0, 0, 4000, 10)}, "Width 4000 is not offered; it takes 1 to 320 in steps of 1"),
        ({"trigger": "hardware", "trigger_line": "Line3"}, "TriggerSource Line3 is not offered; it offers Line0, Software"),
    ],
)
def test_a_value_the_camera_does_not_offer_is_refused_naming_what_it_offers(simulator, setting, message):
    from drivers.genicam import GenicamCamera

    with pytest.raises(CameraError) as raised:
        GenicamCamera(serial="TEST42", **setting)
    assert str(raised.value) == f"camera genicam-TEST42: {message}"


def test_a_camera_not_found_is_named_beside_those_that_are(simulator):
    from drivers.genicam import GenicamCamera

    with pytest.raises(CameraError) as raised:
        GenicamCamera(serial="NOPE")
    assert str(raised.value) == "no GenICam camera with serial NOPE: seen: Aravis Fake serial TEST42 at 127.0.0.1"


def test_a_camera_that_goes_away_mid_session_fails_the_grab_by_name(world):
    from drivers.genicam import GenicamCamera
    from fakes.genicam_sim import GenicamSimulator

    simulator = GenicamSimulator(world, serial="TEST42").__enter__()
    camera = GenicamCamera(serial="TEST42", frame_timeout_s=0.5)
    try:
        camera.grab()
        simulator.close()  # unplugged
        with pytest.raises(CameraError, match="it was unplugged, lost power, or its link dropped"):
            camera.grab()
    finally:
        camera.close()
        simulator.close()


def test_a_frame_that_lost_packets_is_never_returned_the_trigger_is_repeated(world):
    from drivers.genicam import GenicamCamera
    from fakes.genicam_sim import GenicamSimulator

    with GenicamSimulator(world, serial="LOSSY1", lossy_frames=frozenset({0, 1})), GenicamCamera(serial="LOSSY1") as camera:
        frame = camera.grab()  # the third exposure: the first two arrived with holes
        counts = camera.statistics()
    expected = Renderer(world).render(world, noise=False).astype(float)
    assert np.abs(frame.image - expected).mean() < 4.0  # whole, not a frame with holes
    assert counts["n_missing_packets"] > 0 and counts["n_completed_buffers"] >= 1
    # The stream asked for the lost packets again (Aravis's fake camera does not answer).
    assert counts["n_resend_requests"] > 0 and counts["n_resent_packets"] == 0


def test_frames_that_keep_losing_packets_fail_the_grab_saying_what_to_check(world):
    from drivers.genicam import GenicamCamera
    from fakes.genicam_sim import GenicamSimulator

    with (
        GenicamSimulator(world, serial="LOSSY2", lossy_frames=frozenset({0, 1, 2})),
        GenicamCamera(serial="LOSSY2") as camera,
        pytest.raises(CameraError, match=r"3 frames in a row arrived incomplete \(genicam-LOSSY2: .*check the cable, the MTU"),
    ):
        camera.grab()


def test_a_line_triggered_camera_that_nothing_fires_says_so(simulator):
    from drivers.genicam import GenicamCamera

    with (
        GenicamCamera(serial="TEST42", trigger="hardware", frame_timeout_s=0.3) as camera,
        pytest.raises(CameraError, match=r"no frame within 0.3 s: nothing fired its trigger line \(Line0; \[stage\] trigger_output"),
    ):
        camera.grab()
    assert simulator.frames_rendered == 0  # a camera waiting on its line exposes nothing by itself
