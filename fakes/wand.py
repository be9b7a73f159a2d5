"""A simulated stereo rig watching a three-marker wand (paper 002, section 5).

Two 512 x 512 cameras (10 um pixels, 12 mm lenses: f = 1200 px) about 2.6 m apart,
converging but not symmetrically (a symmetric rig is Sturm's singular case), and a wand
with markers A, B, C (AB = 2 BC, |AC| = 750.6 mm by default) waved on a seeded, smooth
free trajectory through the common field of view. Frames are IR-style: bright
anti-aliased discs on a dark, noisy background, with dropped markers, partial occlusion
and stray reflections now and then.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from calib.camera import CameraModel
from drivers.camera import CameraError, Frame

BAR_LENGTH_MM = 750.6
B_FRACTION = 2.0 / 3.0


def _look_at(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x = x / np.linalg.norm(x)
    return np.array([x, np.cross(z, x), z])


@dataclass(frozen=True)
class StereoCamera:
    """One camera of the simulated rig: the calibration core's camera model at a pose."""

    model: CameraModel
    R: np.ndarray  # world -> camera
    centre_mm: np.ndarray

    @property
    def K(self) -> np.ndarray:
        return self.model.K

    @property
    def size_px(self) -> tuple[int, int]:
        return self.model.image_size

    def project(self, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(pixels (..., 2), depth (...,)) of world points."""
        camera = (np.asarray(points_mm) - self.centre_mm) @ self.R.T
        return self.model.project(camera), camera[..., 2]


@dataclass(frozen=True)
class StereoRig:
    """Left camera at the world origin, so world = left camera frame: X_right = R X + T."""

    left: StereoCamera
    right: StereoCamera

    @property
    def R(self) -> np.ndarray:
        return self.right.R @ self.left.R.T

    @property
    def T(self) -> np.ndarray:
        return -self.right.R @ self.right.centre_mm


def paper_rig(baseline_mm: float = 2600.0, distance_mm: float = 3500.0) -> StereoRig:
    K_left = np.array([[1200.0, 0.0, 250.3], [0.0, 1200.0, 260.1], [0.0, 0.0, 1.0]])
    K_right = np.array([[1200.0, 0.0, 262.7], [0.0, 1200.0, 249.4], [0.0, 0.0, 1.0]])
    left = StereoCamera(CameraModel(K_left, np.zeros(4), (512, 512)), np.eye(3), np.zeros(3))
    right_centre = np.array([baseline_mm, 120.0, 300.0])
    right = StereoCamera(
        CameraModel(K_right, np.zeros(4), (512, 512)), _look_at(right_centre, np.array([300.0, 150.0, distance_mm])), right_centre
    )
    return StereoRig(left, right)


def wand_trajectory(
    count: int,
    seed: int = 0,
    centre_mm: tuple[float, float, float] = (250.0, 0.0, 3600.0),
    spread_mm: tuple[float, float, float] = (500.0, 300.0, 500.0),
    bar_length_mm: float = BAR_LENGTH_MM,
    rotate: bool = True,
) -> np.ndarray:
    """(count, 3, 3) world positions of A, B, C: a smooth random walk (sums of sinusoids)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, count)
    centre = np.array(centre_mm) + sum(
        np.outer(np.sin(2 * np.pi * (k + 1) * t + rng.uniform(0, 2 * np.pi)), rng.normal(size=3) * np.array(spread_mm) / (k + 1.5))
        for k in range(3)
    )
    if rotate:
        rotvecs = sum(np.outer(np.sin(2 * np.pi * (k + 0.7) * t + rng.uniform(0, 2 * np.pi)), rng.normal(size=3) * 1.2) for k in range(3))
        directions = Rotation.from_rotvec(rotvecs).apply(np.tile([1.0, 0.3, 0.2], (count, 1)) / np.linalg.norm([1.0, 0.3, 0.2]))
    else:
        directions = np.tile(np.array([1.0, 0.3, 0.2]) / np.linalg.norm([1.0, 0.3, 0.2]), (count, 1))
    offsets = (np.array([0.0, B_FRACTION, 1.0]) - 0.5) * bar_length_mm
    return centre[:, None, :] + offsets[None, :, None] * directions[:, None, :]


@dataclass(frozen=True)
class WandImaging:
    marker_diameter_mm: float = 12.7
    brightness: float = 220.0
    background: float = 12.0
    noise: float = 2.0
    drop_probability: float = 0.02
    occlusion_probability: float = 0.02
    stray_probability: float = 0.03
    seed: int = 0


@dataclass
class WandFrames:
    left: list[np.ndarray] = field(default_factory=list)
    right: list[np.ndarray] = field(default_factory=list)
    true_left: list[np.ndarray] = field(default_factory=list)
    true_right: list[np.ndarray] = field(default_factory=list)


def _draw_disc(image: np.ndarray, centre: np.ndarray, radius: float, brightness: float, cut: np.ndarray | None) -> None:
    """An anti-aliased disc: each pixel gets the disc's coverage (1-px linear edge)."""
    x0, y0 = int(np.floor(centre[0] - radius - 2)), int(np.floor(centre[1] - radius - 2))
    x1, y1 = int(np.ceil(centre[0] + radius + 2)), int(np.ceil(centre[1] + radius + 2))
    height, width = image.shape
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width - 1), min(y1, height - 1)
    if x1 < x0 or y1 < y0:
        return
    ys, xs = np.mgrid[y0 : y1 + 1, x0 : x1 + 1]
    distance = np.hypot(xs - centre[0], ys - centre[1])
    coverage = np.clip(radius + 0.5 - distance, 0.0, 1.0)
    if cut is not None:  # partial occlusion: a straight edge hides part of the disc
        coverage *= np.clip((xs - centre[0]) * cut[0] + (ys - centre[1]) * cut[1] + 0.5, 0.0, 1.0)
    image[y0 : y1 + 1, x0 : x1 + 1] += brightness * coverage


def rendered_wand_poses(
    rig: StereoRig, markers_mm: np.ndarray, imaging: WandImaging = WandImaging()
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """(left, right, true left pixels, true right pixels) of each wand pose in turn: 8-bit
    frames with drops, partial occlusion, strays and noise drawn from one seeded stream."""
    rng = np.random.default_rng(imaging.seed)
    for pose in markers_mm:
        views = []
        for camera in (rig.left, rig.right):
            width, height = camera.size_px
            image = np.full((height, width), imaging.background, np.float64)
            pixels, depth = camera.project(pose)
            for pixel, z in zip(pixels, depth, strict=True):
                if z <= 0 or rng.random() < imaging.drop_probability:
                    continue
                cut = rng.normal(size=2) if rng.random() < imaging.occlusion_probability else None
                radius = camera.K[0, 0] * imaging.marker_diameter_mm / 2.0 / z
                _draw_disc(image, pixel, radius, imaging.brightness, cut)
            if rng.random() < imaging.stray_probability:
                _draw_disc(image, rng.uniform([0, 0], [width, height]), rng.uniform(1.0, 4.0), imaging.brightness * 0.8, None)
            image += rng.normal(0.0, imaging.noise, image.shape)
            views.append((np.clip(np.round(image), 0, 255).astype(np.uint8), pixels))
        (left, true_left), (right, true_right) = views
        yield left, right, true_left, true_right


def render_wand(rig: StereoRig, markers_mm: np.ndarray, imaging: WandImaging = WandImaging()) -> WandFrames:
    """Left and right 8-bit frames for every wand pose, with the true marker pixels."""
    frames = WandFrames()
    for left, right, true_left, true_right in rendered_wand_poses(rig, markers_mm, imaging):
        frames.left.append(left)
        frames.right.append(right)
        frames.true_left.append(true_left)
        frames.true_right.append(true_right)
    return frames


class _WandFeed:
    """Renders the next pose when either camera asks for a frame it has not had yet, and
    keeps the other camera's view of it until that camera grabs."""

    def __init__(self, poses: Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]) -> None:
        self._poses = poses
        self._pending: dict[str, list[np.ndarray]] = {"left": [], "right": []}

    def next_frame(self, side: str) -> np.ndarray:
        if not self._pending[side]:
            try:
                left, right, _, _ = next(self._poses)
            except StopIteration:
                raise CameraError(f"the simulated wand rig has no more frames for the {side} camera") from None
            self._pending["left"].append(left)
            self._pending["right"].append(right)
        return self._pending[side].pop(0)


class FakeWandCamera:
    """Implements ``drivers.camera.Camera``: one camera of the simulated stereo rig."""

    def __init__(self, feed: _WandFeed, side: str) -> None:
        self._feed, self.side, self.camera_id = feed, side, f"fake-wand-{side}"
        self._counter = itertools.count()

    def grab(self) -> Frame:
        image = self._feed.next_frame(self.side)
        return Frame(image=image, timestamp_s=time.monotonic(), metadata={"camera_id": self.camera_id, "frame_index": next(self._counter)})

    def close(self) -> None:
        pass


def fake_wand_cameras(
    frames: int,
    seed: int = 0,
    rig: StereoRig | None = None,
    spread_mm: tuple[float, float, float] = (350.0, 200.0, 400.0),
    first_frame: int = 0,
) -> tuple[FakeWandCamera, FakeWandCamera]:
    """The left and right cameras of the simulated rig (``paper_rig()`` by default) watching
    a wand waved through ``frames`` seeded poses, from pose ``first_frame`` on (a resumed
    session: the earlier poses are rendered and dropped, so each frame keeps its noise)."""
    rig = rig or paper_rig()
    poses = rendered_wand_poses(rig, wand_trajectory(frames, seed=seed, spread_mm=spread_mm), WandImaging(seed=seed))
    for _ in range(first_frame):
        next(poses, None)
    feed = _WandFeed(poses)
    return FakeWandCamera(feed, "left"), FakeWandCamera(feed, "right")


def stage_carried_wand(
    positions_mm: np.ndarray,
    direction: tuple[float, float, float] = (1.0, 0.3, 0.2),
    origin_mm: tuple[float, float, float] = (250.0, 0.0, 3600.0),
    bar_length_mm: float = BAR_LENGTH_MM,
) -> np.ndarray:
    """(N, 3, 3) markers of a wand fixed to a translation stage moved through ``positions_mm``
    (N, 3): the bar keeps its direction, which is a degenerate motion for the calibration
    (it reports it); a rotary axis would be needed to make a stage-carried wand useful."""
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    offsets = (np.array([0.0, B_FRACTION, 1.0]) - 0.5) * bar_length_mm
    centres = np.asarray(origin_mm, float) + np.asarray(positions_mm, float)
    return centres[:, None, :] + offsets[None, :, None] * direction
