"""``rig stage check-geometry``: measure the stage's axis map with the camera itself.

The camera views a checkerboard of known size; the stage visits the centre, both ends of
each axis and of each diagonal; at every position the board's pose (``cv2.solvePnP`` with
known intrinsics) says where the camera really was, and ``fit_axis_map`` turns those against
the read-backs into squareness and scale with their 1-sigma.

The intrinsics must come from elsewhere (a checkerboard calibration with tilted views):
views related by pure translations share one rotation, which fixes only two of the five
intrinsics (Zhang's constraints are the same for every view), and the self-calibration cannot
separate K from the stage's axis map at all (A = K R M). Their uncertainty, when the file
carries a covariance, is propagated into the result by re-solving with each intrinsic moved
by its 1-sigma.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calib.camera import CameraModel
from calib.errors import CalibrationError
from calib.geometry.board import Checkerboard, camera_centres_mm, find_corners
from calib.progress import ProgressCallback, no_progress
from calib.selfcal.stage_geometry import AxisMapFit, fit_axis_map
from drivers.stage import LimitViolation
from rig.devices.models import AxisConfig, StageGeometryConfig
from rig.hardware import Rig

AXIS_PAIRS = ((0, 1), (0, 2), (1, 2))


def check_positions(centre_mm: Sequence[float], travel_mm: float, axes: Sequence[AxisConfig]) -> list[np.ndarray]:
    """The centre, +-travel along each axis and +-travel along each diagonal of two axes:
    19 positions, every one inside the soft limits (LimitViolation naming the first that is not)."""
    centre = np.asarray(centre_mm, float)
    if len(axes) != 3 or len(centre) != 3:
        raise LimitViolation("measuring the stage's geometry needs three axes (X, Y, Z)")
    directions = [np.eye(3)[axis] for axis in range(3)]
    for first, second in AXIS_PAIRS:
        directions += [(np.eye(3)[first] + np.eye(3)[second]) / np.sqrt(2), (np.eye(3)[first] - np.eye(3)[second]) / np.sqrt(2)]
    positions = [centre] + [centre + sign * travel_mm * d for d in directions for sign in (1.0, -1.0)]
    for position in positions:
        for value, axis in zip(position, axes, strict=True):
            if not axis.minimum_mm <= value <= axis.maximum_mm:
                raise LimitViolation(
                    f"the check would move {axis.name} to {value:.1f} mm, outside its soft limits [{axis.minimum_mm}, {axis.maximum_mm}]:"
                    f" give a smaller --travel-mm than {travel_mm:g} or a --centre farther from that limit"
                )
    return positions


@dataclass(frozen=True)
class GeometryCheck:
    """The measured geometry (``fit``), the 1-sigma the intrinsics' own uncertainty adds
    (zeros when the intrinsics carry no covariance) and the total, in ``GEOMETRY_NAMES`` order."""

    fit: AxisMapFit
    intrinsics_sigma: np.ndarray
    intrinsics_known: bool

    @property
    def total_sigma(self) -> np.ndarray:
        return np.hypot(self.fit.sigma, self.intrinsics_sigma)

    def config_section(self, current: StageGeometryConfig) -> str:
        """``[stage.geometry]`` with the measured axis map and its 1-sigma, ready to paste."""
        squareness = np.degrees(self.fit.numbers[:3])
        scale = 100.0 * self.fit.numbers[3:]
        squareness_sigma = np.degrees(self.total_sigma[:3])
        scale_sigma = 100.0 * self.total_sigma[3:]

        def triple(values: np.ndarray, digits: int) -> str:
            return "[" + ", ".join(f"{v:.{digits}f}" for v in values) + "]"

        return (
            "[stage.geometry]\n"
            f"squareness_deg = {triple(squareness, 4)}\n"
            f"scale_error_percent = {triple(scale, 4)}\n"
            f"squareness_sigma_deg = {triple(squareness_sigma, 4)}\n"
            f"scale_sigma_percent = {triple(scale_sigma, 4)}\n"
            f"repeatability_mm = {current.repeatability_mm}\n"
            f"rotation_sigma_deg = {current.rotation_sigma_deg}\n"
        )


def measure_geometry(
    rig: Rig, board: Checkerboard, camera: CameraModel, positions: Sequence[np.ndarray], progress: ProgressCallback = no_progress
) -> GeometryCheck:
    """Visit every position, find the board, and fit the axis map (see the module docstring)."""
    if camera.lens_model != "opencv":
        # Before any move: the board's poses are solved through OpenCV's polynomial lens only.
        raise CalibrationError(
            f"check-geometry solves the board's poses through OpenCV's lens model, and this calibration's lens is a"
            f" {camera.lens_model}: measure the stage with a camera calibrated as opencv4, opencv5 or opencv8"
        )
    corners, readbacks = [], []
    for number, position in enumerate(positions):
        progress("measuring the stage", number, len(positions))
        readbacks.append(rig.stage.move_to(position))
        image = rig.camera.grab().image
        try:
            corners.append(find_corners(image, board))
        except CalibrationError as error:
            raise CalibrationError(
                f"at {np.round(position, 3).tolist()} mm: {error}; keep the whole board in view at every position"
            ) from None
    progress("measuring the stage", len(positions), len(positions))
    K, distortion = np.asarray(camera.K, float), np.asarray(camera.distortion, float)
    fit = fit_axis_map(camera_centres_mm(corners, board, K, distortion), np.array(readbacks))
    intrinsics_sigma = np.zeros(6)
    known = camera.covariance is not None and len(camera.parameter_names) > 0
    if known:
        assert camera.covariance is not None
        sigma = np.sqrt(np.diag(np.asarray(camera.covariance, float)))
        # The five intrinsics' effect on the measured geometry, one at a time (their
        # correlations are small beside the fit's own scatter; this is the first-order budget).
        where = {"fu": (0, 0), "fv": (1, 1), "skew": (0, 1), "u0": (0, 2), "v0": (1, 2)}
        squared = np.zeros(6)
        for name, (row, column) in where.items():
            if name not in camera.parameter_names:
                continue
            moved = K.copy()
            moved[row, column] += sigma[camera.parameter_names.index(name)]
            shifted = fit_axis_map(camera_centres_mm(corners, board, moved, distortion), np.array(readbacks)).numbers
            squared += (shifted - fit.numbers) ** 2
        intrinsics_sigma = np.sqrt(squared)
    return GeometryCheck(fit, intrinsics_sigma, known)
