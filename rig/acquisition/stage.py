"""What every source that moves the stage does as a session starts and stops."""

from __future__ import annotations

import logging
from contextlib import AbstractContextManager
from pathlib import Path

from drivers.stage import NotHomedError, StageError
from rig.acquisition.lifecycle import Acquisition
from rig.config import RigConfig
from rig.hardware import Rig, StageRig, open_rig
from rig.records import SessionDirectory, SessionError
from rig.session import resume_command


class StageSource:
    """A session on the configured rig (its simulators for a dry run): the same controller
    as the session began with, a stage ready to move (from the start, or only on a resume
    with ``homed_on_resume_only``), and the stage stopped on the way out."""

    command = "rig acquire"  # the command that resumes its sessions
    homed_on_resume_only = False

    def __init__(self, config: RigConfig, dry_run: bool = False, use_served: bool = True) -> None:
        self.config, self.dry_run, self.use_served = config, dry_run, use_served

    def go_on(self, root: Path) -> str:
        return f"resume with {resume_command(self.command, root, self.config)}"

    def connect(self) -> AbstractContextManager[Rig]:
        return open_rig(self.config, dry_run=self.dry_run, use_served=self.use_served)

    def start(self, acquisition: Acquisition[Rig]) -> None:
        check_stage_identity(acquisition.session, acquisition.devices)
        if acquisition.kept or not self.homed_on_resume_only:
            require_ready(acquisition.devices, acquisition.log)

    def stop(self, rig: Rig, failure: BaseException | None, log: logging.Logger) -> str:
        return stop_stage_quietly(rig, log, failure)


def check_stage_identity(session: SessionDirectory, rig: Rig) -> None:
    """Record what the stage controller says it is when a session starts; on a resume,
    refuse a different one (a swapped controller), whatever port it is plugged into now."""
    identity = rig.stage.identity()
    recorded = session.read().stage_identity
    if recorded is None:
        session.update(stage_identity=identity)
    elif recorded != identity:
        raise SessionError(
            f"the stage controller connected is {identity!r}, the session started with {recorded!r}; connect that"
            " controller (on any port) and resume, or start a new session"
        )


def require_ready(rig: Rig, log: logging.Logger) -> None:
    """A stage ready to move: a simulator is homed for the user (a dry run's starts in GRBL's
    boot lock, as hardware does, and the user asked for the rehearsal); a real stage in alarm
    or not homed is the user's to see to."""
    status = rig.stage.status()
    if rig.simulator is not None and not status.homed:
        log.info("homing the simulated stage")
        rig.stage.home()
    elif status.alarm:
        raise StageError(
            f"the stage is in alarm ({status.alarm}); check the machine, then 'rig stage home' ('rig stage"
            " unlock' first if homing is refused)"
        )
    elif not status.homed:
        raise NotHomedError("the stage is not homed; run 'rig stage home'")


def stop_stage_quietly(rig: StageRig, log: logging.Logger, failure: BaseException | None) -> str:
    """Stop the stage on the way out and say what is known of it; a stage that cannot even
    stop is logged, not raised, so what comes after (the session's status) still happens."""
    try:
        rig.stage.stop()
    except Exception as error:  # the original failure is what the user needs
        log.error("stop after the failure also failed: %s", error)
        if failure is not None and type(error) is type(failure):
            return "stopping it failed the same way: the stage may still be moving"
        return f"stopping it failed too ({error}): the stage may still be moving"
    return "the stage was stopped"
