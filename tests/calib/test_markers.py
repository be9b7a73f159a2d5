import numpy as np

from calib.markers import detect_blobs, label_markers
from fakes.wand import WandImaging, paper_rig, render_wand, wand_trajectory


def test_rendered_markers_are_found_and_labelled_to_a_tenth_of_a_pixel():
    rig = paper_rig()
    frames = render_wand(rig, wand_trajectory(60, seed=1), WandImaging(drop_probability=0, occlusion_probability=0, stray_probability=0, seed=3))
    errors = []
    for image, truth in zip(frames.left + frames.right, frames.true_left + frames.true_right):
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
