"""``rig stage ...``: manual control of the configured stage, and the geometry check."""

from __future__ import annotations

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
    from rig.hardware import Rig

T = TypeVar("T")


def with_stage(config: RigConfig, action: Callable[[Rig], T], dry_run: bool = False) -> T:
    """Run ``action`` on the opened rig; Ctrl-C or SIGTERM stops the stage (a feed hold) and
    fails with exit 130 saying whether the stop worked."""
    from rig.acquisition import Interrupted, signals_raise_interrupted
    from rig.acquisition.stage import stop_stage_quietly
    from rig.hardware import open_rig

    with open_rig(config, dry_run=dry_run) as rig:
        try:
            with signals_raise_interrupted():
                return action(rig)
        except Interrupted as signal_name:
            stopped = stop_stage_quietly(rig, logging.getLogger("rig.stage"), None)
            raise Failure(f"interrupted by {signal_name}; {stopped}", exit_code=130) from None


def require_homed(rig: Rig, remedy: str = "run 'rig stage home' first") -> None:
    if not rig.stage.status().homed:
        raise Failure(f"the stage is not homed; {remedy}")


def home(rig: Rig) -> np.ndarray:
    rig.stage.home()
    return rig.stage.position()


def move(rig: Rig, position_mm: list[float], relative: bool) -> np.ndarray:
    require_homed(rig)
    return rig.stage.move_by(position_mm) if relative else rig.stage.move_to(position_mm)


def stop(rig: Rig) -> str:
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
        if request.home:
            rig.stage.home()
        require_homed(rig, "run 'rig stage home' first (or give --home)")
        start = request.centre_mm if request.centre_mm is not None else rig.stage.position().tolist()
        positions = check_positions(start, request.travel_mm, config.stage.axes)
        board = Checkerboard((request.columns, request.rows), request.square_mm)
        return measure_geometry(rig, board, camera, positions, progress)

    return with_stage(config, check, dry_run=dry_run), read
