"""The ground truth of a simulated rig: camera, lens, mount, stage position and scene.

Frames: the *world* frame is the stage's own axes with the origin at the stage's home, in
mm. The camera centre is ``stage_position_mm + mount.offset_mm``; a world point X is
``R (X - centre)`` in camera coordinates, with ``R`` = ``mount.stage_to_camera`` (the
rotation from stage axes to camera axes; camera x right, y down, z forward). So a stage
move delta shifts the scene by ``-R delta`` in camera coordinates, as the calibration
assumes.

A world is saved as JSON (schema in ``docs/world-format.md``) and loaded back with full
validation, so a scenario can be shared and replayed.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from scipy.spatial.transform import Rotation

from calib.camera import OPENCV_COEFFICIENT_COUNTS, CameraModel
from calib.selfcal.stage_geometry import StageGeometry

WORLD_SCHEMA_VERSION: Literal[1] = 1

Vector3 = tuple[float, float, float]


class WorldFileError(ValueError):
    """A world file that cannot be read or is not a valid world, with the reason."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class WorldCamera(_Model):
    """True intrinsics (pixels; origin at the top-left pixel's centre) and the lens: one of the
    calibration core's lens models (``calib.camera``), ``opencv`` with OpenCV's 5, 8 or 12
    coefficients (k1 k2 p1 p2 k3, then the rational k4 k5 k6, then the thin prism s1..s4) or
    ``fisheye`` with Kannala-Brandt's 4 (k1..k4)."""

    width_px: int = Field(gt=0)
    height_px: int = Field(gt=0)
    fu: float = Field(gt=0)
    fv: float = Field(gt=0)
    skew: float = 0.0
    u0: float
    v0: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    lens_model: Literal["opencv", "fisheye"] = "opencv"

    @model_validator(mode="after")
    def _coefficient_count(self) -> WorldCamera:
        counts = (4,) if self.lens_model == "fisheye" else OPENCV_COEFFICIENT_COUNTS
        if len(self.distortion) not in counts:
            raise ValueError(
                f"a {self.lens_model} lens takes {' or '.join(map(str, counts))} distortion coefficients, got {len(self.distortion)}"
            )
        return self

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fu, self.skew, self.u0], [0.0, self.fv, self.v0], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return any(c != 0.0 for c in self.distortion)

    @property
    def model(self) -> CameraModel:
        """This camera as the calibration core's camera model, which projects it."""
        return CameraModel(self.K, np.asarray(self.distortion, float), (self.width_px, self.height_px), lens_model=self.lens_model)


class Mount(_Model):
    """How the camera sits on the stage: ``rotation_deg`` is the rotation vector (degrees)
    of the stage-to-camera rotation R, ``offset_mm`` the camera centre relative to the
    stage carriage, in stage axes."""

    rotation_deg: Vector3 = (0.0, 0.0, 0.0)
    offset_mm: Vector3 = (0.0, 0.0, 0.0)

    @property
    def stage_to_camera(self) -> np.ndarray:
        return Rotation.from_rotvec(np.radians(self.rotation_deg)).as_matrix()


class NoiseTexture(_Model):
    """Band-limited multi-octave noise with sharpened contrast: blobs and corners at every
    scale from ``finest_mm`` up, for feature matching under zoom."""

    kind: Literal["noise"] = "noise"
    seed: int = 0
    texel_mm: float = Field(0.75, gt=0)
    finest_mm: float = Field(1.5, gt=0)
    contrast: float = Field(2.0, gt=0)


class CheckerboardTexture(_Model):
    """A checkerboard of ``columns`` x ``rows`` squares (so (columns-1) x (rows-1) inner
    corners); the rest of its plane is ``light``. Rendered analytically, so corners are
    exact. The plane's local origin is the board's centre."""

    kind: Literal["checkerboard"] = "checkerboard"
    square_mm: float = Field(30.0, gt=0)
    columns: int = Field(10, ge=2)
    rows: int = Field(7, ge=2)
    dark: float = Field(0.08, ge=0, le=1)
    light: float = Field(0.92, ge=0, le=1)

    def inner_corners_mm(self) -> np.ndarray:
        """(rows-1) * (columns-1) inner corners in plane coordinates (mm), row-major, in the
        order ``cv2.findChessboardCorners`` reports them for pattern size (columns-1, rows-1)."""
        xs = (np.arange(1, self.columns) - self.columns / 2.0) * self.square_mm
        ys = (np.arange(1, self.rows) - self.rows / 2.0) * self.square_mm
        grid_x, grid_y = np.meshgrid(xs, ys)
        return np.column_stack([grid_x.ravel(), grid_y.ravel()])


class Plane(_Model):
    """A textured rectangle. ``center_mm`` in world coordinates; ``rotation_deg`` is the
    rotation vector (degrees) taking the plane's local axes (x, y in the plane, z its
    normal) to world axes; ``size_mm`` its extent along local x and y."""

    name: str = "plane"
    center_mm: Vector3
    rotation_deg: Vector3 = (0.0, 0.0, 0.0)
    size_mm: tuple[float, float] = (2000.0, 2000.0)
    texture: NoiseTexture | CheckerboardTexture = Field(default_factory=NoiseTexture, discriminator="kind")

    @field_validator("size_mm")
    @classmethod
    def _positive_size(cls, value: tuple[float, float]) -> tuple[float, float]:
        if min(value) <= 0:
            raise ValueError("both sides must be positive")
        return value

    @property
    def axes(self) -> np.ndarray:
        """(3, 3): rows are the plane's local x, y and normal in world coordinates."""
        return Rotation.from_rotvec(np.radians(self.rotation_deg)).as_matrix().T


class Photometry(_Model):
    """How light becomes counts, in the order a real camera applies it:

    - the scene's albedo times ``exposure``, changed per frame by ``flicker`` (1-sigma, a
      share: mains-powered lamps and auto-exposure);
    - defocus: ``defocus_px`` a uniform Gaussian blur (1-sigma, pixels), and with
      ``focus_mm`` set a blur that follows depth, a blur circle ``blur_px_per_dioptre`` x
      |1000 / depth - 1000 / focus_mm| pixels across (depths in mm, so dioptres);
    - vignetting: cos^4 falloff scaled by ``vignetting`` (0 = none, 1 = natural), times a
      mechanical roll-off that darkens by ``roll_off`` at the image corners, starting at
      ``roll_off_start`` of the half-diagonal;
    - sensor dust: ``dust_spots`` soft dark blobs fixed to the sensor (the world's seed
      places them), each darkening its centre by up to ``dust_depth``;
    - shot noise (Poisson, approximated as Gaussian) from ``full_well_e``, read noise as a
      fraction of full scale, ``hot_pixels`` (a share of pixels stuck at full scale);
    - quantisation to ``bit_depth`` bits (10 and 12 stored in 16-bit images, MSB-aligned, as
      cameras deliver them); with ``jpeg_quality`` the frame is then delivered as MJPEG, 8-bit
      (a USB camera's compressed stream of its sensor's counts)."""

    bit_depth: Literal[8, 10, 12, 16] = 8
    exposure: float = Field(1.0, gt=0)
    flicker: float = Field(0.0, ge=0, le=0.5)
    read_noise: float = Field(0.01, ge=0)
    shot_noise: bool = True
    full_well_e: float = Field(20000.0, gt=0)
    defocus_px: float = Field(0.0, ge=0)
    focus_mm: float | None = Field(None, gt=0)
    blur_px_per_dioptre: float = Field(0.0, ge=0)
    vignetting: float = Field(0.0, ge=0, le=1)
    roll_off: float = Field(0.0, ge=0, le=1)
    roll_off_start: float = Field(0.6, ge=0, lt=1)
    dust_spots: int = Field(0, ge=0)
    dust_depth: float = Field(0.3, ge=0, le=1)
    hot_pixels: float = Field(0.0, ge=0, le=0.01)
    jpeg_quality: int | None = Field(None, ge=1, le=100)
    background: float = Field(0.03, ge=0, le=1)


# What a lab camera adds, at the strength benchmarks/real_optics.py measures each effect:
# vignetting (cos^4 at half strength and a 25 % mechanical roll-off: 47 % darker in the
# corners of the default camera), defocus that follows depth (in focus at 2 m: blur circles of
# 0.3-2 px at 0.6-1.5 m), 15 dust spots up to 30 % deep, shot noise (20000 e-) and 1 % read
# noise, exposed to 0.9 of full scale. The image benchmarks render with it.
REALISTIC_PHOTOMETRY: dict[str, float | int | bool] = {
    "exposure": 0.9,
    "read_noise": 0.01,
    "shot_noise": True,
    "full_well_e": 20000.0,
    "focus_mm": 2000.0,
    "blur_px_per_dioptre": 1.7,
    "vignetting": 0.5,
    "roll_off": 0.25,
    "dust_spots": 15,
    "dust_depth": 0.3,
}


def realistic_photometry(**changes: float | int | bool | None) -> Photometry:
    """``REALISTIC_PHOTOMETRY``, with ``changes``."""
    return Photometry.model_validate({**REALISTIC_PHOTOMETRY, **changes})


class StageImperfection(_Model):
    """How the simulated stage differs from the ideal stage it reports: its axis map
    (squareness XY, XZ, YZ in degrees, deviation from 90, and per-axis scale errors in percent;
    ``calib.selfcal.stage_geometry``), backlash (the carriage lags the command by half of it
    against the direction the axis last moved), a positioning error of ``repeatability_mm``
    (1-sigma per axis) and a tilt of the carriage of ``error_motion_deg`` (1-sigma about each
    camera axis), both drawn afresh, from ``seed``, for every position the stage stops at."""

    squareness_deg: Vector3 = (0.0, 0.0, 0.0)
    scale_error_percent: Vector3 = (0.0, 0.0, 0.0)
    backlash_mm: Vector3 = (0.0, 0.0, 0.0)
    repeatability_mm: float = Field(0.0, ge=0)
    error_motion_deg: float = Field(0.0, ge=0)
    seed: int = 0

    def geometry(self) -> StageGeometry:
        squareness = np.radians(self.squareness_deg)
        scale = np.asarray(self.scale_error_percent, float) / 100.0
        return StageGeometry(squareness_rad=(squareness[0], squareness[1], squareness[2]), scale_error=(scale[0], scale[1], scale[2]))

    def _draw(self, position_mm: np.ndarray) -> np.random.Generator:
        # The same stop, the same draw: a pure function of where the stage stopped (to 1 um).
        micrometres = np.round(np.asarray(position_mm, float) * 1000.0).astype(np.int64) + 2**40
        return np.random.default_rng([self.seed, *micrometres.tolist()])

    def true_position(self, position_mm: np.ndarray, last_direction: np.ndarray) -> np.ndarray:
        """Where the carriage really is when the stage reports ``position_mm`` having last
        moved each axis in the direction ``last_direction`` (-1, 0 or +1)."""
        position = np.asarray(position_mm, float)
        lag = -0.5 * np.asarray(self.backlash_mm, float) * np.sign(last_direction)
        error = self._draw(position).normal(0.0, self.repeatability_mm, 3) if self.repeatability_mm else np.zeros(3)
        return self.geometry().true_displacements(position + lag + error)

    def tilt(self, position_mm: np.ndarray) -> np.ndarray:
        """The carriage's small rotation at ``position_mm``, (3, 3), about the camera's axes."""
        if not self.error_motion_deg:
            return np.eye(3)
        angles = self._draw(position_mm).normal(0.0, np.radians(self.error_motion_deg), 6)[3:]
        return Rotation.from_rotvec(angles).as_matrix()


class World(_Model):
    """Everything the fakes need to produce what real hardware would."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    schema_version: Literal[1] = WORLD_SCHEMA_VERSION
    seed: int = 0
    camera: WorldCamera
    mount: Mount = Field(default_factory=Mount)
    stage_position_mm: Vector3 = Field((0.0, 0.0, 0.0), description="where the stage says it is")
    stage_last_direction: Vector3 = Field((0.0, 0.0, 0.0), description="sign of each axis's last motion (backlash)")
    stage: StageImperfection = Field(default_factory=StageImperfection)
    planes: list[Plane] = Field(min_length=1)
    photometry: Photometry = Field(default_factory=Photometry)

    @model_validator(mode="after")
    def _unique_plane_names(self) -> World:
        names = [p.name for p in self.planes]
        if len(set(names)) != len(names):
            raise ValueError(f"plane names must be unique, got {names}")
        return self

    def camera_pose(self, stage_position_mm: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(R, centre): a world point X is R @ (X - centre) in camera coordinates, with the
        stage's imperfections (``stage``) applied to the position it reports."""
        position = np.asarray(self.stage_position_mm if stage_position_mm is None else stage_position_mm, float)
        true_position = self.stage.true_position(position, np.asarray(self.stage_last_direction, float))
        return self.stage.tilt(position) @ self.mount.stage_to_camera, true_position + np.asarray(self.mount.offset_mm, float)

    def move_stage(self, position_mm: np.ndarray) -> None:
        """The stage reports ``position_mm`` now; each axis that moved remembers its direction."""
        position = np.asarray(position_mm, float)
        step = position - np.asarray(self.stage_position_mm, float)
        direction = np.where(np.abs(step) > 1e-9, np.sign(step), np.asarray(self.stage_last_direction, float))
        self.stage_last_direction = (float(direction[0]), float(direction[1]), float(direction[2]))
        self.stage_position_mm = (float(position[0]), float(position[1]), float(position[2]))

    @classmethod
    def load(cls, path: str | os.PathLike) -> World:
        """Read and validate a world file; WorldFileError names the file and its first problem."""
        path = Path(path)
        try:
            return cls.model_validate_json(path.read_bytes())
        except OSError as error:
            raise WorldFileError(f"{path} cannot be read ({error.strerror}); check the [fake] world path") from None
        except ValidationError as error:
            first = error.errors()[0]
            where = ".".join(str(p) for p in first["loc"]) or "(top level)"
            raise WorldFileError(f"{path} is not a valid world file ({where}: {first['msg']}); see docs/world-format.md") from None


def default_world(seed: int = 0) -> World:
    """The built-in fake rig: the paper's camera (1024 x 1024, f = 1000, skew 0.2, principal
    point at the centre) on a slightly rotated mount, facing a textured wall 1000 mm away
    whose normal is tilted 20 degrees from the optical axis."""
    return World(
        seed=seed,
        camera=WorldCamera(width_px=1024, height_px=1024, fu=1000.0, fv=1000.0, skew=0.2, u0=511.5, v0=511.5),
        mount=Mount(rotation_deg=(2.0, -3.0, 1.5)),
        planes=[
            Plane(
                name="wall",
                center_mm=(0.0, 0.0, 1000.0),
                rotation_deg=(0.0, 20.0, 0.0),
                size_mm=(3000.0, 3000.0),
                texture=NoiseTexture(seed=seed),
            )
        ],
    )
