"""``rig calibrate``: the image pipeline and the calibration core on a session."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from calib import PARAMETER_NAMES
from calib.selfcal.sequence import CapturedFrame, SequenceCalibration, calibrate_sequence
from rig.session import SessionDirectory, SessionError
from rig.storage import sha256_of, write_bytes_atomic, write_json_atomic


def load_frames(session: SessionDirectory) -> list[CapturedFrame]:
    frames = []
    for record in session.records():
        if record["role"] not in ("base", "move"):
            continue  # frames a script grabbed outside self-calibration groups
        path = session.root / record["image"]
        if not path.exists() or sha256_of(path) != record["sha256"]:
            raise SessionError(f"{session.root}: frame {record['index']} ({record['image']}) is missing or damaged")
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        frames.append(CapturedFrame(
            image=image, stage_position_mm=np.asarray(record["readback_mm"], float), group=record["group"],
            role=record["role"], name=f"frame {record['index']}",
        ))
    return frames


def calibrate_session(root: str | Path, method: str = "refined", with_distortion: bool = True) -> tuple[dict, SequenceCalibration]:
    """Calibrate a complete session; write ``calibration.json`` into it; return its content."""
    session = SessionDirectory(root)
    data = session.read()
    if data["status"] != "complete":
        raise SessionError(f"{session.root} is {data['status']}, not complete; finish it with 'rig acquire ... --resume'")
    frames = load_frames(session)
    result = calibrate_sequence(frames, with_distortion=with_distortion)
    report = calibration_report(result, method)
    write_json_atomic(session.root / "calibration.json", report)
    return report, result


def calibration_report(result: SequenceCalibration, method: str) -> dict:
    chosen = result.refined if method == "refined" else result.linear
    refined = result.refined
    report = {
        "method": method,
        "K": chosen.K.tolist(),
        **chosen.as_dict(),
        "std": {name: refined.std[name] for name in PARAMETER_NAMES} if method == "refined" else None,
        "distortion": {"k1": refined.distortion[0], "k2": refined.distortion[1], "p1": refined.distortion[2], "p2": refined.distortion[3]}
        if method == "refined" else None,
        "rms_reprojection_px": refined.rms_px if method == "refined" else None,
        "frames_used": result.frames_used,
        "frames_rejected": result.frames_rejected,
        "rejected": {f.name: f.reason for f in result.frames if not f.used},
        "messages": result.messages,
        "linear": {"K": result.linear.K.tolist(), **result.linear.as_dict(), "condition_number": result.linear.condition_number},
        "stage_to_camera": refined.stage_to_camera.tolist(),
    }
    return report


def export_opencv_yaml(report: dict, path: str | Path, image_size: tuple[int, int]) -> None:
    """camera_matrix, distortion_coefficients (k1 k2 p1 p2 0) and image size, as
    ``cv2.FileStorage`` writes them, atomically."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.tmp.yaml")
    storage = cv2.FileStorage(str(temporary), cv2.FILE_STORAGE_WRITE)
    storage.write("image_width", int(image_size[0]))
    storage.write("image_height", int(image_size[1]))
    storage.write("camera_matrix", np.asarray(report["K"], float))
    distortion = report.get("distortion") or {"k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0}
    storage.write("distortion_coefficients", np.array([[distortion["k1"], distortion["k2"], distortion["p1"], distortion["p2"], 0.0]]))
    storage.release()
    data = temporary.read_bytes()
    temporary.unlink()
    write_bytes_atomic(path, data)
