"""A session's frames are read from their files when the calibration needs them, within a
budget of decoded frames, and calibrate exactly as the same frames held in memory."""

import numpy as np

from calib import CapturedFrame, calibrate_sequence
from rig import calibration, decoding
from rig.records import SessionDirectory


def test_streamed_frames_calibrate_as_frames_in_memory_whatever_the_budget(noise_free_session, monkeypatch):
    _, _, reference = noise_free_session
    session = SessionDirectory(reference)
    results, reads = {}, {}
    for budget in (1, 10**9):  # nothing kept decoded; every frame kept
        monkeypatch.setattr(decoding, "DECODED_FRAMES_BUDGET_BYTES", budget)
        frames = calibration.load_frames(session)
        results[budget] = calibrate_sequence(frames)
        reads[budget] = frames[0]._decoded.reads
    in_memory = [CapturedFrame(f.image.copy(), f.stage_position_mm, f.group, f.role, f.name) for f in frames]
    expected = calibrate_sequence(in_memory).refined.parameters()
    for result in results.values():
        np.testing.assert_array_equal(result.refined.parameters(), expected)
    assert reads[10**9] == len(frames)  # each file decoded once
    assert reads[1] > 2 * len(frames)  # read again by every tracking pass


def test_a_prefetch_decodes_within_the_budget_and_leaves_a_damaged_file_to_its_reader(noise_free_session, tmp_path):
    import pytest

    from rig.decoding import DecodedFrames
    from rig.records import SessionError

    _, _, reference = noise_free_session
    paths = [reference / r.image for r in SessionDirectory(reference).frames()]
    one_frame = decoding.read_image(paths[0]).nbytes
    decoded = DecodedFrames(budget_bytes=3 * one_frame)
    decoded.prefetch(paths).join(timeout=60)
    assert decoded.reads == 3  # as many as the budget holds, then it stops
    decoded.image(paths[1])
    assert decoded.reads == 3  # already decoded: not read again
    damaged = tmp_path / "damaged.png"
    damaged.write_bytes(b"not a png")
    fresh = DecodedFrames()
    thread = fresh.prefetch([damaged, *paths[:2]])
    thread.join(timeout=60)
    assert not thread.is_alive() and fresh.reads == 0  # it stopped at the damaged file, quietly
    with pytest.raises(SessionError, match="cannot be read as an image"):
        fresh.image(damaged)


def test_a_session_prefetch_decodes_its_calibration_frames_and_nothing_of_a_session_it_cannot_read(noise_free_session, tmp_path):
    import json
    import shutil

    from rig.decoding import DecodedFrames

    _, _, reference = noise_free_session
    copy = tmp_path / "session"
    shutil.copytree(reference, copy)
    lines = (copy / "frames.jsonl").read_text().splitlines()
    extra = json.loads(lines[-1]) | {"role": "extra", "group": None}  # a frame a script grabbed outside the groups
    (copy / "frames.jsonl").write_text("\n".join([*lines[:-1], json.dumps(extra)]) + "\n")
    wanted = [frame._path for frame in calibration.load_frames(SessionDirectory(copy))]
    assert len(wanted) == len(lines) - 1
    decoded = DecodedFrames(budget_bytes=10**9)
    decoded.prefetch_session(copy).join(timeout=60)
    assert decoded.reads == len(wanted)
    for path in wanted:
        decoded.image(path)
    assert decoded.reads == len(wanted)  # the calibration finds every frame it reads decoded
    (copy / "frames.jsonl").write_text("{not json\n")
    unreadable = DecodedFrames()
    thread = unreadable.prefetch_session(copy)
    thread.join(timeout=60)
    assert not thread.is_alive() and unreadable.reads == 0  # left for the calibration to report
