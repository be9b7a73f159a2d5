"""``rig calibrate``: the image pipeline and the calibration core on a session."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from calib import PARAMETER_NAMES, CapturedFrame, Intrinsics, SelfcalMethod, SequenceCalibration, calibrate_sequence
from calib.methods import parse_method
from calib.selfcal.refine import DISTORTION_NAMES
from rig.plan import Plan
from rig.records import SelfcalResult, SessionDirectory, SessionError
from rig.storage import write_file_storage_atomic

# Real lenses distort: the rig always estimates k1 k2 p1 p2 beside the five intrinsics.
ESTIMATE_DISTORTION = True


def read_image(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise SessionError(f"{path} cannot be read as an image; the session is damaged")
    return image


def load_frames(session: SessionDirectory) -> list[CapturedFrame]:
    frames = []
    for record in session.frames():
        if record.role == "extra" or record.group is None:
            continue  # frames a script grabbed outside self-calibration groups
        path = session.verify_image(record.image, record.sha256, f"frame {record.index}")
        frames.append(
            CapturedFrame(
                image=read_image(path),
                stage_position_mm=np.asarray(record.readback_mm, float),
                group=record.group,
                role=record.role,
                name=f"frame {record.index}",
            )
        )
    return frames


def calibrate_session(root: str | Path, method: SelfcalMethod | str = SelfcalMethod.REFINED) -> tuple[SelfcalResult, SequenceCalibration]:
    """Calibrate a complete session; write ``calibration.json`` into it; return the result."""
    method = parse_method(SelfcalMethod, method)
    session = SessionDirectory(root)
    data = session.read_complete("selfcal")
    sequence = calibrate_sequence(load_frames(session), with_distortion=ESTIMATE_DISTORTION)
    result = selfcal_result(sequence, method, plan=data.plan, script=data.script)
    result.save(session.root / "calibration.json")
    return result, sequence


def selfcal_result(
    sequence: SequenceCalibration, method: SelfcalMethod, plan: Plan | None = None, script: dict[str, Any] | None = None
) -> SelfcalResult:
    """The calibration record of a sequence: the chosen estimate, and the refinement's
    uncertainty, distortion and residuals where the method is ``refined``."""
    refined, linear = sequence.refined, sequence.linear
    is_refined = method is SelfcalMethod.REFINED
    chosen = refined if is_refined else linear
    return SelfcalResult.model_validate(
        {
            "method": method,
            "image_size": sequence.image_size,
            **_estimate(chosen),
            "std": {name: refined.std[name] for name in PARAMETER_NAMES} if is_refined else None,
            "parameter_names": list(refined.std),  # the covariance's order
            "covariance": np.asarray(refined.covariance).tolist() if is_refined else None,
            "distortion": dict(zip(DISTORTION_NAMES, map(float, refined.distortion), strict=True)) if is_refined else None,
            "rms_reprojection_px": refined.rms_px if is_refined else None,
            "frame_rms_px": {f.name: f.residual_rms_px for f in sequence.frames if f.used and np.isfinite(f.residual_rms_px)}
            if is_refined
            else {},
            "frames_used": sequence.frames_used,
            "frames_rejected": sequence.frames_rejected,
            "rejected": {f.name: f.reason for f in sequence.frames if not f.used},
            "messages": sequence.messages,
            "linear": {**_estimate(linear), "condition_number": linear.condition_number},
            "stage_to_camera": refined.stage_to_camera.tolist(),
            "plan": plan,
            "script": script,
        }
    )


def _estimate(solution: Intrinsics) -> dict[str, Any]:
    """K and the five named intrinsics of an estimate, as the result records them."""
    return {"K": solution.K.tolist(), **solution.as_dict()}


def export_opencv_yaml(result: SelfcalResult, path: str | Path) -> None:
    """camera_matrix, distortion_coefficients (k1 k2 p1 p2 0) and image size, as
    ``cv2.FileStorage`` writes them, atomically."""
    write_file_storage_atomic(
        path,
        {
            "image_width": int(result.image_size[0]),
            "image_height": int(result.image_size[1]),
            "camera_matrix": result.camera_matrix,
            "distortion_coefficients": result.distortion_coefficients.reshape(1, 5),
        },
    )
