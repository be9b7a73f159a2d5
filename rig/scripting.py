"""Scripted sessions: your own sequence of moves and grabs, as a script file (``rig run``)
or in Python (``rig.Session``). Sessions land on disk in the same format as ``rig acquire``'s
and calibrate the same way; frames grabbed inside ``selfcal_group`` steps are the ones
``rig calibrate`` uses.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from calib.progress import ProgressCallback, no_progress
from calib.selfcal.sequence import orthogonality_problem
from drivers.stage.base import Millimetres, check_limits
from rig.acquisition.lifecycle import Acquisition
from rig.acquisition.stage import StageSource
from rig.config import AxisConfig, RigConfig, tomllib
from rig.hardware import Rig
from rig.reading import read_text
from rig.records import FrameRecord, SessionDirectory, SessionError
from rig.session import check_resumable, create_session, frame_record, keep_recorded_frames


class Session:
    """A scripted acquisition as a context manager::

        with Session("out/session", dry_run=True) as session:
            session.home()
            session.selfcal_group([-150, -150, -150], [[120, 0, 60], [-30, 100, 60]])

    On a clean exit the session is ``complete``; on Ctrl-C, SIGTERM or an error the stage is
    stopped, every grabbed frame is kept, and the status says why. ``resume=True`` goes on
    with such a session: the same code runs again, and its steps up to the last frame kept
    are retraced without moving or grabbing (homing is done again, waits are skipped), each
    checked against the frame it recorded; then the stage returns to that frame's position
    and the session goes on from there.
    """

    def __init__(
        self,
        out: str | Path,
        config: RigConfig | None = None,
        dry_run: bool = False,
        script: dict[str, Any] | None = None,
        resume: bool = False,
        resume_hint: str = ", or open it with Session(..., resume=True) to continue it",
    ) -> None:
        self.config = config or RigConfig()
        self._resume_hint = resume_hint
        self.out, self.dry_run, self.script, self.resume = Path(out), dry_run, script, resume
        self._index = 0
        self._step = 0
        self._group = 0
        self._last_target: np.ndarray | None = None  # the last commanded position, for frame records
        self._retrace: list[FrameRecord] = []  # the frames a resumed session kept, to retrace
        self._position: np.ndarray | None = None  # where the stage would be, while retracing
        self._acquisition: Acquisition[Rig] | None = None

    def __enter__(self) -> Session:
        if self.resume:
            directory = SessionDirectory(self.out)
        else:
            script = self.script or {"python": True}
            directory = create_session(self.out, self.config, None, self.dry_run, script=script, resume_hint=self._resume_hint)
        acquisition = self._acquisition = Acquisition(directory, ScriptSource(self), self.resume)
        acquisition.__enter__()
        self.directory, self.log, self.rig, self.writer = directory, acquisition.log, acquisition.devices, acquisition.writer
        self.log.info("scripted session %s", "resumed" if self._retrace else "started")
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None) -> None:
        assert self._acquisition is not None
        self._acquisition.__exit__(kind, error, traceback)

    @property
    def status(self) -> str | None:
        """How the session ended ('complete', 'interrupted', 'failed'); None while it runs."""
        return self._acquisition.status if self._acquisition is not None else None

    def _retracing(self) -> bool:
        return self._index < len(self._retrace)

    # -- steps ------------------------------------------------------------------------

    def home(self) -> np.ndarray:
        self._step += 1
        self.rig.stage.home()
        self._position = self.rig.stage.position()
        return self._position

    def move_to(self, position_mm: Millimetres) -> np.ndarray:
        self._step += 1
        self._last_target = np.asarray(position_mm, float)
        if self._retracing():
            self._position = self._last_target
            return self._last_target
        self._last_read_back = self.rig.stage.move_to(self._last_target)
        return self._last_read_back

    def move_by(self, delta_mm: Millimetres) -> np.ndarray:
        here = self._position if self._retracing() and self._position is not None else self.rig.stage.position()
        return self.move_to(here + np.asarray(delta_mm, float))

    def wait(self, seconds: float) -> None:
        self._step += 1
        if not self._retracing():
            time.sleep(seconds)

    def grab(self, group: int | None = None, role: str = "extra", move: int | None = None) -> FrameRecord:
        """Grab at the current position and store the frame; returns its record."""
        self._step += 1
        if self._retracing():
            return self._retrace_grab(group, role, move)
        frame = self.rig.camera.grab()
        status = self.rig.stage.status()
        commanded = self._last_target if self._last_target is not None else status.position_mm
        record = frame_record(self._index, self._step, group, role, move, commanded, status.position_mm, frame)
        self.writer.submit_frame(frame, record)
        self._index += 1
        return record

    def _retrace_grab(self, group: int | None, role: str, move: int | None) -> FrameRecord:
        """The frame the session kept for this grab, if it is the same grab; after the last
        one kept the stage goes back to where it was taken."""
        recorded = self._retrace[self._index]
        expected = self._last_target if self._last_target is not None else self._position
        near = 2 * self.rig.stage.tolerance_mm + 1e-6
        same_place = expected is None or np.allclose(recorded.commanded_mm, expected, rtol=0, atol=near)
        if (recorded.step, recorded.group, recorded.role, recorded.move) != (self._step, group, role, move) or not same_place:
            raise SessionError(
                f"resuming {self.out}: step {self._step} does not retrace frame {recorded.index} of the session (recorded at"
                f" step {recorded.step}, {recorded.role} of group {recorded.group}, at {recorded.commanded_mm} mm); resume"
                " with the script that started it"
            )
        self._index += 1
        self._last_target, self._position = np.asarray(recorded.commanded_mm, float), np.asarray(recorded.readback_mm, float)
        if not self._retracing():
            self.log.info("retraced %d frames; back to %s mm", self._index, recorded.commanded_mm)
            self.rig.stage.move_to(self._last_target)
        return recorded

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


class ScriptSource(StageSource):
    """A scripted session's rig; a resume hands the session the frames to retrace. The stage
    is the script's to home, except on a resume (its homing already happened)."""

    homed_on_resume_only = True
    command = "rig run"

    def __init__(self, session: Session) -> None:
        super().__init__(session.config, session.dry_run)
        self.session = session

    def resume(self, directory: SessionDirectory) -> int:
        data = check_resumable(directory, "selfcal", self.config, self.dry_run)
        if data.plan is not None:
            raise SessionError(f"{directory.root} is a plan's session; resume it with 'rig acquire --resume --out {directory.root}'")
        self.dry_run = self.session.dry_run = data.dry_run  # a session goes on as it began
        self.session._retrace = keep_recorded_frames(directory)
        return len(self.session._retrace)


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


def run_script(
    script: Script | None,
    out: str | Path,
    config: RigConfig,
    dry_run: bool,
    progress: ProgressCallback = no_progress,
    resume: bool = False,
) -> str:
    """Run a script into a new session (with ``resume``, the rest of the script the session
    at ``out`` recorded); its final status, the reason in session.json."""
    if resume:
        script = recorded_script(out)
    assert script is not None, "a new session is given its script"
    check_script_envelope(script, config.stage.axes)
    total = count_steps(script.steps)
    done = 0

    def on_step() -> None:
        nonlocal done
        done += 1
        progress("script steps", done, total)

    recorded = script.model_dump(mode="json")
    session = Session(out, config, dry_run, script=recorded, resume=resume, resume_hint=", or add --resume to continue it")
    try:
        with session:
            progress("script steps", 0, total)
            run_steps(session, script.steps, on_step)
    except Exception:
        if session.status is None:  # refused before it started: nothing was recorded
            raise
    assert session.status is not None
    return session.status


def recorded_script(out: str | Path) -> Script:
    """The script a scripted session at ``out`` recorded, to resume it."""
    data = SessionDirectory(out).read()
    if data.script is None:
        raise SessionError(f"{out} is a plan's session; resume it with 'rig acquire --resume --out {out}'")
    if "steps" not in data.script:
        raise SessionError(f"{out} was written by a Python program; resume it there, with Session(..., resume=True)")
    return Script.model_validate(data.script)
