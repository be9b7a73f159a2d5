"""A wand session: frame pairs from the two cameras while the wand is waved (or the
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
from rig.pair import Pair, grab_pair_in_step
from rig.records import SessionDirectory, SessionError, SessionRecord, WandFrameRecord
from rig.session import check_resumable, keep_recorded

NO_PAIR = "the config has no [wand] section with the left and right cameras; see docs/config.md, or use --dry-run"
CameraPair = tuple[Camera, Camera]


@contextlib.contextmanager
def open_camera_pair(wand: WandConfig | None, dry_run: bool, frames: int, seed: int, first_frame: int = 0) -> Iterator[CameraPair]:
    """(left, right): the simulated stereo rig's cameras with ``dry_run`` (from pose
    ``first_frame`` on), else the ``[wand]`` cameras through the device registry; closed on exit."""
    if dry_run:
        yield fake_wand_cameras(frames, seed, first_frame=first_frame)
        return
    if wand is None:
        raise SessionError(NO_PAIR)
    with contextlib.ExitStack() as stack:
        cameras = []
        for side in (wand.left, wand.right):
            camera = CAMERA_KINDS[side.driver].open(side, None)  # never the fake camera: WandConfig refuses it
            stack.callback(camera.close)
            cameras.append(camera)
        yield cameras[0], cameras[1]


def image_names(index: int) -> dict[str, str]:
    return {side: f"images/{side}_{index:05d}.png" for side in ("left", "right")}


class WandSource:
    """The camera pair; a resume goes on with the session's own frame count, seed and dry run.
    Nothing moves, so there is nothing to stop."""

    go_on = "resume with --resume"

    def __init__(self, config: RigConfig, frames: int, dry_run: bool, seed: int) -> None:
        self.config, self.frames, self.dry_run, self.seed = config, frames, dry_run, seed
        self.first_frame = 0

    def resume(self, session: SessionDirectory) -> int:
        data = check_resumable(session, "wand", None)
        if self.dry_run and not data.dry_run:
            raise SessionError(f"{session.root} recorded the configured cameras; resume it without --dry-run")
        self.frames, self.seed, self.dry_run = data.frames_planned or self.frames, data.seed or 0, data.dry_run
        records = session.wand_frames()
        images = [
            (name, sha256, f"{side} frame {r.index}")
            for r in records
            for side, name, sha256 in (("left", r.left_image, r.left_sha256), ("right", r.right_image, r.right_sha256))
        ]
        keep_recorded(session, [r.index for r in records], images, set(image_names(len(records)).values()), "frame pairs")
        self.first_frame = len(records)
        return len(records)

    def connect(self) -> AbstractContextManager[CameraPair]:
        return open_camera_pair(self.config.wand, self.dry_run, self.frames, self.seed, first_frame=self.first_frame)

    def start(self, acquisition: Acquisition[CameraPair]) -> None:
        pass

    def stop(self, cameras: CameraPair, failure: BaseException | None, log: logging.Logger) -> str:
        return ""

    def take_pairs(self, acquisition: Acquisition[CameraPair], on_pair: Callable[[int, int], None] | None = None) -> None:
        left, right = acquisition.devices
        wand = self.config.wand
        max_skew_ms = wand.max_pair_skew_ms if wand is not None else WandConfig.model_fields["max_pair_skew_ms"].default
        for index in range(acquisition.kept, self.frames):
            submit_pair(acquisition, index, grab_pair_in_step(left, right, max_skew_ms, index, acquisition.log))
            if on_pair is not None:
                on_pair(index + 1, self.frames)


def submit_pair(acquisition: Acquisition[CameraPair], index: int, pair: Pair) -> None:
    names = image_names(index)

    def seal(hashes: list[str]) -> WandFrameRecord:
        return WandFrameRecord(
            index=index,
            left_image=names["left"],
            left_sha256=hashes[0],
            right_image=names["right"],
            right_sha256=hashes[1],
            left_timestamp_s=pair.left.timestamp_s,
            right_timestamp_s=pair.right.timestamp_s,
            skew_ms=round(pair.skew_ms, 6),
            skew_timebase=pair.timebase,
        )

    acquisition.writer.submit([(names["left"], pair.left), (names["right"], pair.right)], seal)


def acquire_wand(
    out: str | Path,
    config: RigConfig,
    frames: int,
    dry_run: bool = False,
    seed: int = 0,
    on_frame: Callable[[int, int], None] | None = None,
    resume: bool = False,
) -> tuple[SessionDirectory, str]:
    """Grab ``frames`` pairs while someone waves the wand (or the simulated rig does); with
    ``resume``, go on with an interrupted or failed wand session (its own frame count, seed
    and dry run). Returns the session and its final status: 'complete', 'interrupted'
    (Ctrl-C, SIGTERM) or 'failed' (a camera that stops delivering, a full disk), frames kept."""
    session = SessionDirectory(out)
    if not resume:
        if dry_run:
            bar_length_mm = BAR_LENGTH_MM
        elif config.wand is None:
            raise SessionError(NO_PAIR)
        else:
            bar_length_mm = config.wand.bar_length_mm
        session.create(
            SessionRecord(kind="wand", dry_run=dry_run, bar_length_mm=bar_length_mm, seed=seed, frames_planned=frames),
            resume_hint=", or add --resume to continue it",
        )
    source = WandSource(config, frames, dry_run, seed)
    return session, run(Acquisition(session, source, resume), lambda acquisition: source.take_pairs(acquisition, on_frame))
