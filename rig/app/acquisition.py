"""``rig acquire``, ``rig run`` and the demo's acquisition: a plan or a script into a session,
and what the session's end means for the command."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from calib.progress import ProgressCallback
from rig.app.errors import Failure
from rig.config import RigConfig
from rig.plan import Plan, PlanStep, load_plan
from rig.records import SessionDirectory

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
    from rig.acquisition.plan import PlanSource, run_plan
    from rig.session import create_session

    if not resume and plan is None:
        raise Failure("give the plan to acquire (made by 'rig plan selfcal'), or --resume an existing session")
    if resume:
        session = SessionDirectory(out)
        total = session.read().frames_planned or 0  # and a clear "is not a session" before anything else
    else:
        assert plan is not None
        if resume_hint is None:
            session = create_session(out, config, plan, dry_run)
        else:
            session = create_session(out, config, plan, dry_run, resume_hint=resume_hint)
        total = len(plan.steps())
    source = PlanSource(config, plan, dry_run, use_served)
    progress(session.frame_count() if resume else 0, total, "")

    def on_step(done: int, total: int, step: PlanStep) -> None:
        assert source.plan is not None
        progress(done, total, f"group {step.group} of {len(source.plan.groups)}")

    return run_plan(session, source, resume, on_step)


def acquire_plan_file(config: RigConfig, plan: Path | None, out: Path, dry_run: bool, resume: bool, progress: FrameProgress) -> str:
    loaded = None if resume or plan is None else load_plan(plan, config.stage.axes)
    return acquire_plan(config, loaded, out, dry_run, resume, progress)


def run_script_file(script: Path | None, out: Path, config: RigConfig, dry_run: bool, resume: bool, progress: ProgressCallback) -> str:
    from rig.scripting import load_script, run_script

    if not resume and script is None:
        raise Failure("give the script to run (TOML; see docs/user-guide.md), or --resume an existing scripted session")
    loaded = None if resume or script is None else load_script(script)
    return run_script(loaded, out, config, dry_run, progress, resume=resume)


def session_outcome(status: str, out: Path, go_on: str) -> str:
    """What a finished acquisition says: a line for a complete session; Failure for one that
    was interrupted (exit 130, resumable: ``go_on`` says how) or failed (the session's reason)."""
    session = SessionDirectory(out)
    data, kept = session.read(), session.frame_count()
    if status == "interrupted":
        raise Failure(f"interrupted; {kept} frames kept in {out}; continue with {go_on}", exit_code=130)
    if status == "failed":
        raise Failure(f"acquisition failed: {data.reason}; {kept} frames are kept in {out}")
    return f"session complete: {kept} frames in {out}"
