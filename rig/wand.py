"""``rig wand``: acquire frame pairs with a camera pair and calibrate the pair from them.

The pair is the two cameras of the config's ``[wand]`` section, or, for a dry run, the two
cameras of the simulated stereo rig (``fakes.wand``); either way frames come through the
camera drivers' ``grab()`` and land on disk the same way.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from calib import WandMethod, calibrate_wand
from calib.methods import parse_method
from calib.progress import ProgressCallback, no_progress
from calib.wand.markers import detect_blobs, label_markers
from drivers.camera import Camera
from fakes.wand import BAR_LENGTH_MM, fake_wand_cameras
from rig.calibration import read_image
from rig.config import RigConfig, WandConfig
from rig.devices import CAMERA_KINDS
from rig.pair import Pair, grab_pair_in_step
from rig.records import (
    SessionDirectory,
    SessionError,
    SessionRecord,
    WandFrameRecord,
    WandResult,
    require_each_index_once,
    require_no_unnamed_images,
)
from rig.remedies import failure_reason
from rig.report import build_report
from rig.report.wand import save_wand_observations
from rig.session import RESUMABLE, Interrupted, session_logger, signals_raise_interrupted
from rig.storage import leftover_temporaries, write_png_atomic

NO_PAIR = "the config has no [wand] section with the left and right cameras; see docs/config.md, or use --dry-run"


@contextlib.contextmanager
def open_camera_pair(
    wand: WandConfig | None, dry_run: bool, frames: int, seed: int, first_frame: int = 0
) -> Iterator[tuple[Camera, Camera]]:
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
    if resume:
        data, done = open_wand_for_resume(session, dry_run)
        frames, seed, dry_run = data.frames_planned or frames, data.seed or 0, data.dry_run
    else:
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
        done = 0
    with session.owned():
        if resume:
            clear_in_flight_pair(session, done)
        session.update(status="running", reason=None)
        try:
            with signals_raise_interrupted(), open_camera_pair(config.wand, dry_run, frames, seed, first_frame=done) as (left, right):
                log = session_logger(session)
                max_skew_ms = (
                    config.wand.max_pair_skew_ms if config.wand is not None else WandConfig.model_fields["max_pair_skew_ms"].default
                )
                for index in range(done, frames):
                    store_pair(session, index, grab_pair_in_step(left, right, max_skew_ms, index, log))
                    if on_frame is not None:
                        on_frame(index + 1, frames)
        except Interrupted as signal_name:
            session.update(status="interrupted", reason=f"{signal_name} received; resume with --resume")
            return session, "interrupted"
        except Exception as error:  # any failure: the session says why, and how to go on
            session.update(
                status="failed", reason=failure_reason(error, "", then=f"then resume with 'rig wand acquire --resume --out {out}'")
            )
            return session, "failed"
        session.update(status="complete", reason=None)
    return session, "complete"


def open_wand_for_resume(session: SessionDirectory, dry_run: bool) -> tuple[SessionRecord, int]:
    """What an interrupted wand session can go on from: its record and how many pairs it
    holds, after checking their indices and images (SessionError for anything not to trust)."""
    data = session.read()
    if data.kind != "wand":
        raise SessionError(f"{session.root} is a {data.kind} session; resume it with 'rig acquire --resume'")
    if data.status not in RESUMABLE:
        raise SessionError(f"{session.root} is {data.status}; only an interrupted or failed session can be resumed")
    if dry_run and not data.dry_run:
        raise SessionError(f"{session.root} recorded the configured cameras; resume it without --dry-run")
    records = session.wand_frames()
    require_each_index_once(session, [r.index for r in records], "frame pairs", "calibrate what it has or start a new one")
    in_flight = set(image_names(len(records)).values())  # the pair being written when it stopped
    require_no_unnamed_images(session, {name for r in records for name in (r.left_image, r.right_image)}, in_flight)
    for record in records:
        session.verify_image(record.left_image, record.left_sha256, f"left frame {record.index}")
        session.verify_image(record.right_image, record.right_sha256, f"right frame {record.index}")
    return data, len(records)


def clear_in_flight_pair(session: SessionDirectory, index: int) -> None:
    """The pair being written when the acquisition stopped (one image or both, no record)
    is taken again; temporary files of interrupted writes go."""
    for name in image_names(index).values():
        (session.root / name).unlink(missing_ok=True)
    for leftover in leftover_temporaries(session.root):
        leftover.unlink()


def store_pair(session: SessionDirectory, index: int, pair: Pair) -> None:
    names = image_names(index)
    hashes = {
        side: write_png_atomic(session.root / names[side], frame.image) for side, frame in (("left", pair.left), ("right", pair.right))
    }
    session.append(
        WandFrameRecord(
            index=index,
            left_image=names["left"],
            left_sha256=hashes["left"],
            right_image=names["right"],
            right_sha256=hashes["right"],
            left_timestamp_s=pair.left.timestamp_s,
            right_timestamp_s=pair.right.timestamp_s,
            skew_ms=round(pair.skew_ms, 6),
            skew_timebase=pair.timebase,
        )
    )


def pair_skew_summary(records: list[WandFrameRecord]) -> str | None:
    """How far apart the pairs were exposed, in words; None for a session that did not record it."""
    skews = np.array([abs(r.skew_ms) for r in records if r.skew_ms is not None])
    if len(skews) == 0:
        return None
    timebases = {r.skew_timebase for r in records if r.skew_timebase is not None}
    basis = "the cameras' clocks" if timebases == {"device"} else "the host's arrival times (free-running cameras)"
    return f"pair skew by {basis}: median {np.median(skews):.3f} ms, largest {skews.max():.3f} ms"


def calibrate_wand_session(
    root: str | Path, method: WandMethod | str = WandMethod.BA, progress: ProgressCallback = no_progress
) -> WandResult:
    """Detect and label the markers of every pair, calibrate the pair, write
    ``wand_calibration.json`` and the report; ``rig.export.export_pair`` writes it for other tools."""
    method = parse_method(WandMethod, method)
    session = SessionDirectory(root)
    data = session.read_complete("wand")
    assert data.bar_length_mm is not None  # every wand session records it
    views: dict[str, list[np.ndarray]] = {"left": [], "right": []}
    dropped: dict[str, int] = {}
    sizes: set[tuple[int, int]] = set()
    records = session.wand_frames()
    require_each_index_once(session, [r.index for r in records], "frame pairs", "the session is damaged")
    for number, record in enumerate(records):
        progress("finding markers", number, len(records))
        for side, image_name, sha256 in (
            ("left", record.left_image, record.left_sha256),
            ("right", record.right_image, record.right_sha256),
        ):
            image = read_image(session.verify_image(image_name, sha256, f"{side} frame {record.index}"))
            sizes.add((image.shape[1], image.shape[0]))
            labelled, reason = label_markers(detect_blobs(image))
            if labelled is None:
                key = f"{side}: {(reason or 'unlabelled').split(' (')[0]}"
                dropped[key] = dropped.get(key, 0) + 1
                labelled = np.full((3, 2), np.nan)
            views[side].append(labelled)
    if len(sizes) != 1:
        raise SessionError(f"{session.root}: the frames are not all one size ({sorted(sizes)}); the session is damaged")
    size = sizes.pop()
    left, right = np.array(views["left"]), np.array(views["right"])
    result = calibrate_wand(left, right, data.bar_length_mm, size, size, method=method, seed=data.seed or 0, progress=progress)
    calibration = WandResult(
        method=method,
        image_size=size,
        bar_length_mm=data.bar_length_mm,
        K_left=result.K_left.tolist(),
        K_right=result.K_right.tolist(),
        distortion_left=result.distortion_left.tolist(),
        distortion_right=result.distortion_right.tolist(),
        R=result.R.tolist(),
        T_mm=result.T.tolist(),
        std=result.std,
        parameter_names=list(result.parameter_names),
        covariance=result.covariance.tolist() if result.covariance is not None else None,
        wand_score=result.wand_score,
        rms_reprojection_px=float(np.sqrt(np.mean(result.residuals_px**2) * 2)) if len(result.residuals_px) else None,
        frames=len(left),
        frames_used=result.frames_used,
        markers_dropped=dropped,
    )
    calibration.save(session.root / "wand_calibration.json")
    save_wand_observations(session.root, left, right, result.residuals_px, result.residual_camera, result.observed_px)
    build_report(session.root)
    return calibration
