"""``rig stage ...``: manual control of the configured stage, and the geometry check."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from calib.progress import ProgressCallback
from rig.app.errors import Failure
from rig.config import RigConfig

if TYPE_CHECKING:
    from rig.geometry_check import GeometryCheck
    from rig.hardware import Rig, StageRig

T = TypeVar("T")
R = TypeVar("R", bound="StageRig")


def _stopped_on_signal(opened: contextlib.AbstractContextManager[R], action: Callable[[R], T]) -> T:
    from rig.acquisition import Interrupted, signals_raise_interrupted
    from rig.acquisition.stage import stop_stage_quietly

    with opened as rig:
        try:
            with signals_raise_interrupted():
                return action(rig)
        except Interrupted as signal_name:
            stopped = stop_stage_quietly(rig, logging.getLogger("rig.stage"), None)
            raise Failure(f"interrupted by {signal_name}; {stopped}", exit_code=130) from None


def with_stage(config: RigConfig, action: Callable[[StageRig], T], dry_run: bool = False) -> T:
    """Run ``action`` on the opened stage alone (no camera is opened: a gantry can be jogged
    with its camera unplugged); Ctrl-C or SIGTERM stops the stage (a feed hold) and fails with
    exit 130 saying whether the stop worked."""
    from rig.hardware import open_stage

    return _stopped_on_signal(open_stage(config, dry_run=dry_run), action)


def with_rig(config: RigConfig, action: Callable[[Rig], T], dry_run: bool = False) -> T:
    """``with_stage`` for an action that needs the camera too."""
    from rig.hardware import open_rig

    return _stopped_on_signal(open_rig(config, dry_run=dry_run), action)


def require_homed(rig: StageRig, remedy: str = "run 'rig stage home' first") -> None:
    if not rig.stage.status().homed:
        raise Failure(f"the stage is not homed; {remedy}")


def home(rig: StageRig) -> np.ndarray:
    rig.stage.home()
    return rig.stage.position()


def move(rig: StageRig, position_mm: list[float], relative: bool) -> np.ndarray:
    require_homed(rig)
    return rig.stage.move_by(position_mm) if relative else rig.stage.move_to(position_mm)


def unlock(rig: StageRig) -> str:
    """Clear the alarm or fault the stage reports, and say what it was and what state the
    stage is left in; a stage with no alarm is told nothing (GRBL's $X would drop a good
    homing for nothing)."""
    before = rig.stage.status()
    if before.alarm is None:
        homed = "homed" if before.homed else "not homed"
        return f"no alarm to clear: the stage is {before.state}, {homed}; nothing was sent"
    rig.stage.clear_alarm()
    after = rig.stage.status()
    if after.alarm is not None:
        return f"the alarm did not clear ({before.alarm}): now {after.alarm}; check the machine"
    advice = "home the stage before trusting its position" if not after.homed else "the stage is still homed"
    return f"alarm cleared ({before.alarm}); {advice}"


def stop(rig: StageRig) -> str:
    """Stop whatever moves, and say what was found and where the stage is."""
    found = rig.stage.found_moving  # a controller found moving as it connected is held, and said so
    rig.stage.stop()
    status = rig.stage.status()
    return f"{found + '; ' if found else ''}stopped: {status.state} at {np.round(status.position_mm, 3).tolist()} mm"


@dataclass(frozen=True)
class GeometryRequest:
    """``rig stage check-geometry``'s arguments, parsed: the board and where to measure."""

    columns: int
    rows: int
    square_mm: float
    intrinsics: Path
    travel_mm: float
    centre_mm: list[float] | None
    home: bool


def geometry_request(board: str, square_mm: float, intrinsics: Path, travel_mm: float, centre: str | None, home: bool) -> GeometryRequest:
    try:
        columns, rows = (int(n) for n in board.lower().split("x"))
    except ValueError:
        raise Failure(f"--board {board!r} is not COLUMNSxROWS (inner corners, e.g. 9x6)") from None
    if columns < 3 or rows < 3:
        raise Failure(f"--board {board}: at least 3x3 inner corners are needed")
    try:
        centre_mm = [float(v) for v in centre.split(",")] if centre else None
    except ValueError:
        raise Failure(f"--centre {centre!r} is not X,Y,Z in mm (e.g. --centre=-150,-150,-150)") from None
    return GeometryRequest(columns, rows, square_mm, intrinsics, travel_mm, centre_mm, home)


def check_geometry(config: RigConfig, request: GeometryRequest, dry_run: bool, progress: ProgressCallback) -> tuple[GeometryCheck, str]:
    """Measure the stage's axis map; the result and a line saying which intrinsics were read."""
    from calib.geometry.board import Checkerboard
    from rig.export import load_camera_model
    from rig.geometry_check import check_positions, measure_geometry

    camera, read = load_camera_model(request.intrinsics)

    def check(rig: Rig) -> GeometryCheck:
        # A dry run's own simulator is homed for the user, as a dry-run acquisition's is; a
        # served simulator, like hardware, only by --home or 'rig stage home'.
        if request.home or (rig.simulator is not None and not rig.stage.status().homed):
            rig.stage.home()
        require_homed(rig, "run 'rig stage home' first (or give --home)")
        start = request.centre_mm if request.centre_mm is not None else rig.stage.position().tolist()
        positions = check_positions(start, request.travel_mm, config.stage.axes)
        board = Checkerboard((request.columns, request.rows), request.square_mm)
        return measure_geometry(rig, board, camera, positions, progress)

    return with_rig(config, check, dry_run=dry_run), read
