"""``rig demo``: plan, acquire on the built-in fake rig, calibrate, and hold the result against
the simulated world's truth."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from calib.progress import ProgressCallback
from rig.app.acquisition import FrameProgress, acquire_plan, session_outcome
from rig.config import RigConfig
from rig.plan import Plan
from rig.records import SelfcalResult

if TYPE_CHECKING:
    from calib.selfcal.sequence import SequenceCalibration

# rig demo makes its own session folder unless told where, so it never offers --resume.
RESUME_HINT = " (rig demo makes a new one when --out is omitted)"


def demo_config(seed: int, camera: str) -> RigConfig:
    """The built-in fake rig, with the GenICam driver on a simulated GigE Vision camera for
    ``camera = "genicam"``."""
    if camera == "genicam":
        return RigConfig.model_validate({"fake": {"seed": seed}, "camera": {"driver": "genicam", "serial": "DEMO0001"}})
    return RigConfig.model_validate({"fake": {"seed": seed}})


def demo_plan(config: RigConfig, groups: int, seed: int) -> Plan:
    from rig.plan import plan_selfcal

    return plan_selfcal(config.stage.axes, config.plan, groups=groups, seed=seed)


def acquire_demo(config: RigConfig, plan: Plan, out: Path | None, frames: FrameProgress) -> Path:
    """The plan acquired on the fake rig into ``out`` (a new temporary folder when None)."""
    out = out or Path(tempfile.mkdtemp(prefix="rig-demo-"))
    # The demo is self-contained: its own simulator, never one 'rig sim start' serves.
    status = acquire_plan(config, plan, out, dry_run=True, resume=False, progress=frames, resume_hint=RESUME_HINT, use_served=False)
    if status != "complete":
        session_outcome(status, out, "'rig demo', which starts a new session")
    return out


def calibrate_demo(
    config: RigConfig, out: Path, progress: ProgressCallback
) -> tuple[SelfcalResult, SequenceCalibration, dict[str, float], list[list[float]]]:
    """The calibration (its report not yet written: ``rig.calibration.write_report``), and the
    true intrinsics (and K) of the simulated camera."""
    from rig.calibration import calibrate_session
    from rig.hardware import simulated_world

    result, sequence = calibrate_session(out, progress=progress, report=False)
    camera = simulated_world(config).camera
    truth = {"fu": camera.fu, "fv": camera.fv, "skew": camera.skew, "u0": camera.u0, "v0": camera.v0}
    return result, sequence, truth, camera.K.tolist()
