import cv2
import numpy as np
import pytest

from drivers.camera import Camera, CameraError
from drivers.opencv_camera import OpenCVCamera


def write_sequence(folder, count=3):
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, size=(48, 64), dtype=np.uint8) for _ in range(count)]
    for index, image in enumerate(images):
        cv2.imwrite(str(folder / f"img_{index:04d}.png"), image)
    return images


def test_an_image_sequence_plays_frame_by_frame_then_reports_its_end(tmp_path):
    images = write_sequence(tmp_path)
    with OpenCVCamera(str(tmp_path / "img_%04d.png")) as camera:
        assert isinstance(camera, Camera)
        frames = [camera.grab() for _ in images]
        with pytest.raises(CameraError, match="no frame"):
            camera.grab()
    for frame, image in zip(frames, images, strict=True):
        np.testing.assert_array_equal(frame.image, image)
    assert [f.metadata["frame_index"] for f in frames] == [0, 1, 2]
    assert frames[0].timestamp_s <= frames[-1].timestamp_s and frames[0].bit_depth == 8


def test_a_missing_camera_is_one_clear_error(tmp_path):
    with pytest.raises(CameraError, match="cannot open camera"):
        OpenCVCamera(str(tmp_path / "none_%04d.png"))


def test_flushing_drops_the_buffered_frames_before_each_grab_but_never_a_recording(tmp_path):
    images = write_sequence(tmp_path, count=6)
    with OpenCVCamera(str(tmp_path / "img_%04d.png"), flush_frames=1) as camera:
        frames = [camera.grab() for _ in range(3)]
        with pytest.raises(CameraError, match="no frame while flushing"):
            camera.grab()
    for frame, image in zip(frames, images[1::2], strict=True):
        np.testing.assert_array_equal(frame.image, image)
    from rig.devices.cameras import OpenCVCameraConfig, open_opencv

    config = OpenCVCameraConfig(driver="opencv", source=str(tmp_path / "img_%04d.png"))
    assert config.flush_frames == 4  # a live USB camera's default
    with open_opencv(config, None) as recording:  # a recording holds no stale frames: none is skipped
        assert recording.flush_frames == 0
        np.testing.assert_array_equal(recording.grab().image, images[0])
