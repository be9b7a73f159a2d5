"""A lens the model cannot represent is named, not hidden behind a healthy RMS: a wide lens
with an r^6 term, calibrated with k1 k2 p1 p2, biases the focal length many sigma while the
RMS stays near the noise; the residuals' radial pattern gives it away, and the calibration
says so (the report draws it). With ``[calibration] lens_model = "auto"`` (the default) the
same pattern grows the model to k3, which removes the bias; a narrow lens keeps four."""

import pytest
from typer.testing import CliRunner

from fakes.world import WorldCamera, default_world
from rig.cli import app
from tests.rig.small_sessions import calibrated_session

runner = CliRunner()
NARROW = (-0.05, 0.01, 0.0, 0.0, 0.0)
WIDE = (-0.28, 0.09, 0.0003, 0.0002, -0.015)  # k3 = -0.015


def calibrated(tmp_path, distortion, lens_model=None):
    world = default_world(5)
    world.camera = WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.2, u0=319.5, v0=255.5, distortion=distortion)
    chosen = "" if lens_model is None else f'\n[calibration]\nlens_model = "{lens_model}"\n'
    return calibrated_session(tmp_path, world, chosen)


@pytest.mark.parametrize(
    ("lens", "distortion", "lens_model", "refined_with", "adequate"),
    [
        ("narrow, chosen", NARROW, None, "opencv4", True),
        ("wide with an r^6 term, chosen", WIDE, None, "opencv5", True),
        ("wide with an r^6 term, held at k1 k2 p1 p2", WIDE, "opencv4", "opencv4", False),
    ],
)
def test_the_lens_model_is_chosen_by_the_data_and_named_when_it_is_not_enough(
    tmp_path, lens, distortion, lens_model, refined_with, adequate
):
    said, result, out = calibrated(tmp_path, distortion, lens_model)
    check = result["lens_check"]
    assert check["adequate"] is adequate and check["dof"] == 8
    assert check["lens_model"] == refined_with
    assert len(result["distortion"]) == {"opencv4": 4, "opencv5": 5}[refined_with]
    # The table prints the lens under K, each coefficient with its 1-sigma, as calibration.json has them.
    cells = " ".join(said.replace("│", " ").split())
    k1 = result["distortion"]["k1"]
    assert f"lens {refined_with} k1 {k1:+.6f} {result['std_total']['k1']:.6f} {result['std_statistical']['k1']:.6f}" in cells, said
    warned = "the lens needs more than k1 k2 p1 p2: the residuals' radial component varies with the radius" in said
    assert warned is not adequate, said
    if lens_model is None:  # chosen: calibration.json says which model and why, and a grown one is said
        assert (check["chosen_because"] in said) is (refined_with != "opencv4")
        because = "k3 significant" if refined_with == "opencv5" else "the residuals show no radial pattern"
        assert because in check["chosen_because"]
        z = (result["fu"] - 640.0) / result["std_statistical"]["fu"]
        assert abs(z) <= 3, f"fu {result['fu']:.4f}, {z:.1f} sigma from the truth"
    else:
        assert check["chosen_because"] is None
    assert (out / "report" / "residual_against_radius.png").exists()
    if refined_with == "opencv5":  # an export carries k3, or is refused by a format that cannot
        import cv2

        written = runner.invoke(app, ["export", str(out), "--format", "opencv", "--out", str(tmp_path / "camera.yaml")])
        assert written.exit_code == 0, written.output
        storage = cv2.FileStorage(str(tmp_path / "camera.yaml"), cv2.FILE_STORAGE_READ)
        coefficients = storage.getNode("distortion_coefficients").mat().ravel()
        assert len(coefficients) == 5 and abs(coefficients[4] - result["zero_skew"]["distortion"]["k3"]) < 1e-12
        refused = runner.invoke(app, ["export", str(out), "--format", "kalibr", "--out", str(tmp_path / "camchain.yaml")])
        assert refused.exit_code != 0 and "kalibr cannot carry k1 k2 p1 p2 k3; export this camera as opencv" in refused.output
        assert not (tmp_path / "camchain.yaml").exists()


FISHEYE = (0.02, -0.005, 0.001, 0.0)  # Kannala-Brandt k1..k4


def test_a_fisheye_is_told_by_its_field_refined_as_one_and_exported_only_where_a_format_carries_it(tmp_path):
    # 150 degrees on the diagonal of 640x512 (f = 313): auto finds the equidistant field,
    # starts through it and refines the fisheye, and every record and export says fisheye.
    import cv2
    import yaml

    world = default_world(5)
    world.camera = WorldCamera(
        width_px=640, height_px=512, fu=313.0, fv=313.0, skew=0.2, u0=319.5, v0=255.5, distortion=FISHEYE, lens_model="fisheye"
    )
    said, result, out = calibrated_session(tmp_path, world)
    assert result["lens_model"] == "fisheye" and set(result["distortion"]) == {"k1", "k2", "k3", "k4"}
    assert result["zero_skew"]["lens_model"] == "fisheye"
    check = result["lens_check"]
    assert check["lens_model"] == "fisheye" and check["adequate"], said
    assert "closest to homographies through an equidistant lens" in check["chosen_because"] and check["chosen_because"] in said
    # The fisheye's focal length comes out a few thousandths of a percent short of the truth on
    # every render (benchmarks/lens_models.py: up to 0.0033 %, 2.6 statistical sigma; here 3.5):
    # within the 0.05 % and the total 1-sigma (the stage's stated uncertainty with it).
    for name, truth in zip(("fu", "fv", "u0", "v0"), (313.0, 313.0, 319.5, 255.5), strict=True):
        z = (result[name] - truth) / result["std_total"][name]
        print(name, result[name] - truth, result["std_statistical"][name], result["std_total"][name])
        assert abs(z) <= 3, f"{name} {result[name]:.4f}, {z:.1f} total sigma from the truth"
    assert abs(result["fu"] / 313.0 - 1) < 0.0005 and abs(result["fv"] / 313.0 - 1) < 0.0005
    assert abs(result["distortion"]["k1"] - FISHEYE[0]) < 0.005
    assert (out / "report" / "lens_distortion.png").exists()

    written = runner.invoke(app, ["export", str(out), "--format", "opencv", "--out", str(tmp_path / "camera.yaml")])
    assert written.exit_code == 0, written.output
    storage = cv2.FileStorage(str(tmp_path / "camera.yaml"), cv2.FILE_STORAGE_READ)
    assert storage.getNode("distortion_model").string() == "fisheye"
    coefficients = storage.getNode("distortion_coefficients").mat().ravel()
    assert abs(coefficients[0] - result["zero_skew"]["distortion"]["k1"]) < 1e-12
    ros = runner.invoke(app, ["export", str(out), "--format", "ros", "--out", str(tmp_path / "camera_info.yaml")])
    assert ros.exit_code == 0, ros.output
    assert yaml.safe_load((tmp_path / "camera_info.yaml").read_text())["distortion_model"] == "equidistant"
    refused = runner.invoke(app, ["export", str(out), "--format", "mrcal", "--out", str(tmp_path / "camera.cameramodel")])
    assert refused.exit_code != 0 and "mrcal cannot carry" in refused.output, refused.output
    assert not (tmp_path / "camera.cameramodel").exists()


PRISM = (-0.05, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.002, -0.001, 0.0015, 0.0005)  # a narrow lens with s1..s4


def test_a_thin_prism_lens_turns_the_residuals_with_direction_and_auto_adds_s1_to_s4(tmp_path):
    # Held at k1 k2 p1 p2 the residuals turn with the direction, which no radial term holds, and
    # the calibration names it; auto adds the thin prism's four and the pattern is gone.
    (tmp_path / "held").mkdir()
    (tmp_path / "auto").mkdir()
    held_said, held, _ = calibrated(tmp_path / "held", PRISM, "opencv4")
    assert not held["lens_check"]["adequate"]
    assert "the residuals turn with the direction around the principal point" in held_said
    said, result, out = calibrated(tmp_path / "auto", PRISM)
    check = result["lens_check"]
    assert check["lens_model"] == "opencv12" and check["adequate"], said
    assert "s1 s2 s3 s4 significant" in check["chosen_because"]
    truth = dict(zip(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"), PRISM, strict=True))
    for name in ("s1", "s2", "s3", "s4"):
        z = (result["distortion"][name] - truth[name]) / result["std_statistical"][name]
        assert abs(z) <= 3, f"{name} {result['distortion'][name]:+.5f} against {truth[name]:+.5f}: {z:.1f} sigma"
    z = (result["fu"] - 640.0) / result["std_statistical"]["fu"]
    assert abs(z) <= 3, f"fu {result['fu']:.4f}, {z:.1f} sigma from the truth"
    import cv2

    written = runner.invoke(app, ["export", str(out), "--format", "opencv", "--out", str(tmp_path / "camera.yaml")])
    assert written.exit_code == 0, written.output
    # The FileStorage must outlive its nodes: a node read from a released one is an assertion.
    storage = cv2.FileStorage(str(tmp_path / "camera.yaml"), cv2.FILE_STORAGE_READ)
    coefficients = storage.getNode("distortion_coefficients").mat().ravel()
    storage.release()
    assert len(coefficients) == 12 and abs(coefficients[8] - result["zero_skew"]["distortion"]["s1"]) < 1e-12
