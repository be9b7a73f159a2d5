"""``rig wand``: acquire wand frames with a camera pair and calibrate the pair from them."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from calib.wand.markers import detect_blobs, label_markers
from calib.wand.calibration import calibrate
from rig.session import SessionDirectory, SessionError
from rig.storage import append_line_durably, sha256_of, write_bytes_atomic, write_json_atomic, write_png_atomic


def _new_wand_session(out: str | Path, frames: int, seed: int, bar_length_mm: float, dry_run: bool) -> SessionDirectory:
    session = SessionDirectory(out)
    session.create(kind="wand", dry_run=dry_run, bar_length_mm=bar_length_mm, seed=seed, frames_planned=frames, plan=None)
    return session


def _store_pair(session: SessionDirectory, index: int, left: np.ndarray, right: np.ndarray) -> None:
    record = {"index": index, "role": "wand"}
    for side, image in (("left", left), ("right", right)):
        name = f"images/{side}_{index:05d}.png"
        record[f"{side}_image"], record[f"{side}_sha256"] = name, write_png_atomic(session.root / name, image)
    append_line_durably(session.frames_jsonl, record)


def acquire_camera_pair(out: str | Path, config, frames: int, on_frame=None) -> SessionDirectory:
    """Grab ``frames`` pairs from the two cameras of ``config.wand`` while someone waves the
    wand. A camera that stops delivering ends the session as failed, frames kept."""
    from drivers.camera import CameraError
    from drivers.opencv_camera import OpenCVCamera

    if config.wand is None:
        raise SessionError("the config has no [wand] section with the left and right cameras; see docs/config.md")
    session = _new_wand_session(out, frames, 0, config.wand.bar_length_mm, dry_run=False)
    cameras = []
    try:
        for camera in (config.wand.left, config.wand.right):
            cameras.append(OpenCVCamera(camera.source, camera.width_px, camera.height_px, camera.exposure))
        for index in range(frames):
            _store_pair(session, index, cameras[0].grab().image, cameras[1].grab().image)
            if on_frame is not None:
                on_frame(index + 1, frames)
    except CameraError as error:
        session.update(status="failed", reason=f"CameraError: {error}")
        raise
    finally:
        for camera in cameras:
            camera.close()
    session.update(status="complete", reason=None)
    return session


def acquire_fake_wand(out: str | Path, frames: int = 300, seed: int = 0, bar_length_mm: float = 750.6, on_frame=None) -> SessionDirectory:
    """Record the simulated stereo rig of paper 002 watching a waved wand."""
    from fakes.wand import WandImaging, paper_rig, render_wand, wand_trajectory

    session = _new_wand_session(out, frames, seed, bar_length_mm, dry_run=True)
    rig = paper_rig()
    rendered = render_wand(rig, wand_trajectory(frames, seed=seed, spread_mm=(350.0, 200.0, 400.0)), WandImaging(seed=seed))
    for index, (left, right) in enumerate(zip(rendered.left, rendered.right)):
        _store_pair(session, index, left, right)
        if on_frame is not None:
            on_frame(index + 1, frames)
    session.update(status="complete", reason=None)
    return session


def calibrate_wand_session(root: str | Path, method: str = "ba", yaml_out: str | Path | None = None) -> dict:
    session = SessionDirectory(root)
    data = session.read()
    if data.get("kind") != "wand":
        raise SessionError(f"{session.root} is not a wand session (made by 'rig wand acquire')")
    if data["status"] != "complete":
        raise SessionError(f"{session.root} is {data['status']}, not complete")
    views = {"left": [], "right": []}
    dropped: dict[str, int] = {}
    size = None
    for record in session.records():
        for side in ("left", "right"):
            path = session.root / record[f"{side}_image"]
            if not path.exists() or sha256_of(path) != record[f"{side}_sha256"]:
                raise SessionError(f"{session.root}: {record[f'{side}_image']} is missing or damaged")
            image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            size = (image.shape[1], image.shape[0])
            labelled, reason = label_markers(detect_blobs(image))
            if labelled is None:
                key = f"{side}: {reason.split(' (')[0]}"
                dropped[key] = dropped.get(key, 0) + 1
                labelled = np.full((3, 2), np.nan)
            views[side].append(labelled)
    left, right = np.array(views["left"]), np.array(views["right"])
    result = calibrate(left, right, data["bar_length_mm"], method=method, image_size_left=size, image_size_right=size, seed=data.get("seed", 0))
    report = {
        "method": method,
        "K_left": result.K_left.tolist(), "K_right": result.K_right.tolist(),
        "distortion_left": result.distortion_left.tolist(), "distortion_right": result.distortion_right.tolist(),
        "R": result.R.tolist(), "T_mm": result.T.tolist(), "std": result.std, "wand_score": result.wand_score,
        "rms_reprojection_px": float(np.sqrt(np.mean(result.residuals_px**2) * 2)) if len(result.residuals_px) else None,
        "frames": len(left), "frames_used": result.frames_used, "markers_dropped": dropped,
        "convention": "a point X in the left camera's frame is R @ X + T_mm in the right camera's frame",
    }
    write_json_atomic(session.root / "wand_calibration.json", report)
    if yaml_out is not None:
        export_stereo_yaml(result, yaml_out, size)
    return report


def export_stereo_yaml(result, path: str | Path, image_size: tuple[int, int]) -> None:
    """K1, D1, K2, D2, R, T as ``cv2.stereoCalibrate`` users keep them (FileStorage YAML)."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.tmp.yaml")
    storage = cv2.FileStorage(str(temporary), cv2.FILE_STORAGE_WRITE)
    storage.write("image_width", int(image_size[0]))
    storage.write("image_height", int(image_size[1]))
    for name, value in (("K1", result.K_left), ("K2", result.K_right), ("R", result.R)):
        storage.write(name, np.asarray(value, float))
    storage.write("D1", np.array([[*result.distortion_left, 0.0, 0.0, 0.0]]))
    storage.write("D2", np.array([[*result.distortion_right, 0.0, 0.0, 0.0]]))
    storage.write("T", np.asarray(result.T, float).reshape(3, 1))
    storage.release()
    data = temporary.read_bytes()
    temporary.unlink()
    write_bytes_atomic(path, data)
