"""A wand session: a frame from each camera, together, while the wand is waved (or the
simulated stereo rig waves it)."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from pathlib import Path

from drivers.camera import Camera
from fakes.wand import BAR_LENGTH_MM, fake_wand_cameras
from rig.acquisition.lifecycle import Acquisition, run
from rig.config import RigConfig, WandConfig
from rig.devices import CAMERA_KINDS
from rig.records import SessionDirectory, SessionError, SessionRecord, WandFrameRecord, WandView
from rig.session import check_resumable, keep_recorded, resume_command
from rig.views import Views, grab_views_in_step

NO_CAMERAS = "the config has no [wand] section with its cameras; see docs/config.md, or use --dry-run"
Cameras = list[Camera]


@contextlib.contextmanager
def open_cameras(wand: WandConfig | None, dry_run: bool, frames: int, seed: int, first_frame: int = 0) -> Iterator[Cameras]:
    """The simulated stereo rig's cameras with ``dry_run`` (from pose ``first_frame`` on), else
    the ``[wand]`` cameras through the device registry, camera 0 first; closed on exit."""
    if dry_run:
        yield list(fake_wand_cameras(frames, seed, first_frame=first_frame))
        return
    if wand is None:
        raise SessionError(NO_CAMERAS)
    with contextlib.ExitStack() as stack:
        cameras = []
        for config in wand.cameras:
            camera = CAMERA_KINDS[config.driver].open(config, None)  # never the fake camera: WandConfig refuses it
            stack.callback(camera.close)
            cameras.append(camera)
        yield cameras


def image_names(index: int, cameras: int) -> list[str]:
    """Where each camera's view of frame ``index`` lives, relative to the session directory."""
    return [f"images/cam{camera}_{index:05d}.png" for camera in range(cameras)]


def first_format_image_names(index: int) -> list[str]:
    """Where a version-1 session (a pair, left and right) put frame ``index``'s views."""
    return [f"images/{side}_{index:05d}.png" for side in ("left", "right")]


class WandSource:
    """The wand's cameras; a resume goes on with the session's own frame count, seed and dry
    run. Nothing moves, so there is nothing to stop."""

    def go_on(self, root: Path) -> str:
        return f"resume with {resume_command('rig wand acquire', root, self.config)}"

    def __init__(self, config: RigConfig, frames: int, dry_run: bool, seed: int) -> None:
        self.config, self.frames, self.dry_run, self.seed = config, frames, dry_run, seed
        self.first_frame = 0

    def resume(self, session: SessionDirectory) -> int:
        data = check_resumable(session, "wand", None, self.dry_run)
        self.frames, self.seed, self.dry_run = data.frames_planned or self.frames, data.seed or 0, data.dry_run
        records = session.wand_frames()
        images = [(view.image, view.sha256, f"camera {camera} frame {r.index}") for r in records for camera, view in enumerate(r.views)]
        # The frame being written when it stopped, named as this version names it or as the
        # one that began the session did.
        in_flight = {*image_names(len(records), max((len(r.views) for r in records), default=2)), *first_format_image_names(len(records))}
        keep_recorded(session, [r.index for r in records], images, in_flight, "frames")
        self.first_frame = len(records)
        return len(records)

    def connect(self) -> AbstractContextManager[Cameras]:
        return open_cameras(self.config.wand, self.dry_run, self.frames, self.seed, first_frame=self.first_frame)

    def start(self, acquisition: Acquisition[Cameras]) -> None:
        pass

    def stop(self, cameras: Cameras, failure: BaseException | None, log: logging.Logger) -> str:
        return ""

    def take_frames(self, acquisition: Acquisition[Cameras], on_frame: Callable[[int, int], None] | None = None) -> None:
        wand = self.config.wand
        max_skew_ms = wand.max_pair_skew_ms if wand is not None else WandConfig.model_fields["max_pair_skew_ms"].default
        for index in range(acquisition.kept, self.frames):
            submit_views(acquisition, index, grab_views_in_step(acquisition.devices, max_skew_ms, index, acquisition.log))
            if on_frame is not None:
                on_frame(index + 1, self.frames)


def submit_views(acquisition: Acquisition[Cameras], index: int, views: Views) -> None:
    names = image_names(index, len(views.frames))

    def seal(hashes: list[str]) -> WandFrameRecord:
        return WandFrameRecord(
            index=index,
            views=[
                WandView(image=name, sha256=sha256, timestamp_s=frame.timestamp_s, offset_ms=round(offset, 6))
                for name, sha256, frame, offset in zip(names, hashes, views.frames, views.offsets_ms, strict=True)
            ],
            skew_timebase=views.timebase,
        )

    acquisition.writer.submit(list(zip(names, views.frames, strict=True)), seal)


def acquire_wand(
    out: str | Path,
    config: RigConfig,
    frames: int,
    dry_run: bool = False,
    seed: int = 0,
    on_frame: Callable[[int, int], None] | None = None,
    resume: bool = False,
) -> tuple[SessionDirectory, str]:
    """Grab ``frames`` frames of every camera while someone waves the wand (or the simulated rig does); with
    ``resume``, go on with an interrupted or failed wand session (its own frame count, seed
    and dry run). Returns the session and its final status: 'complete', 'interrupted'
    (Ctrl-C, SIGTERM) or 'failed' (a camera that stops delivering, a full disk), frames kept."""
    session = SessionDirectory(out)
    if not resume:
        if dry_run:
            bar_length_mm = BAR_LENGTH_MM
        elif config.wand is None:
            raise SessionError(NO_CAMERAS)
        else:
            bar_length_mm = config.wand.bar_length_mm
        session.create(
            SessionRecord(kind="wand", dry_run=dry_run, bar_length_mm=bar_length_mm, seed=seed, frames_planned=frames),
            resume_hint=", or add --resume to continue it",
        )
    source = WandSource(config, frames, dry_run, seed)
    return session, run(Acquisition(session, source, resume), lambda acquisition: source.take_frames(acquisition, on_frame))
