"""A session's frames are read from their files when the calibration needs them, within a
budget of decoded frames, and calibrate exactly as the same frames held in memory."""

import numpy as np

from calib import CapturedFrame, calibrate_sequence
from rig import calibration
from rig.records import SessionDirectory


def test_streamed_frames_calibrate_as_frames_in_memory_whatever_the_budget(noise_free_session, monkeypatch):
    _, _, reference = noise_free_session
    session = SessionDirectory(reference)
    results, reads = {}, {}
    for budget in (1, 10**9):  # nothing kept decoded; every frame kept
        monkeypatch.setattr(calibration, "DECODED_FRAMES_BUDGET_BYTES", budget)
        frames = calibration.load_frames(session)
        results[budget] = calibrate_sequence(frames)
        reads[budget] = frames[0]._decoded.reads
    in_memory = [CapturedFrame(f.image.copy(), f.stage_position_mm, f.group, f.role, f.name) for f in frames]
    expected = calibrate_sequence(in_memory).refined.parameters()
    for result in results.values():
        np.testing.assert_array_equal(result.refined.parameters(), expected)
    assert reads[10**9] == len(frames)  # each file decoded once
    assert reads[1] > 2 * len(frames)  # read again by every tracking pass
