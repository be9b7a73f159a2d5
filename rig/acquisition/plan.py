"""A plan's steps as a session: move, verify, settle, grab, store each of them in turn."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from contextlib import AbstractContextManager

from rig.acquisition.lifecycle import Acquisition, run
from rig.acquisition.stage import StageSource
from rig.config import RigConfig
from rig.hardware import Rig
from rig.plan import Plan, PlanStep
from rig.records import SessionDirectory
from rig.session import frame_record, open_for_resume

# (frames done, frames in all, the step just taken)
StepDone = Callable[[int, int, PlanStep], None]


class PlanSource(StageSource):
    """A plan session's rig, or one already open (``rig``); a resume takes the session's own plan."""

    def __init__(
        self, config: RigConfig, plan: Plan | None = None, dry_run: bool = False, use_served: bool = True, rig: Rig | None = None
    ) -> None:
        super().__init__(config, dry_run, use_served)
        self.plan, self.rig = plan, rig

    def resume(self, session: SessionDirectory) -> int:
        data, self.plan, records = open_for_resume(session, self.config, self.dry_run)
        self.dry_run = data.dry_run
        return len(records)

    def connect(self) -> AbstractContextManager[Rig]:
        return contextlib.nullcontext(self.rig) if self.rig is not None else super().connect()

    def take_steps(self, acquisition: Acquisition[Rig], on_step: StepDone | None = None) -> None:
        """The steps of the plan not yet taken, a frame each."""
        assert self.plan is not None, "a new session is given its plan, a resumed one reads its own"
        rig, log, planned = acquisition.devices, acquisition.log, self.plan.steps()
        for index in range(acquisition.kept, len(planned)):
            step = planned[index]
            started = time.monotonic()
            read_back = rig.stage.move_to(step.target_mm)
            frame = rig.camera.grab()
            record = frame_record(index, index, step.group, step.role, step.move, step.target_mm, read_back, frame)
            acquisition.writer.submit_frame(frame, record)
            log.info("frame %d group %d %s at %s mm (%.3f s)", index, step.group, step.role, record.readback_mm, time.monotonic() - started)
            if on_step is not None:
                on_step(index + 1, len(planned), step)


def run_plan(session: SessionDirectory, source: PlanSource, resume: bool = False, on_step: StepDone | None = None) -> str:
    """Every remaining step of the plan into ``session``; its final status."""
    return run(Acquisition(session, source, resume), lambda acquisition: source.take_steps(acquisition, on_step))


def acquire(
    session: SessionDirectory, plan: Plan | None, rig: Rig, on_step: StepDone | None = None, resume_with: RigConfig | None = None
) -> str:
    """``plan`` into ``session`` with a rig already open; with ``resume_with`` (the config the
    resume is asked with, checked against the session's) the rest of the session's own plan."""
    config = resume_with or RigConfig.model_validate(session.read().config)
    return run_plan(session, PlanSource(config, plan, rig=rig), resume_with is not None, on_step)
