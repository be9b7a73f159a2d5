"""rig stage check-geometry on the simulated rig: a crooked stage carrying the camera in front
of a checkerboard, measured as a user would, with the section to paste."""

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from fakes.world import CheckerboardTexture, Mount, Plane, StageImperfection, World, WorldCamera
from rig.cli import app
from rig.storage import write_model_atomic

runner = CliRunner()
INJECTED = {"squareness_deg": (0.1, 0.0, 0.0), "scale_error_percent": (0.0, 0.0, 0.5)}


def board_world(skew: float = 0.0) -> World:
    return World(
        seed=4,
        camera=WorldCamera(width_px=800, height_px=600, fu=800.0, fv=800.0, skew=skew, u0=399.5, v0=299.5),
        mount=Mount(rotation_deg=(2.0, -3.0, 1.5), offset_mm=(150.0, 150.0, 150.0)),
        stage=StageImperfection(**INJECTED),
        planes=[
            Plane(
                name="board",
                center_mm=(0.0, 0.0, 500.0),
                rotation_deg=(10.0, 15.0, 0.0),
                size_mm=(360.0, 270.0),
                texture=CheckerboardTexture(square_mm=30.0, columns=10, rows=7),
            )
        ],
    )


def files_for(tmp_path, world: World):
    write_model_atomic(tmp_path / "world.json", world)
    config = tmp_path / "rig.toml"
    config.write_text(f'[fake]\nworld = "{tmp_path / "world.json"}"\n')
    intrinsics = tmp_path / "camera.yaml"
    storage = cv2.FileStorage(str(intrinsics), cv2.FILE_STORAGE_WRITE)
    storage.write("image_width", world.camera.width_px)
    storage.write("image_height", world.camera.height_px)
    storage.write("camera_matrix", world.camera.K)
    storage.write("distortion_coefficients", np.zeros((1, 5)))
    storage.release()
    return config, intrinsics


@pytest.fixture
def rig_files(tmp_path):
    return files_for(tmp_path, board_world())


def check_geometry(tmp_path, config, intrinsics):
    """``rig stage check-geometry`` as a user runs it: its output, and the measured geometry,
    its 1-sigma and what was injected (squareness in degrees, then scale in percent)."""
    import tomllib

    out = tmp_path / "geometry.toml"
    arguments = ["stage", "check-geometry", "--board", "9x6", "--square-mm", "30", "--intrinsics", str(intrinsics)]
    arguments += ["--travel-mm", "80", "--home", "--centre", "-150,-150,-150", "--out", str(out), "--dry-run", "--config", str(config)]
    result = runner.invoke(app, arguments)
    assert result.exit_code == 0, result.output
    section = tomllib.loads(out.read_text())["stage"]["geometry"]
    measured = np.array([*section["squareness_deg"], *section["scale_error_percent"]])
    sigma = np.array([*section["squareness_sigma_deg"], *section["scale_sigma_percent"]])
    injected = np.array([*INJECTED["squareness_deg"], *INJECTED["scale_error_percent"]])
    return result, out, measured, sigma, injected


def test_check_geometry_recovers_an_injected_squareness_and_scale_within_its_sigma(rig_files, tmp_path):
    config, intrinsics = rig_files
    result, out, measured, sigma, injected = check_geometry(tmp_path, config, intrinsics)
    assert np.all(sigma > 0) and np.all(sigma < [0.02, 0.02, 0.02, 0.02, 0.02, 0.02]), sigma
    # One seeded scene (deterministic): issue 11 asks for the injected values within the check's own 1-sigma.
    assert np.all(np.abs(measured - injected) < sigma), (measured, injected, sigma)
    assert "the intrinsics carry no covariance" in result.output and "[stage.geometry]" in result.output
    # The section pasted into a config is a valid [stage.geometry].
    pasted = tmp_path / "pasted.toml"
    pasted.write_text(out.read_text())
    assert runner.invoke(app, ["config", "check", str(pasted)]).exit_code == 0


def test_check_geometry_refuses_what_it_cannot_do(rig_files, tmp_path):
    config, intrinsics = rig_files
    base = ["stage", "check-geometry", "--square-mm", "30", "--intrinsics", str(intrinsics), "--dry-run", "--config", str(config)]
    result = runner.invoke(app, [*base, "--board", "nine"])
    assert result.exit_code == 1 and "is not COLUMNSxROWS" in result.output
    result = runner.invoke(app, [*base, "--board", "9x6"])  # the dry run's simulator homed, measured around home
    assert result.exit_code == 1 and "outside its soft limits" in result.output
    result = runner.invoke(app, [*base, "--board", "9x6", "--home", "--centre=-10,-150,-150"])
    assert result.exit_code == 1 and "outside its soft limits" in result.output and "--travel-mm" in result.output
    result = runner.invoke(app, [*base, "--board", "7x5", "--home", "--centre=-150,-150,-150"])
    assert result.exit_code == 1 and "no 7x5 checkerboard" in result.output


def test_check_geometry_honours_the_cameras_skew(tmp_path):
    """OpenCV's pose solvers ignore K[0, 1]: with a skew of 0.2 px they measured the 0.1 degree
    squareness as 0.1126 +- 0.0014 degrees. Solved through the calibration's camera model,
    the measurement is within 2 sigma of what was injected."""
    _, _, measured, sigma, injected = check_geometry(tmp_path, *files_for(tmp_path, board_world(skew=0.2)))
    assert np.all(np.abs(measured - injected) < 2 * sigma), (measured, injected, sigma)
