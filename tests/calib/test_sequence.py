import dataclasses
import re

import cv2
import numpy as np
import pytest

from calib import DegenerateMotionError
from calib.selfcal.sequence import calibrate_sequence
from fakes.camera import FakeCamera
from fakes.sequences import random_translation_groups, render_sequence
from fakes.world import WorldCamera, default_world

TRUTH = np.array([640.0, 640.0, 0.2, 319.5, 255.5])


def small_world(seed):
    world = default_world(seed)
    world.camera = WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.2, u0=319.5, v0=255.5)
    return world


@pytest.fixture(scope="module")
def triples():
    world = small_world(11)
    return world, render_sequence(world, random_translation_groups(6, seed=11, group_size=3))


def test_a_rendered_sequence_gives_the_camera_within_the_benchmark_tolerance():
    world = small_world(7)
    frames = render_sequence(world, random_translation_groups(8, seed=7))
    events = []
    result = calibrate_sequence(frames, with_distortion=False, progress=lambda *event: events.append(event))
    error = result.refined.parameters() - TRUTH
    assert np.all(np.abs(error[:2]) < 1e-3 * TRUTH[:2]), error
    stages = list(dict.fromkeys(stage for stage, _, _ in events))
    assert stages[:4] == ["tracking features", "refining", "tracking through the refined model (pass 1)", "refining (pass 1)"]
    assert set(stages[4:]) <= {f"{stage} (pass {n})" for n in range(2, 6) for stage in ("tracking through the refined model", "refining")}
    assert events[-1] == ("refining", 1, 1)
    assert ("tracking features", 7, 8) in events
    assert np.all(np.abs(error[3:]) < 1.0), error
    assert result.frames_used == 24 and result.frames_rejected == 0 and result.messages == []
    assert result.refined.rms_px < 0.1
    assert all(frame.tracked > 100 for frame in result.frames if frame.role == "move")


def test_bad_frames_are_rejected_by_name_and_the_calibration_goes_on(triples):
    world, frames = triples
    frames = list(frames)
    black = frames[2]
    frames[2] = dataclasses.replace(black, image=np.zeros_like(black.image))
    blurred = frames[5]
    frames[5] = dataclasses.replace(blurred, image=cv2.GaussianBlur(blurred.image, (0, 0), 4.0))
    turned = frames[9]
    world.mount = world.mount.model_copy(update={"rotation_deg": tuple(np.add(world.mount.rotation_deg, (0.3, 0.0, 0.0)))})
    world.stage_position_mm = tuple(turned.stage_position_mm)
    frames[9] = dataclasses.replace(turned, image=FakeCamera(world).grab().image)
    stale = frames[13]  # a camera that handed back the frame before it (its base) again
    frames[13] = dataclasses.replace(stale, image=frames[12].image.copy())
    result = calibrate_sequence(frames, with_distortion=False)
    reasons = {frame.name: frame.reason for frame in result.frames if not frame.used}
    assert set(reasons) == {black.name, blurred.name, turned.name, stale.name}
    assert reasons[black.name].startswith("black")
    assert reasons[blurred.name].startswith("blurred")
    assert "does not fit a pure translation" in reasons[turned.name]
    turn = re.search(
        r"the camera turned by (\d\.\d+) degrees \(about its x ([-+]\d\.\d+), y ([-+]\d\.\d+), z ([-+]\d\.\d+)\)", reasons[turned.name]
    )
    assert turn is not None, reasons[turned.name]
    assert float(turn.group(1)) == pytest.approx(0.3, abs=0.03)  # the mount was turned 0.3 degrees for that frame
    assert "a loose mount, or a stage that tilts as it moves" in reasons[turned.name]
    moved = np.linalg.norm(np.asarray(stale.stage_position_mm) - np.asarray(frames[12].stage_position_mm))
    assert reasons[stale.name].startswith(f"shows no motion relative to {frames[12].name} although the stage moved {moved:.1f} mm")
    assert "stale camera buffer" in reasons[stale.name]
    assert result.messages[0].startswith("4 of 24 frames rejected: ")
    assert result.messages[-1] == "calibrated from 6 of 6 groups"
    error = result.refined.parameters() - TRUTH
    assert np.all(np.abs(error[:2]) < 2e-3 * TRUTH[:2]) and np.all(np.abs(error[3:]) < 2.0), error


def test_too_few_usable_groups_are_an_error_that_names_the_rejections():
    world = small_world(3)
    frames = render_sequence(world, random_translation_groups(5, seed=3))
    frames[1] = dataclasses.replace(frames[1], image=np.full_like(frames[1].image, 255))
    with pytest.raises(DegenerateMotionError, match=r"4 orthogonal pairs given.*frame 1: saturated"):
        calibrate_sequence(frames)


def test_malformed_sequences_name_the_group(triples):
    _, frames = triples
    with pytest.raises(ValueError, match="group 1 has 2 base frames"):
        calibrate_sequence([frames[0], dataclasses.replace(frames[1], role="base"), *list(frames[2:])])
    second_move = frames[2].stage_position_mm - frames[0].stage_position_mm
    skewed = dataclasses.replace(frames[1], stage_position_mm=frames[1].stage_position_mm + 0.05 * second_move)
    with pytest.raises(ValueError, match=r"group 1: the stage moves of its frames are .* not orthogonal"):
        calibrate_sequence([frames[0], skewed, *list(frames[2:])])
    with pytest.raises(ValueError, match="group 2 has 1 moved frames"):
        calibrate_sequence(list(frames[:4]) + list(frames[4:6]))
