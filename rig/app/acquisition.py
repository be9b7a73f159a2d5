"""``rig acquire``, ``rig run`` and the demo's acquisition: a plan or a script into a session,
and what the session's end means for the command."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from calib.progress import ProgressCallback
from rig.app.errors import Failure
from rig.config import RigConfig
from rig.plan import Plan, PlanStep, load_plan
from rig.records import FrameRecord, SessionDirectory, SessionError

# (frames done, frames in all, what is being taken): the CLI's progress bar.
FrameProgress = Callable[[int, int, str], None]


def acquire_plan(
    config: RigConfig,
    plan: Plan | None,
    out: Path,
    dry_run: bool,
    resume: bool,
    progress: FrameProgress,
    resume_hint: str | None = None,
    use_served: bool = True,
) -> str:
    """Run ``plan`` into a new session at ``out`` (or, with ``resume``, the rest of the plan
    the session there recorded); returns its final status."""
    from rig.hardware import open_rig
    from rig.session import Interrupted, acquire, create_session, open_for_resume, signals_raise_interrupted

    if not resume and plan is None:
        raise Failure("give the plan to acquire (made by 'rig plan selfcal'), or --resume an existing session")
    if resume:
        session = SessionDirectory(out)
        # A clear "is not a session" before anything else; and a session goes on as it began:
        # a dry run on the simulators, a real one on the hardware.
        recorded = session.read()
        if dry_run and not recorded.dry_run:
            raise SessionError(f"{out} was acquired with the configured hardware; resume it without --dry-run")
        dry_run = recorded.dry_run
    elif resume_hint is None:
        session = create_session(out, config, plan, dry_run)
    else:
        session = create_session(out, config, plan, dry_run, resume_hint=resume_hint)
    with session.owned():
        try:
            # From here on a signal leaves the session with a reason, even during start-up
            # (connecting, homing) before the acquisition loop takes over.
            with signals_raise_interrupted():
                records: list[FrameRecord] = []
                if resume:
                    session, plan, records = open_for_resume(out, config)
                assert plan is not None
                total, groups = len(plan.steps()), len(plan.groups)
                progress(len(records), total, "")
                with open_rig(config, dry_run=dry_run, use_served=use_served) as rig:

                    def on_frame(done: int, total: int, step: PlanStep) -> None:
                        progress(done, total, f"group {step.group} of {groups}")

                    return acquire(session, plan, rig, records, on_frame)
        except Interrupted as signal_name:
            session.update(status="interrupted", reason=f"{signal_name} received during start-up; resume with --resume")
            return "interrupted"


def acquire_plan_file(config: RigConfig, plan: Path | None, out: Path, dry_run: bool, resume: bool, progress: FrameProgress) -> str:
    loaded = None if resume or plan is None else load_plan(plan, config.stage.axes)
    return acquire_plan(config, loaded, out, dry_run, resume, progress)


def run_script_file(script: Path, out: Path, config: RigConfig, dry_run: bool, progress: ProgressCallback) -> str:
    from rig.scripting import load_script, run_script

    status = run_script(load_script(script), out, config, dry_run, progress)
    if status == "interrupted":
        raise Failure(f"interrupted; the frames grabbed so far are kept in {out}", exit_code=130)
    return status


def session_outcome(status: str, out: Path) -> str:
    """What a finished acquisition says: a line for a complete session; Failure for one that
    was interrupted (exit 130, resumable) or failed (the session's reason)."""
    session = SessionDirectory(out)
    data, kept = session.read(), session.frame_count()
    if status == "interrupted":
        raise Failure(f"interrupted; {kept} frames kept in {out}; continue with --resume", exit_code=130)
    if status == "failed":
        raise Failure(f"acquisition failed: {data.reason}; {kept} frames are kept in {out}")
    return f"session complete: {kept} frames in {out}"
