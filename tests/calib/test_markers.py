import numpy as np

from calib.wand.markers import detect_blobs, label_markers
from fakes.wand import WandImaging, paper_rig, render_wand, wand_trajectory


def test_rendered_markers_are_found_and_labelled_to_a_tenth_of_a_pixel():
    rig = paper_rig()
    frames = render_wand(
        rig, wand_trajectory(60, seed=1), WandImaging(drop_probability=0, occlusion_probability=0, stray_probability=0, seed=3)
    )
    errors = []
    for image, truth in zip(frames.left + frames.right, frames.true_left + frames.true_right, strict=True):
        labelled, reason = label_markers(detect_blobs(image))
        inside = np.all((truth > 3) & (truth < 509))
        if inside:
            assert labelled is not None, reason
            errors.append(labelled - truth)
    errors = np.array(errors)
    assert len(errors) > 60
    assert np.sqrt(np.mean(errors**2)) < 0.1


def test_missing_stray_and_ambiguous_markers_are_named():
    A, B, C = np.array([100.0, 100.0]), np.array([300.0, 200.0]), np.array([400.0, 250.0])
    labelled, reason = label_markers(np.array([C, A, B]))
    np.testing.assert_allclose(labelled, [A, B, C])
    assert label_markers(np.array([A, B]))[1] == "missing marker (2 of 3 seen)"
    stray = np.array([50.0, 400.0])
    labelled, _ = label_markers(np.array([A, stray, C, B]))
    np.testing.assert_allclose(labelled, [A, B, C])
    twin = A + np.array([0.0, 300.0])
    _, reason = label_markers(np.array([A, B, C, twin, twin + (B - A), twin + (C - A)]))
    assert reason.startswith("ambiguous")
    assert label_markers(np.array([A, (A + C) / 2, C]))[1] == "no collinear triple with AB:BC near 2"


def observations(rig, poses, seed=0):
    from calib.wand.markers import detect_blobs, label_markers

    frames = render_wand(rig, poses, WandImaging(seed=seed))
    views = []
    for images in (frames.left, frames.right):
        labelled = [label_markers(detect_blobs(image))[0] for image in images]
        views.append(np.array([one if one is not None else np.full((3, 2), np.nan) for one in labelled]))
    return views


def test_rendered_wand_frames_calibrate_the_stereo_rig():
    from calib.wand.calibration import calibrate

    rig = paper_rig()
    left, right = observations(rig, wand_trajectory(160, seed=4, spread_mm=(350.0, 200.0, 400.0)))
    result = calibrate([left, right], 750.6, [rig.left.size_px, rig.right.size_px], seed=2)
    assert abs(result.K[0][0, 0] - 1200.0) / 1200.0 < 5e-3
    assert abs(result.K[1][0, 0] - 1200.0) / 1200.0 < 5e-3
    np.testing.assert_allclose(result.R[1], rig.R, atol=3e-3)
    assert np.linalg.norm(result.T[1] - rig.T) / np.linalg.norm(rig.T) < 5e-3
    assert result.wand_score < 0.2


def test_degenerate_wand_motions_are_named():
    import pytest

    from calib import DegenerateMotionError
    from calib.wand.calibration import calibrate

    rig = paper_rig()
    left, right = observations(rig, wand_trajectory(80, seed=5, spread_mm=(350.0, 200.0, 400.0), rotate=False))
    with pytest.raises(DegenerateMotionError, match="only translated"):
        calibrate([left, right], 750.6, [(512, 512), (512, 512)])
    baseline = rig.right.centre_mm / np.linalg.norm(rig.right.centre_mm)
    poses = wand_trajectory(80, seed=6, spread_mm=(300.0, 200.0, 400.0), rotate=False)
    centres = poses.mean(axis=1)
    offsets = (np.array([0.0, 2.0 / 3.0, 1.0]) - 0.5) * 750.6
    parallel = centres[:, None, :] + offsets[None, :, None] * baseline
    left, right = observations(rig, parallel)
    with pytest.raises(DegenerateMotionError, match="parallel to the baseline"):
        calibrate([left, right], 750.6, [(512, 512), (512, 512)])


def test_a_wand_carried_by_the_translation_stage_is_reported_as_only_translated():
    import pytest

    from calib import DegenerateMotionError
    from calib.wand.calibration import calibrate
    from fakes.wand import stage_carried_wand

    rng = np.random.default_rng(3)
    positions = rng.uniform([-300, -200, -300], [300, 200, 300], size=(60, 3))
    left, right = observations(paper_rig(), stage_carried_wand(positions))
    with pytest.raises(DegenerateMotionError, match="only translated"):
        calibrate([left, right], 750.6, [(512, 512), (512, 512)])
