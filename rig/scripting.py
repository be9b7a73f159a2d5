"""Scripted sessions: your own sequence of moves and grabs, as a script file (``rig run``)
or in Python (``rig.Session``). Sessions land on disk in the same format as ``rig acquire``'s
and calibrate the same way; frames grabbed inside ``selfcal_group`` steps are the ones
``rig calibrate`` uses.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from calib.progress import ProgressCallback, no_progress
from calib.selfcal.sequence import orthogonality_problem
from drivers.stage import StageError
from drivers.stage.base import Millimetres, check_limits
from rig.config import AxisConfig, RigConfig, tomllib
from rig.hardware import open_rig
from rig.reading import read_text
from rig.records import FrameRecord, SessionError
from rig.remedies import failure_reason
from rig.session import FrameWriter, Interrupted, create_session, frame_record, session_logger, signals_raise_interrupted, stop_quietly

# Scripts are not resumable: a failed one is run again.
RERUN = "then run the script again with a new --out"


class Session:
    """A scripted acquisition as a context manager::

        with Session("out/session", dry_run=True) as session:
            session.home()
            session.selfcal_group([-150, -150, -150], [[120, 0, 60], [-30, 100, 60]])

    On a clean exit the session is ``complete``; on Ctrl-C, SIGTERM or an error the stage is
    stopped, every grabbed frame is kept, and the status says why.
    """

    def __init__(
        self, out: str | Path, config: RigConfig | None = None, dry_run: bool = False, script: dict[str, Any] | None = None
    ) -> None:
        self.config = config or RigConfig()
        self.out, self.dry_run, self.script = Path(out), dry_run, script
        self._stack = contextlib.ExitStack()
        self._index = 0
        self._step = 0
        self._group = 0
        self._last_target: np.ndarray | None = None  # the last commanded position, for frame records

    def __enter__(self) -> Session:
        self.directory = create_session(self.out, self.config, None, self.dry_run, script=self.script or {"python": True})
        self.log = session_logger(self.directory)
        try:
            self.rig = self._stack.enter_context(open_rig(self.config, dry_run=self.dry_run))
            self.directory.update(stage_identity=self.rig.stage.identity())
            self._stack.enter_context(signals_raise_interrupted())
        except BaseException:
            self._stack.close()
            raise
        self._writer = FrameWriter(self.directory)
        self.log.info("scripted session started")
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None) -> None:
        try:
            self._writer.close()
        except OSError as write_error:
            kind, error = type(write_error), write_error
        if kind is None:
            self.directory.update(status="complete", reason=None)
            self.log.info("complete: %d frames", self._index)
        else:
            interrupted = kind in (Interrupted, KeyboardInterrupt)
            stopped = stop_quietly(self.rig, self.log, None if interrupted else error)
            status = "interrupted" if interrupted else "failed"
            reason = f"{kind.__name__}: {error}; {stopped}" if interrupted or error is None else failure_reason(error, stopped, RERUN)
            self.directory.update(status=status, reason=reason)
            self.log.error("%s: %s", status, error)
        self._stack.close()

    # -- steps ------------------------------------------------------------------------

    def home(self) -> np.ndarray:
        self._step += 1
        self.rig.stage.home()
        return self.rig.stage.position()

    def move_to(self, position_mm: Millimetres) -> np.ndarray:
        self._step += 1
        self._last_target = np.asarray(position_mm, float)
        self._last_read_back = self.rig.stage.move_to(self._last_target)
        return self._last_read_back

    def move_by(self, delta_mm: Millimetres) -> np.ndarray:
        return self.move_to(self.rig.stage.position() + np.asarray(delta_mm, float))

    def wait(self, seconds: float) -> None:
        self._step += 1
        time.sleep(seconds)

    def grab(self, group: int | None = None, role: str = "extra", move: int | None = None) -> FrameRecord:
        """Grab at the current position and store the frame; returns its record."""
        self._step += 1
        frame = self.rig.camera.grab()
        status = self.rig.stage.status()
        commanded = self._last_target if self._last_target is not None else status.position_mm
        record = frame_record(self._index, self._step, group, role, move, commanded, status.position_mm, frame)
        self._writer.submit(frame, record)
        self._index += 1
        return record

    def selfcal_group(self, base_mm: Millimetres, moves_mm: Sequence[Millimetres]) -> None:
        """A base frame and one frame after each (mutually orthogonal) move from the base."""
        problem = orthogonality_problem(moves_mm)
        if problem:
            raise ValueError(f"selfcal_group: {problem}")
        base = np.asarray(base_mm, float)
        for position in [base, *(base + np.asarray(m, float) for m in moves_mm)]:
            check_limits(position, self.rig.stage.limits)  # the whole group, before its first move
        self._group += 1
        self.move_to(base)
        self.grab(self._group, "base", 0)
        for number, move in enumerate(moves_mm, start=1):
            self.move_to(base + np.asarray(move, float))
            self.grab(self._group, "move", number)


# -- script files -------------------------------------------------------------------


class _Step(BaseModel):
    model_config = ConfigDict(extra="forbid")


class HomeStep(_Step):
    type: Literal["home"]


class MoveToStep(_Step):
    type: Literal["move_to"]
    position_mm: list[float]


class MoveByStep(_Step):
    type: Literal["move_by"]
    delta_mm: list[float]


class WaitStep(_Step):
    type: Literal["wait"]
    seconds: float = Field(ge=0, le=3600)


class GrabStep(_Step):
    type: Literal["grab"]


class SelfcalGroupStep(_Step):
    type: Literal["selfcal_group"]
    base_mm: list[float]
    moves_mm: list[list[float]] = Field(min_length=2, max_length=3)

    @model_validator(mode="after")
    def _orthogonal(self) -> SelfcalGroupStep:
        if len({len(m) for m in self.moves_mm}) != 1:
            raise ValueError("every move of the group needs the same number of coordinates")
        problem = orthogonality_problem(self.moves_mm)
        if problem:
            raise ValueError(problem)
        return self


class RepeatStep(_Step):
    type: Literal["repeat"]
    count: int = Field(ge=1, le=10000)
    steps: list[Step]


Step = Annotated[HomeStep | MoveToStep | MoveByStep | WaitStep | GrabStep | SelfcalGroupStep | RepeatStep, Field(discriminator="type")]
RepeatStep.model_rebuild()


class Script(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = "script"
    steps: list[Step] = Field(min_length=1)


def load_script(path: str | Path) -> Script:
    path = Path(path)
    text = read_text(path, SessionError)
    try:
        return Script.model_validate(tomllib.loads(text))
    except tomllib.TOMLDecodeError as error:
        raise SessionError(f"{path}: {error}; fix the TOML") from None
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise SessionError(
            f"{path}: {where}: {first['msg']} (step types: home, move_to, move_by, wait, grab, repeat, selfcal_group)"
        ) from None


def count_steps(steps: Sequence[Step]) -> int:
    """How many steps a script runs, repeats unrolled."""
    return sum(step.count * count_steps(step.steps) if isinstance(step, RepeatStep) else 1 for step in steps)


def run_steps(session: Session, steps: Sequence[Step], on_step: Callable[[], None] = lambda: None) -> None:
    for step in steps:
        if step.type == "home":
            session.home()
        elif step.type == "move_to":
            session.move_to(step.position_mm)
        elif step.type == "move_by":
            session.move_by(step.delta_mm)
        elif step.type == "wait":
            session.wait(step.seconds)
        elif step.type == "grab":
            session.grab()
        elif step.type == "selfcal_group":
            session.selfcal_group(step.base_mm, step.moves_mm)
        elif step.type == "repeat":
            for _ in range(step.count):
                run_steps(session, step.steps, on_step)
        if step.type != "repeat":
            on_step()


# Beyond this many unrolled steps the static check stops; the driver still checks every move.
ENVELOPE_CHECK_STEPS = 200_000


def check_script_envelope(script: Script, axes: Sequence[AxisConfig]) -> None:
    """Refuse, before anything moves, a script whose moves would leave the soft limits, as
    far as they are known before it runs: every move_to and selfcal_group position, and each
    move_by from the last absolute position (unknown after a home until the next move_to;
    such moves are left to the driver, which checks every target before sending it)."""
    position: np.ndarray | None = None
    visited = 0

    def inside(where: str, target: Sequence[float] | np.ndarray) -> np.ndarray:
        target = np.asarray(target, float)
        if len(target) != len(axes):
            raise SessionError(f"{where}: a position needs {len(axes)} coordinates ({', '.join(a.name for a in axes)}), got {len(target)}")
        for value, axis in zip(target, axes, strict=True):
            if not axis.minimum_mm <= value <= axis.maximum_mm:
                raise SessionError(
                    f"{where}: {axis.name}={value:.3f} mm is outside the soft limits [{axis.minimum_mm:g}, {axis.maximum_mm:g}] mm;"
                    " nothing was moved, fix the script"
                )
        return target

    def walk(steps: Sequence[Step], trail: str) -> None:
        nonlocal position, visited
        for number, step in enumerate(steps, start=1):
            visited += 1
            if visited > ENVELOPE_CHECK_STEPS:
                return
            where = f"{trail}step {number} ({step.type})"
            if isinstance(step, HomeStep):
                position = None
            elif isinstance(step, MoveToStep):
                position = inside(where, step.position_mm)
            elif isinstance(step, MoveByStep) and position is not None:
                position = inside(where, position + inside_shape(where, step.delta_mm, len(axes)))
            elif isinstance(step, SelfcalGroupStep):
                base = inside(where, step.base_mm)
                for move in step.moves_mm:
                    position = inside(where, base + inside_shape(where, move, len(axes)))
            elif isinstance(step, RepeatStep):
                for repetition in range(1, step.count + 1):
                    walk(step.steps, f"{where}, repetition {repetition}: ")
                    if visited > ENVELOPE_CHECK_STEPS:
                        return

    walk(script.steps, "")


def inside_shape(where: str, delta: Sequence[float], coordinates: int) -> np.ndarray:
    if len(delta) != coordinates:
        raise SessionError(f"{where}: a move needs {coordinates} coordinates, got {len(delta)}")
    return np.asarray(delta, float)


def run_script(script: Script, out: str | Path, config: RigConfig, dry_run: bool, progress: ProgressCallback = no_progress) -> str:
    """Run a script into a new session; returns its final status."""
    check_script_envelope(script, config.stage.axes)
    total = count_steps(script.steps)
    done = 0

    def on_step() -> None:
        nonlocal done
        done += 1
        progress("script steps", done, total)

    try:
        with Session(out, config, dry_run, script=script.model_dump(mode="json")) as session:
            progress("script steps", 0, total)
            run_steps(session, script.steps, on_step)
    except (Interrupted, KeyboardInterrupt):
        return "interrupted"
    except StageError:
        return "failed"
    return "complete"
