"""Every export read back with the reader a user would use, projecting as the calibration does."""

import ast

import cv2
import numpy as np
import pytest
import yaml

from calib import SelfcalMethod, SequenceCalibration, calibrate_translation_groups, camera_matrix
from fakes.point_scene import simulate_motion_set
from rig.calibration import selfcal_result
from rig.export import ExportError, ExportFormat, export, exported_model
from rig.records import SelfcalResult

SIZE = (1920, 1200)


@pytest.fixture(scope="module")
def result():
    truth = camera_matrix(1400.0, 1395.0, 0.8, 960.0, 600.0)
    scene = simulate_motion_set(
        truth, (0, 0, SIZE[0] - 1, SIZE[1] - 1), 8, seed=2, points_per_group=40, noise_px=0.05, distortion=[-0.15, 0.04, 0.0008, -0.0006]
    )
    solved = calibrate_translation_groups(scene.groups, image_size=SIZE, with_distortion=True)
    sequence = SequenceCalibration(
        linear=solved.linear, refined=solved.refined, image_size=SIZE, observations=list(scene.groups), with_distortion=True
    )
    return selfcal_result(sequence, SelfcalMethod.REFINED, zero_skew=sequence.refit_without_skew())


@pytest.fixture(scope="module")
def points():
    rng = np.random.default_rng(0)
    return np.column_stack([rng.uniform(-600, 600, 300), rng.uniform(-400, 400, 300), rng.uniform(900, 1500, 300)])


def expected_pixels(result, points, keep_skew=False):
    model, _ = exported_model(result, keep_skew)
    return model.project(points)


def opencv_pixels(K, distortion, points):
    pixels, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), np.asarray(K, float), np.asarray(distortion, float))
    return pixels.reshape(-1, 2)


def test_the_zero_skew_refit_is_what_exports_carry_and_its_cost_is_said(result):
    refit = result.zero_skew
    assert refit.skew == 0.0 and refit.std["skew"] == 0.0 and result.skew > 0.5
    assert refit.rms_increase_px > 0 and refit.rms_reprojection_px == pytest.approx(result.rms_reprojection_px + refit.rms_increase_px)
    assert "held at 0 and the model refitted" in exported_model(result)[1]


def test_opencv_export_reads_back_with_file_storage(result, points, tmp_path):
    note = export(result, "opencv", tmp_path / "camera.yaml")
    storage = cv2.FileStorage(str(tmp_path / "camera.yaml"), cv2.FILE_STORAGE_READ)
    K, D = storage.getNode("camera_matrix").mat(), storage.getNode("distortion_coefficients").mat()
    assert K[0, 1] == 0.0 and D.shape == (1, 5) and int(storage.getNode("image_width").real()) == SIZE[0]
    np.testing.assert_allclose(opencv_pixels(K, D, points), expected_pixels(result, points), atol=1e-6)
    assert "RMS" in note
    export(result, "opencv", tmp_path / "skewed.yaml", keep_skew=True)
    skewed = cv2.FileStorage(str(tmp_path / "skewed.yaml"), cv2.FILE_STORAGE_READ)  # kept alive while its nodes are read
    assert skewed.getNode("camera_matrix").mat().tolist() == result.K


def test_ros_camera_info_reads_back_with_pyyaml(result, points, tmp_path):
    export(result, ExportFormat.ROS, tmp_path / "camera_info.yaml", camera_name="rig_cam")
    info = yaml.safe_load((tmp_path / "camera_info.yaml").read_text())
    assert (info["image_width"], info["image_height"], info["camera_name"]) == (*SIZE, "rig_cam")
    assert info["distortion_model"] == "plumb_bob" and info["rectification_matrix"]["data"] == np.eye(3).ravel().tolist()
    K = np.reshape(info["camera_matrix"]["data"], (3, 3))
    P = np.reshape(info["projection_matrix"]["data"], (3, 4))
    np.testing.assert_array_equal(P[:, :3], K)
    np.testing.assert_allclose(
        opencv_pixels(K, info["distortion_coefficients"]["data"], points), expected_pixels(result, points), atol=1e-6
    )


def test_kalibr_camchain_reads_back_with_pyyaml(result, points, tmp_path):
    export(result, "kalibr", tmp_path / "camchain.yaml")
    camera = yaml.safe_load((tmp_path / "camchain.yaml").read_text())["cam0"]
    assert camera["camera_model"] == "pinhole" and camera["distortion_model"] == "radtan" and camera["resolution"] == list(SIZE)
    fu, fv, pu, pv = camera["intrinsics"]
    K = camera_matrix(fu, fv, 0.0, pu, pv)
    np.testing.assert_allclose(opencv_pixels(K, camera["distortion_coeffs"], points), expected_pixels(result, points), atol=1e-6)


def test_colmap_cameras_txt_reads_back_with_its_half_pixel_convention(result, points, tmp_path):
    export(result, "colmap", tmp_path / "cameras.txt")
    lines = [line for line in (tmp_path / "cameras.txt").read_text().splitlines() if not line.startswith("#")]
    assert len(lines) == 1
    camera_id, model, width, height, *params = lines[0].split()
    assert (camera_id, model, int(width), int(height)) == ("1", "OPENCV", *SIZE)
    fx, fy, cx, cy, k1, k2, p1, p2 = map(float, params)
    # COLMAP's pixel centres sit at +0.5: its projections are ours + 0.5.
    colmap = opencv_pixels(camera_matrix(fx, fy, 0.0, cx, cy), [k1, k2, p1, p2], points)
    np.testing.assert_allclose(colmap - 0.5, expected_pixels(result, points), atol=1e-6)


def test_mrcal_cameramodel_reads_back_as_its_documented_literal(result, points, tmp_path):
    export(result, "mrcal", tmp_path / "camera.cameramodel")
    text = "\n".join(line for line in (tmp_path / "camera.cameramodel").read_text().splitlines() if not line.lstrip().startswith("#"))
    model = ast.literal_eval(text)
    assert model["lensmodel"] == "LENSMODEL_OPENCV4" and model["imagersize"] == list(SIZE) and model["extrinsics"] == [0.0] * 6
    fx, fy, cx, cy, *distortion = model["intrinsics"]
    pixels = opencv_pixels(camera_matrix(fx, fy, 0.0, cx, cy), distortion, points)
    np.testing.assert_allclose(pixels, expected_pixels(result, points), atol=1e-6)


def test_json_export_is_the_whole_record(result, tmp_path):
    export(result, "json", tmp_path / "camera.json")
    loaded = SelfcalResult.load(tmp_path / "camera.json")
    assert loaded == result and len(loaded.covariance) == 9


def test_impossible_exports_are_refused_with_the_fix(result, tmp_path):
    with pytest.raises(ExportError, match="--keep-skew is only for --export opencv"):
        export(result, "ros", tmp_path / "x.yaml", keep_skew=True)
    with pytest.raises(ExportError, match="--export must be one of opencv, ros, kalibr, colmap, mrcal, json, got 'png'"):
        export(result, "png", tmp_path / "x.png")
    linear = result.model_copy(update={"zero_skew": None, "method": SelfcalMethod.LINEAR})
    with pytest.raises(ExportError, match="without --method linear"):
        export(linear, "ros", tmp_path / "x.yaml")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


FILE_NAMES = {
    "opencv": "camera.yaml",
    "ros": "camera_info.yaml",
    "kalibr": "camchain.yaml",
    "colmap": "cameras.txt",
    "mrcal": "camera.cameramodel",
    "json": "camera.json",
}


@pytest.mark.parametrize("fmt", list(FILE_NAMES))
def test_every_format_reads_back_as_the_camera_it_wrote(result, points, tmp_path, fmt):
    from rig.export import load_camera_model

    path = tmp_path / FILE_NAMES[fmt]
    export(result, fmt, path)
    model, said = load_camera_model(path)
    expected = result.camera_model() if fmt == "json" else exported_model(result)[0]
    assert model.image_size == expected.image_size and str(path) in said
    np.testing.assert_allclose(model.K, expected.K, rtol=1e-15, atol=1e-12)
    np.testing.assert_allclose(model.lens_coefficients, expected.lens_coefficients, rtol=1e-15, atol=1e-18)
    np.testing.assert_allclose(model.project(points), expected.project(points), atol=1e-9)
    if fmt == "json":  # the whole record: the covariance comes back too
        np.testing.assert_array_equal(model.covariance, expected.covariance)
        assert "with its covariance" in said
    else:
        assert model.covariance is None and "no covariance" in said


def test_the_opencv_export_keeping_the_skew_reads_back_with_it(result, tmp_path):
    from rig.export import load_camera_model

    export(result, "opencv", tmp_path / "skewed.yaml", keep_skew=True)
    model, _ = load_camera_model(tmp_path / "skewed.yaml")
    assert model.K[0, 1] == result.skew and model.K.tolist() == result.K


def test_a_camera_file_that_is_none_of_the_formats_is_one_line(tmp_path):
    from rig.export import load_camera_model

    for name, text in (
        ("notes.txt", "just some notes\n"),
        ("cameras.txt", "# Camera list\n1 SIMPLE_RADIAL 640 480 500 320 240 0.1\n"),
        ("camera.cameramodel", "{'lensmodel': 'LENSMODEL_SPLINED_STEREOGRAPHIC_order=3', 'intrinsics': [1, 2]}\n"),
        ("camchain.yaml", "cam0:\n  camera_model: omni\n"),
    ):
        (tmp_path / name).write_text(text)
        with pytest.raises(ExportError) as raised:
            load_camera_model(tmp_path / name)
        assert str(tmp_path / name) in str(raised.value) and "\n" not in str(raised.value)


LENS_FAMILIES = {
    "opencv4": ("opencv", [-0.21, 0.05, 0.0007, -0.0004]),
    "opencv5": ("opencv", [-0.28, 0.09, 0.0003, 0.0002, -0.015]),
    "opencv8": ("opencv", [-0.31, 0.12, 0.0005, -0.0003, 0.01, 0.05, 0.02, 0.004]),
    "opencv12": ("opencv", [-0.25, 0.07, 0.0004, -0.0002, 0.0, 0.02, 0.0, 0.0, 0.001, -0.0002, -0.0008, 0.0001]),
    "fisheye": ("fisheye", [0.06, -0.012, 0.003, -0.0005]),
}
CARRIED = {
    "opencv": {"opencv4", "opencv5", "opencv8", "opencv12", "fisheye"},
    "ros": {"opencv4", "opencv5", "opencv8", "fisheye"},
    "kalibr": {"opencv4", "fisheye"},
    "colmap": {"opencv4", "opencv5", "opencv8", "fisheye"},
    "mrcal": {"opencv4", "opencv5", "opencv8", "opencv12"},
}


@pytest.mark.parametrize("family", list(LENS_FAMILIES))
@pytest.mark.parametrize("fmt", list(CARRIED))
def test_every_format_carries_the_lens_models_it_names_and_refuses_the_rest_by_name(fmt, family, tmp_path):
    from calib.camera import CameraModel
    from rig.export import load_camera_model, write_camera

    lens_model, coefficients = LENS_FAMILIES[family]
    model = CameraModel(camera_matrix(820.0, 815.0, 0.0, 640.3, 401.7), np.asarray(coefficients), (1280, 800), lens_model=lens_model)
    path = tmp_path / FILE_NAMES[fmt]
    if family not in CARRIED[fmt]:
        able = ", ".join(f for f in CARRIED if family in CARRIED[f])
        with pytest.raises(ExportError, match=rf"^{fmt} cannot carry .*; export this camera as {able} or json$"):
            write_camera(model, fmt, path)
        assert not path.exists()
        return
    write_camera(model, fmt, path)
    read, _ = load_camera_model(path)
    assert read.lens_model == lens_model and read.image_size == model.image_size
    rng = np.random.default_rng(5)
    theta = np.radians(rng.uniform(0.0, 70.0 if lens_model == "fisheye" else 35.0, 300))
    azimuth = rng.uniform(0.0, 2 * np.pi, 300)
    points = np.column_stack([np.sin(theta) * np.cos(azimuth), np.sin(theta) * np.sin(azimuth), np.cos(theta)]) * 1000.0
    np.testing.assert_allclose(read.project(points), model.project(points), atol=0.01)  # the bound; here to 1e-9
    np.testing.assert_allclose(read.project(points), model.project(points), atol=1e-9)
