"""The `rig` command line.

Nothing heavy is imported at module level (numpy, scipy, pydantic, the drivers): each command
imports what it needs, so that `rig --help` and a mistyped command answer at once."""

from __future__ import annotations

import contextlib
import enum
import errno
import json
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn, TypeVar

import typer
from rich.console import Console

if TYPE_CHECKING:
    from rich.progress import Progress
    from rich.table import Table

    from calib.methods import MethodT
    from calib.progress import ProgressCallback
    from rig.config import RigConfig
    from rig.geometry_check import GeometryCheck
    from rig.hardware import Rig
    from rig.plan import Plan, PlanStep
    from rig.records import ErrorBudgetRecord, FrameRecord, SelfcalResult, SessionDirectory, SplitCheck

T = TypeVar("T")

app = typer.Typer(
    help="activecal: drive a camera-calibration rig and calibrate from it.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode=None,
)
plan_app = typer.Typer(help="Make motion plans.", no_args_is_help=True, rich_markup_mode=None)
stage_app = typer.Typer(help="Manual stage control.", no_args_is_help=True, rich_markup_mode=None)
camera_app = typer.Typer(help="Manual camera control.", no_args_is_help=True, rich_markup_mode=None)
config_app = typer.Typer(help="Check configuration files.", no_args_is_help=True, rich_markup_mode=None)
session_app = typer.Typer(help="Session housekeeping.", no_args_is_help=True, rich_markup_mode=None)
sim_app = typer.Typer(help="A simulated machine that stays on between commands.", no_args_is_help=True, rich_markup_mode=None)
wand_app = typer.Typer(help="Two-camera calibration from a moving three-marker wand.", no_args_is_help=True, rich_markup_mode=None)
app.add_typer(plan_app, name="plan")
app.add_typer(stage_app, name="stage")
app.add_typer(camera_app, name="camera")
app.add_typer(sim_app, name="sim")
app.add_typer(config_app, name="config")
app.add_typer(wand_app, name="wand")
app.add_typer(session_app, name="session")
console = Console()
errors = Console(stderr=True)


def user_errors() -> tuple[type[Exception], ...]:
    """The errors that are a user's to fix: one line and a non-zero exit, no traceback.
    Imported when an exception is being handled, by which time the command has loaded them."""
    from calib import CalibrationError
    from drivers.camera import CameraError
    from drivers.stage import StageError
    from rig.config import ConfigError
    from rig.plan import PlanError
    from rig.records import SessionError

    return (ConfigError, PlanError, SessionError, StageError, CalibrationError, CameraError, ValueError, OSError)


CONFIG_OPTION = typer.Option(None, "--config", help="rig.toml; the built-in fake rig when omitted.")
STAGE_DRY_RUN = typer.Option(
    False, "--dry-run", help="Use the configured stage's simulator: the one 'rig sim start' serves, else one for this command only."
)


def fail(message: str, code: int = 1) -> NoReturn:
    """One line on stderr and a non-zero exit: what a user's mistake gets instead of a traceback."""
    errors.print(f"error: {message}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(code=code)


def explain(error: BaseException) -> str:
    """An error in words a user can act on (a full disk says so, not only its errno)."""
    if isinstance(error, OSError) and error.errno == errno.ENOSPC:
        where = f" writing {error.filename}" if error.filename else ""
        return f"the disk is full{where}; free some space, then run the command again (an acquisition resumes with --resume)"
    return str(error)


def _config(path: Path | None) -> RigConfig:
    from rig.config import ConfigError, load_config

    try:
        return load_config(path)
    except ConfigError as error:
        fail(f"{error.path}: {error.problems[0][0]}: {error.problems[0][1]} (run 'rig config check {error.path}' for all problems)")


def _check_output_folder(out: Path | None) -> None:
    """Before any long work: the folder an output file goes into must exist, and the file not be a folder."""
    if out is None:
        return
    if out.is_dir():
        fail(f"--out {out} is a folder; give the name of a file in it")
    if not out.parent.is_dir():
        fail(f"--out {out}: the folder {out.parent} does not exist; create it or choose another path")


def _method(enum: type[MethodT], value: str) -> MethodT:
    from calib.methods import parse_method

    try:
        return parse_method(enum, value)
    except ValueError as error:
        fail(f"--{error}")


def _print_version(asked: bool) -> None:
    if asked:
        from rig.version import __version__

        console.print(f"activecal {__version__}", markup=False)
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """activecal: drive a camera-calibration rig and calibrate from it."""


# -- plans ---------------------------------------------------------------------------


@plan_app.command("selfcal")
def plan_selfcal_command(
    out: Path = typer.Option(..., "--out", help="Where to write the plan (JSON)."),
    groups: int | None = typer.Option(None, "--groups", help="Groups of orthogonal moves (default from the config: 8)."),
    seed: int = typer.Option(0, min=0, help="Seed of the planner's search."),
    config: Path | None = CONFIG_OPTION,
) -> None:
    """Choose groups of orthogonal translations that make all five intrinsics observable."""
    from rig.plan import plan_selfcal

    _check_output_folder(out)
    rig_config = _config(config)
    try:
        plan = plan_selfcal(rig_config.stage.axes, rig_config.plan, groups=groups, seed=seed)
        plan.save(out)
    except user_errors() as error:
        fail(explain(error))
    console.print(f"plan with {len(plan.groups)} groups ({len(plan.steps())} frames), observability {plan.observability:.3f}: {out}")


# -- acquisition ---------------------------------------------------------------------


@contextlib.contextmanager
def _stages() -> Iterator[ProgressCallback]:
    """A bar on stderr that follows a long computation's stages (calib's progress callback)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=errors, transient=False
    ) as bar:
        task = bar.add_task("starting", total=None)

        def report(stage: str, done: int, total: int) -> None:
            bar.update(task, description=stage, completed=done, total=total)

        yield report


def _progress() -> Progress:
    # Progress is for the person watching, on stderr, so stdout stays data (--json).
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[group]}"),
        TimeRemainingColumn(),
        console=errors,
        transient=False,
    )


def run_acquisition(
    config: RigConfig, plan: Plan | None, out: Path, dry_run: bool, resume: bool, resume_hint: str | None = None, use_served: bool = True
) -> str:
    from rig.hardware import open_rig
    from rig.records import SessionDirectory, SessionError
    from rig.session import Interrupted, acquire, create_session, open_for_resume, signals_raise_interrupted

    if not resume and plan is None:
        raise ValueError("a new acquisition needs a plan")
    if resume:
        session = SessionDirectory(out)
    elif resume_hint is None:
        session = create_session(out, config, plan, dry_run)
    else:
        session = create_session(out, config, plan, dry_run, resume_hint=resume_hint)
    if resume:
        # A clear "is not a session" before anything else; and a session goes on as it began:
        # a dry run on the simulators, a real one on the hardware.
        recorded = session.read()
        if dry_run and not recorded.dry_run:
            raise SessionError(f"{out} was acquired with the configured hardware; resume it without --dry-run")
        dry_run = recorded.dry_run
    with session.owned():
        try:
            # From here on a signal leaves the session with a reason, even during start-up
            # (connecting, homing) before the acquisition loop takes over.
            with signals_raise_interrupted():
                records: list[FrameRecord] = []
                if resume:
                    session, plan, records = open_for_resume(out, config)
                assert plan is not None
                total = len(plan.steps())
                with _progress() as progress, open_rig(config, dry_run=dry_run, use_served=use_served) as rig:
                    task = progress.add_task("frames", total=total, completed=len(records), group="")
                    groups = len(plan.groups)

                    def on_frame(done: int, total: int, step: PlanStep) -> None:
                        progress.update(task, completed=done, group=f"group {step.group} of {groups}")

                    return acquire(session, plan, rig, records, on_frame)
        except Interrupted as signal_name:
            session.update(status="interrupted", reason=f"{signal_name} received during start-up; resume with --resume")
            return "interrupted"


def _report_status(status: str, out: Path) -> None:
    from rig.records import SessionDirectory

    session = SessionDirectory(out)
    data, kept = session.read(), session.frame_count()
    if status == "interrupted":
        fail(f"interrupted; {kept} frames kept in {out}; continue with --resume", code=130)
    if status == "failed":
        fail(f"acquisition failed: {data.reason}; {kept} frames are kept in {out}")
    console.print(f"session complete: {kept} frames in {out}")


@app.command()
def acquire(
    plan: Path | None = typer.Argument(None, help="The plan (JSON); with --resume the session's own plan is used."),
    out: Path = typer.Option(..., "--out", help="Session directory."),
    config: Path | None = CONFIG_OPTION,
    dry_run: bool = typer.Option(False, "--dry-run", help="Replace the configured hardware by its simulators."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted session from its last frame."),
) -> None:
    """Run a plan: move, settle, grab and store every frame of it."""
    from rig.plan import load_plan

    rig_config = _config(config)
    try:
        if resume:
            loaded = None
        elif plan is None:
            fail("give the plan to acquire (made by 'rig plan selfcal'), or --resume an existing session")
        else:
            loaded = load_plan(plan, rig_config.stage.axes)
        status = run_acquisition(rig_config, loaded, out, dry_run, resume)
    except user_errors() as error:
        fail(explain(error))
    _report_status(status, out)


@app.command("run")
def run_command(
    script: Path = typer.Argument(..., help="A session script (TOML; see docs/user-guide.md)."),
    out: Path = typer.Option(..., "--out", help="Session directory."),
    config: Path | None = CONFIG_OPTION,
    dry_run: bool = typer.Option(False, "--dry-run", help="Replace the configured hardware by its simulators."),
) -> None:
    """Run a scripted session: your own moves, waits and grabs."""
    from rig.scripting import load_script, run_script

    rig_config = _config(config)
    try:
        with _stages() as progress:
            status = run_script(load_script(script), out, rig_config, dry_run, progress)
    except user_errors() as error:
        fail(explain(error))
    if status == "interrupted":
        fail(f"interrupted; the frames grabbed so far are kept in {out}", code=130)
    _report_status(status, out)


# -- calibration ---------------------------------------------------------------------


def _intrinsics_table(title: str, result: SelfcalResult, truth: dict[str, float] | None = None) -> Table:
    from rich.table import Table

    from calib import PARAMETER_NAMES

    table = Table(title=title)
    budget = result.budget
    columns = ["parameter"] + (["truth"] if truth else []) + ["linear", "estimate", "1-sigma" + (" (total)" if budget else "")]
    for column in columns + (["error"] if truth else []):
        table.add_column(column, justify="right")
    estimate, linear = result.parameters(), result.linear.model_dump()
    sigma = budget.total if budget else result.std
    for name in PARAMETER_NAMES:
        row = [name] + ([f"{truth[name]:.3f}"] if truth else []) + [f"{linear[name]:.3f}", f"{estimate[name]:.3f}"]
        row.append(f"{sigma[name]:.4f}" if sigma else "-")
        if truth:
            row.append(f"{estimate[name] - truth[name]:+.4f}")
        table.add_row(*row)
    return table


@app.command()
def calibrate(
    session: Path = typer.Argument(..., help="A complete session directory."),
    method: str = typer.Option("refined", help="linear (paper 000) or refined (bundle adjustment)."),
    out: Path | None = typer.Option(None, "--out", help="Also write the camera to this file, as --export says."),
    export_format: str = typer.Option(
        "opencv", "--export", help="Format of --out: opencv, ros (camera_info), kalibr (camchain), colmap (cameras.txt), mrcal, json."
    ),
    keep_skew: bool = typer.Option(
        False, "--keep-skew", help="opencv only: keep K[0,1] (OpenCV's own functions ignore it; the default is the zero-skew refit)."
    ),
    split: bool = typer.Option(False, "--split", help="Also calibrate two disjoint halves of the groups and compare them."),
    config: Path | None = typer.Option(
        None, "--config", help="rig.toml whose [stage.geometry] to use (default: the one the session recorded)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Calibrate the camera from a session's frames; writes calibration.json into it
    (calibration_linear.json for --method linear). The stage's [stage.geometry] gives the
    true displacements and the systematic part of the 1-sigma."""
    from calib import SelfcalMethod
    from rig.calibration import calibrate_session, write_report
    from rig.export import ExportError, check_export_request, export
    from rig.memory import share_one_allocator_arena

    chosen = _method(SelfcalMethod, method)
    _check_output_folder(out)
    geometry = _config(config).stage.geometry if config is not None else None
    if out is None and (keep_skew or export_format != "opencv"):
        fail("--export and --keep-skew say how to write --out; give --out FILE too")
    if out is not None:
        if chosen is SelfcalMethod.LINEAR:
            fail("exports are made from the refined calibration; drop --method linear to write --out")
        try:
            check_export_request(export_format, keep_skew)
        except ExportError as error:
            fail(explain(error))
    share_one_allocator_arena()  # before the progress display's thread takes an arena of its own
    try:
        with _stages() as progress:
            # The report comes after the numbers are printed: matplotlib and its figures are over
            # a quarter of the command's time, and what a user waits for is the calibration.
            result, sequence = calibrate_session(session, chosen, progress, split=split, geometry=geometry, report=False)
        note = export(result, export_format, out, keep_skew=keep_skew) if out is not None else None
    except user_errors() as error:
        fail(explain(error))
    if note is not None:
        errors.print(f"{out}: {note}", markup=False, highlight=False, soft_wrap=True)
    if as_json:
        typer.echo(result.model_dump_json(indent=2))
    else:
        _print_calibration(session, chosen.value, result)
    if chosen is SelfcalMethod.REFINED:
        try:
            with _stages() as progress:
                page = write_report(session, sequence, progress)
        except user_errors() as error:
            fail(f"{explain(error)} (the calibration itself is in {session / 'calibration.json'})")
        if not as_json:
            console.print(f"report: {page}", markup=False)


def _print_calibration(session: Path, method: str, result: SelfcalResult) -> None:
    console.print(_intrinsics_table(f"Calibration of {session} ({method})", result))
    for message in result.messages:
        console.print(message, markup=False)
    if result.rms_reprojection_px is not None:
        console.print(
            f"RMS reprojection {result.rms_reprojection_px:.3f} px; {result.frames_used} frames used, {result.frames_rejected} rejected"
        )
    if result.budget is not None:
        from rig.calibration import budget_note

        console.print(_budget_table(result.budget))
        console.print(budget_note(result.budget), markup=False)
    if result.split is not None:
        console.print(_split_table(result.split))
        console.print(result.split.verdict, markup=False)


def _budget_table(budget: ErrorBudgetRecord) -> Table:
    from rich import box
    from rich.table import Table

    from calib import PARAMETER_NAMES

    table = Table(title="Error budget (1-sigma, px)", box=box.SIMPLE_HEAD)  # no side rules: it fits 80 columns
    for column in ("parameter", "statistical", *budget.terms, "total"):
        table.add_column(column, justify="right", min_width=max(len(word) for word in column.split()))
    for name in PARAMETER_NAMES:
        terms = [f"{values[name]:.4f}" for values in budget.terms.values()]
        table.add_row(name, f"{budget.statistical[name]:.4f}", *terms, f"{budget.total[name]:.4f}")
    return table


def _split_table(split: SplitCheck) -> Table:
    import numpy as np
    from rich.table import Table

    from calib import PARAMETER_NAMES

    table = Table(title=f"Split check: groups {split.a.groups} against {split.b.groups}")
    for column in ("parameter", "half A", "half B", "A - B", "1-sigma of A - B", "sigmas"):
        table.add_column(column, justify="right")
    for name in PARAMETER_NAMES:
        a, b = getattr(split.a, name), getattr(split.b, name)
        sigma = float(np.hypot(split.a.std[name], split.b.std[name]))
        table.add_row(name, f"{a:.3f}", f"{b:.3f}", f"{a - b:+.4f}", f"{sigma:.4f}", f"{abs(a - b) / sigma:.1f}" if sigma else "-")
    return table


# -- the demo ------------------------------------------------------------------------


class DemoCamera(str, enum.Enum):
    fake = "fake"
    genicam = "genicam"


def _print_pair_skew(session: SessionDirectory) -> None:
    from rig.wand import pair_skew_summary

    summary = pair_skew_summary(session.wand_frames())
    if summary is not None:
        console.print(summary, markup=False)


@app.command()
def demo(
    out: Path | None = typer.Option(None, "--out", help="Session directory (a new temporary one when omitted)."),
    seed: int = typer.Option(0, min=0, help="Seed of the simulated world and the planner."),
    groups: int = typer.Option(8, help="Groups of orthogonal translations."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object (calibration and truth)."),
    camera_driver: DemoCamera = typer.Option(
        "fake",
        "--camera",
        help="fake: the fake camera; genicam: the GenICam driver on a simulated GigE Vision camera (the genicam extra).",
    ),
) -> None:
    """Plan, acquire on the built-in fake rig, calibrate, and compare with the truth."""
    from rig.calibration import calibrate_session
    from rig.config import FakeRigConfig, RigConfig
    from rig.plan import plan_selfcal

    config = RigConfig(fake=FakeRigConfig(seed=seed))
    if camera_driver is DemoCamera.genicam:
        config = RigConfig.model_validate({"fake": {"seed": seed}, "camera": {"driver": "genicam", "serial": "DEMO0001"}})
    out = out or Path(tempfile.mkdtemp(prefix="rig-demo-"))
    try:
        plan = plan_selfcal(config.stage.axes, config.plan, groups=groups, seed=seed)
        # The demo is self-contained: its own simulator, never one 'rig sim start' serves.
        status = run_acquisition(
            config, plan, out, dry_run=True, resume=False, resume_hint=" (rig demo makes a new one when --out is omitted)", use_served=False
        )
        if status != "complete":
            _report_status(status, out)
        with _stages() as progress:
            result, _ = calibrate_session(out, progress=progress)
    except user_errors() as error:
        fail(explain(error))
    from rig.hardware import simulated_world

    camera = simulated_world(config).camera
    truth = {"fu": camera.fu, "fv": camera.fv, "skew": camera.skew, "u0": camera.u0, "v0": camera.v0}
    if as_json:
        typer.echo(
            json.dumps({**result.model_dump(mode="json"), "truth": {"K": camera.K.tolist(), **truth}, "session": str(out)}, indent=2)
        )
        return
    console.print(_intrinsics_table(f"Self-calibration on the fake rig ({groups} groups, seed {seed})", result, truth))
    console.print(f"RMS reprojection {result.rms_reprojection_px or 0.0:.3f} px; {result.frames_used} frames used; session kept in {out}")
    if result.budget is not None:
        from rig.calibration import budget_note

        console.print(
            "The total 1-sigma covers the stage's stated uncertainty ([stage.geometry], docs/stage-geometry.md), not only the"
            " noise; " + budget_note(result.budget),
            markup=False,
        )


# -- manual control ------------------------------------------------------------------


def _with_stage(config: Path | None, action: Callable[[Rig], T], dry_run: bool = False) -> T:
    """Run ``action`` on the opened rig; Ctrl-C or SIGTERM stops the stage (a feed hold) and
    exits 130 saying whether the stop worked."""
    from rig.hardware import open_rig
    from rig.session import Interrupted, signals_raise_interrupted

    rig_config = _config(config)
    try:
        with open_rig(rig_config, dry_run=dry_run) as rig:
            try:
                with signals_raise_interrupted():
                    return action(rig)
            except Interrupted as signal_name:
                try:
                    rig.stage.stop()
                    said = "the stage was stopped"
                except Exception as error:  # what the user needs is whether it still moves
                    said = f"stopping it failed ({error}): the stage may still be moving"
                fail(f"interrupted by {signal_name}; {said}", code=130)
    except user_errors() as error:
        fail(explain(error))


@stage_app.command("home")
def stage_home(config: Path | None = CONFIG_OPTION, dry_run: bool = STAGE_DRY_RUN) -> None:
    """Home the stage."""
    import numpy as np

    def home(rig: Rig) -> np.ndarray:
        rig.stage.home()
        return rig.stage.position()

    position = _with_stage(config, home, dry_run=dry_run)
    console.print(f"homed at {np.round(position, 4).tolist()} mm")


# Every GRBL target is negative: "-100" must read as a number, not as an unknown option.
@stage_app.command("move", context_settings={"ignore_unknown_options": True})
def stage_move(
    position: list[float] = typer.Argument(..., help="Target, one value per axis (mm), e.g. rig stage move -100 -100 -50."),
    relative: bool = typer.Option(False, "--relative", help="Move by POSITION instead of to it."),
    config: Path | None = CONFIG_OPTION,
    dry_run: bool = STAGE_DRY_RUN,
) -> None:
    """Move to an absolute position (or by a relative one)."""
    import numpy as np

    def move(rig: Rig) -> np.ndarray:
        if not rig.stage.status().homed:
            fail("the stage is not homed; run 'rig stage home' first")
        return rig.stage.move_by(position) if relative else rig.stage.move_to(position)

    console.print(f"at {np.round(_with_stage(config, move, dry_run=dry_run), 4).tolist()} mm")


@stage_app.command("check-geometry")
def stage_check_geometry(
    board: str = typer.Option(..., "--board", help="The checkerboard's inner corners, COLUMNSxROWS (e.g. 9x6)."),
    square_mm: float = typer.Option(..., "--square-mm", min=0.001, help="The side of one square, mm."),
    intrinsics: Path = typer.Option(
        ..., "--intrinsics", help="The camera's intrinsics from a checkerboard calibration (OpenCV or ROS YAML, calibration JSON)."
    ),
    travel_mm: float = typer.Option(50.0, "--travel-mm", min=1.0, help="How far from the centre each axis and diagonal goes."),
    centre: str | None = typer.Option(
        None, "--centre", help="Where to measure around, X,Y,Z in mm (e.g. --centre=-150,-150,-150); default: here."
    ),
    home: bool = typer.Option(False, "--home", help="Home the stage first."),
    out: Path | None = typer.Option(None, "--out", help="Also write the [stage.geometry] section to this file."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Run on the simulators (the config's [fake] world must hold the board)."),
    config: Path | None = CONFIG_OPTION,
) -> None:
    """Measure the stage's squareness and scale with the camera and a checkerboard: the
    [stage.geometry] section to paste into rig.toml (docs/stage-geometry.md)."""
    import numpy as np
    from rich.table import Table

    from calib.geometry.board import Checkerboard
    from rig.export import load_camera_model
    from rig.geometry_check import check_positions, measure_geometry
    from rig.storage import write_text_atomic

    try:
        columns, rows = (int(n) for n in board.lower().split("x"))
    except ValueError:
        fail(f"--board {board!r} is not COLUMNSxROWS (inner corners, e.g. 9x6)")
    if columns < 3 or rows < 3:
        fail(f"--board {board}: at least 3x3 inner corners are needed")
    _check_output_folder(out)
    try:
        centre_mm = [float(v) for v in centre.split(",")] if centre else None
    except ValueError:
        fail(f"--centre {centre!r} is not X,Y,Z in mm (e.g. --centre=-150,-150,-150)")
    rig_config = _config(config)
    try:
        camera, read = load_camera_model(intrinsics)
    except user_errors() as error:
        fail(explain(error))

    def check(rig: Rig) -> GeometryCheck:
        if home:
            rig.stage.home()
        if not rig.stage.status().homed:
            fail("the stage is not homed; run 'rig stage home' first (or give --home)")
        start = centre_mm if centre_mm is not None else rig.stage.position().tolist()
        positions = check_positions(start, travel_mm, rig_config.stage.axes)
        with _stages() as progress:
            return measure_geometry(rig, Checkerboard((columns, rows), square_mm), camera, positions, progress)

    result = _with_stage(config, check, dry_run=dry_run)
    table = Table(title=f"Stage geometry from {result.fit.positions} positions (intrinsics: {read})")
    for column in ("", "measured", "1-sigma (fit)", "1-sigma (intrinsics)", "1-sigma"):
        table.add_column(column, justify="right")
    names = ("squareness XY (deg)", "squareness XZ (deg)", "squareness YZ (deg)", "scale X (%)", "scale Y (%)", "scale Z (%)")
    for index, name in enumerate(names):
        unit = np.degrees(1.0) if index < 3 else 100.0
        intrinsic = f"{unit * result.intrinsics_sigma[index]:.4f}" if result.intrinsics_known else "unknown"
        table.add_row(
            name,
            f"{unit * result.fit.numbers[index]:+.4f}",
            f"{unit * result.fit.sigma[index]:.4f}",
            intrinsic,
            f"{unit * result.total_sigma[index]:.4f}",
        )
    console.print(table)
    console.print(f"fit residual {result.fit.residual_rms_mm:.4f} mm RMS (board pose noise and the stage's repeatability)")
    if not result.intrinsics_known:
        console.print("the intrinsics carry no covariance: their own uncertainty is not in the 1-sigma", markup=False)
    section = result.config_section(rig_config.stage.geometry)
    console.print(section, markup=False, highlight=False)
    if out is not None:
        try:
            write_text_atomic(out, section)
        except OSError as error:
            fail(explain(error))
        console.print(f"written to {out}", markup=False)


@stage_app.command("position")
def stage_position(config: Path | None = CONFIG_OPTION, dry_run: bool = STAGE_DRY_RUN) -> None:
    """Print the stage's read-back position and state."""
    import numpy as np

    status = _with_stage(config, lambda rig: rig.stage.status(), dry_run=dry_run)
    console.print(
        f"{np.round(status.position_mm, 4).tolist()} mm, {status.state}, {'homed' if status.homed else 'not homed'}"
        + (f", alarm: {status.alarm}" if status.alarm else ""),
        markup=False,
    )


@stage_app.command("stop")
def stage_stop(config: Path | None = CONFIG_OPTION, dry_run: bool = STAGE_DRY_RUN) -> None:
    """Stop any motion (controlled deceleration), saying what was found."""
    import numpy as np

    def stop(rig: Rig) -> str:
        found = getattr(rig.stage, "found_moving", None)  # GRBL holds a moving controller as it connects
        rig.stage.stop()
        status = rig.stage.status()
        return f"{found + '; ' if found else ''}stopped: {status.state} at {np.round(status.position_mm, 3).tolist()} mm"

    console.print(_with_stage(config, stop, dry_run=dry_run), markup=False, soft_wrap=True)


@stage_app.command("unlock")
def stage_unlock(config: Path | None = CONFIG_OPTION, dry_run: bool = STAGE_DRY_RUN) -> None:
    """Clear an alarm or fault, after you have checked the machine (never done automatically)."""
    _with_stage(config, lambda rig: rig.stage.clear_alarm(), dry_run=dry_run)
    console.print("alarm cleared; home the stage before trusting its position")


@sim_app.command("start")
def sim_start(config: Path | None = CONFIG_OPTION) -> None:
    """Start the configured stage's simulator and the fake camera in the background: a
    machine that stays on, which every --dry-run command (and the built-in fake rig) uses."""
    from rig.sim import SimError, start

    _config(config)  # one clear line for a bad config before anything starts
    failures: tuple[type[Exception], ...] = (SimError, *user_errors())
    try:
        record = start(config)
    except failures as error:
        fail(explain(error))
    console.print(
        f"simulator running: {record['driver']} on {record['port']} (process {record['pid']}); stop it with 'rig sim stop'", markup=False
    )


@sim_app.command("stop")
def sim_stop() -> None:
    """Stop the simulator 'rig sim start' started."""
    from rig.sim import SimError, stop

    try:
        record = stop()
    except SimError as error:
        fail(explain(error))
    console.print(
        "no simulator was running" if record is None else f"simulator stopped ({record['driver']} on {record['port']})", markup=False
    )


@sim_app.command("status")
def sim_status() -> None:
    """Say whether a simulator runs, and where."""
    from rig.served import running

    record = running()
    console.print(
        "no simulator running" if record is None else f"{record['driver']} on {record['port']} (process {record['pid']})", markup=False
    )


@camera_app.command("live")
def camera_live(
    port: int = typer.Option(8765, "--port", min=0, max=65535, help="Port on 127.0.0.1 to serve the page on (0: any free one)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Show the fake camera in the simulated world instead."),
    config: Path | None = CONFIG_OPTION,
) -> None:
    """A focusing aid: a local page with the live frame, a sharpness figure and the exposure
    histogram, a few updates a second; Ctrl-C stops it."""
    import threading

    from rig.hardware import open_camera
    from rig.live import LiveView
    from rig.session import Interrupted, signals_raise_interrupted

    rig_config = _config(config)
    try:
        with open_camera(rig_config, dry_run=dry_run) as camera:
            try:
                view = LiveView(camera, port).start()
            except OSError as error:
                fail(f"cannot serve on 127.0.0.1:{port} ({error.strerror}); choose another --port")
            console.print(f"live view on {view.url} (Ctrl-C to stop)", markup=False)
            try:
                with signals_raise_interrupted():
                    threading.Event().wait()
            except Interrupted:
                pass
            finally:
                view.close()
    except user_errors() as error:
        fail(explain(error))
    console.print("live view stopped")


@camera_app.command("list")
def camera_list() -> None:
    """The GenICam cameras (GigE Vision, USB3 Vision) this machine sees, with the serial that
    names one in [camera], and the video devices OpenCV can open."""
    import glob

    from rich import box
    from rich.table import Table

    from drivers.camera import CameraError
    from drivers.genicam import list_cameras

    try:
        found: list | None = list_cameras()
    except CameraError as error:  # Aravis not installed: the video devices can still be listed
        console.print(f"GenICam cameras cannot be listed: {error}", markup=False, soft_wrap=True)
        found = None
    if found:
        table = Table("vendor", "model", "serial", "address", "protocol", box=box.SIMPLE)
        for camera in found:
            table.add_row(camera.vendor, camera.model, camera.serial, camera.address, camera.protocol)
        console.print(table)
    elif found is not None:
        console.print(
            "no GenICam camera seen: check its power and cable, and that a GigE camera is on this machine's subnet (docs/hardware.md)"
        )
    videos = sorted(glob.glob("/dev/video*"))
    console.print(f'video devices (driver = "opencv"): {", ".join(videos) if videos else "none"}', markup=False)


@camera_app.command("snap")
def camera_snap(
    out: Path = typer.Option(..., "--out", help="PNG file to write."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Grab from the fake camera in the simulated world instead."),
    config: Path | None = CONFIG_OPTION,
) -> None:
    """Grab one frame and save it losslessly."""
    from rig.hardware import open_camera
    from rig.storage import write_png_atomic

    _check_output_folder(out)
    rig_config = _config(config)
    try:
        with open_camera(rig_config, dry_run=dry_run) as camera:
            frame = camera.grab()
        write_png_atomic(out, frame.image)
    except user_errors() as error:
        fail(explain(error))
    console.print(f"{frame.image.shape[1]}x{frame.image.shape[0]} {frame.bit_depth}-bit frame: {out}")


@session_app.command("repair")
def session_repair(
    session: Path = typer.Argument(..., help="A session whose last write was cut short."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Only say what would be dropped."),
) -> None:
    """Drop a torn final record of frames.jsonl and the image of the frame that was being
    stored when the rig stopped (and temporary files), saying what is dropped."""
    from rig.records import SessionDirectory
    from rig.repair import repair, repair_plan

    directory = SessionDirectory(session)
    try:
        directory.read()
        actions = repair_plan(directory) if dry_run else repair(directory)
    except user_errors() as error:
        fail(explain(error))
    if not actions:
        console.print(f"{session}: nothing to repair", markup=False, soft_wrap=True)
        return
    for action in actions:
        console.print(("would " if dry_run else "") + action, markup=False, soft_wrap=True)
    if not dry_run:
        console.print(f"{session}: repaired; {directory.frame_count()} frames kept", markup=False, soft_wrap=True)


@app.command("report")
def report_command(session: Path = typer.Argument(..., help="A calibrated session.")) -> None:
    """Rebuild the HTML report of a calibrated session (report.html, figures in report/)."""
    from rig.report import build_report

    try:
        page = build_report(session)
    except user_errors() as error:
        fail(explain(error))
    console.print(f"report: {page}", markup=False)


@app.command("compare")
def compare_command(
    first: Path = typer.Argument(..., help="A calibrated session, a calibration JSON, or an OpenCV or ROS YAML."),
    second: Path = typer.Argument(..., help="The calibration to compare it with (same kinds)."),
    out: Path | None = typer.Option(None, "--out", help="Also draw the projection-difference map as PNG."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Two calibrations of one camera side by side: how far apart they project each ray,
    against what their uncertainties allow (a check for drift after a bump or a refocus)."""
    from calib.compare import compare
    from rig.export import load_camera_model

    _check_output_folder(out)
    try:
        (model_a, read_a), (model_b, read_b) = load_camera_model(first), load_camera_model(second)
        comparison = compare(model_a, model_b)
        if out is not None:
            from rig.report.figures import projection_difference
            from rig.storage import write_bytes_atomic

            write_bytes_atomic(out, projection_difference(comparison, f"{first.name} against {second.name}"))
    except user_errors() as error:
        fail(explain(error))
    summary = {
        "a": read_a,
        "b": read_b,
        "median_difference_px": comparison.median_px,
        "max_difference_px": comparison.max_px,
        "max_sigmas": comparison.max_sigmas,
        "consistent": comparison.consistent,
        "verdict": comparison.verdict(),
    }
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
        return
    console.print(f"A: {read_a}\nB: {read_b}", markup=False)
    console.print(comparison.verdict(), markup=False)
    if out is not None:
        console.print(f"map: {out}", markup=False)


@config_app.command("check")
def config_check(path: Path = typer.Argument(..., help="rig.toml to check.")) -> None:
    """Print every problem of a config file with its field path and a hint."""
    from rig.config import ConfigError, load_config

    try:
        load_config(path)
    except ConfigError as error:
        for where, what in error.problems:
            errors.print(f"{error.path}: {where}: {what}", markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(code=1) from None
    console.print(f"{path}: ok")


@wand_app.command("acquire")
def wand_acquire(
    out: Path = typer.Option(..., "--out", help="Session directory."),
    frames: int = typer.Option(300, min=20, help="Frame pairs to record."),
    seed: int = typer.Option(0, min=0, help="Seed of the simulated wand motion and noise."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Record the simulated stereo rig instead of the configured cameras."),
    resume: bool = typer.Option(
        False, "--resume", help="Continue an interrupted or failed wand session in --out (its own frames, seed, dry run)."
    ),
    config: Path | None = CONFIG_OPTION,
) -> None:
    """Record frame pairs of a waved wand: the [wand] cameras of the config, or the
    simulated stereo rig with --dry-run."""
    from rig.wand import acquire_wand

    rig_config = _config(config)
    if not dry_run and not resume and rig_config.wand is None:
        fail("no camera pair configured: add a [wand] section with left and right cameras (docs/config.md), or use --dry-run")
    try:
        with _progress() as progress:
            task = progress.add_task("frame pairs", total=frames, group="")

            def report(done: int, total: int) -> None:
                progress.update(task, completed=done, total=total)

            session, status = acquire_wand(out, rig_config, frames, dry_run=dry_run, seed=seed, on_frame=report, resume=resume)
    except user_errors() as error:
        fail(explain(error))
    kept = session.frame_count()
    if status == "interrupted":
        fail(f"interrupted; {kept} frame pairs kept in {out}; continue with 'rig wand acquire --resume --out {out}'", code=130)
    if status == "failed":
        fail(f"wand acquisition failed: {session.read().reason}; {kept} frame pairs are kept in {out}")
    console.print(f"wand session complete: {kept} frame pairs in {out}")
    _print_pair_skew(session)


@wand_app.command("calibrate")
def wand_calibrate(
    session: Path = typer.Argument(..., help="A wand session."),
    method: str = typer.Option("ba", help="es (paper 002's evolution strategy) or ba (bundle adjustment)."),
    out: Path | None = typer.Option(None, "--out", help="Also write the pair to this file, as --export says."),
    export_format: str = typer.Option(
        "opencv", "--export", help="Format of --out: opencv (K1 D1 K2 D2 R T), ros (<out>_left/_right camera_info), kalibr, json."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Calibrate both cameras, their relative pose and the scale from a wand session."""
    import numpy as np

    from calib import WandMethod
    from rig.export import ExportError, check_pair_format, export_pair
    from rig.records import SessionDirectory
    from rig.wand import calibrate_wand_session

    chosen = _method(WandMethod, method)
    _check_output_folder(out)
    if out is None and export_format != "opencv":
        fail("--export says how to write --out; give --out FILE too")
    try:
        check_pair_format(export_format)
    except ExportError as error:
        fail(explain(error))
    try:
        with _stages() as progress:
            result = calibrate_wand_session(session, chosen, progress)
        written = export_pair(result, export_format, out) if out is not None else []
    except user_errors() as error:
        fail(explain(error))
    for file in written:
        errors.print(f"wrote {file}", markup=False, highlight=False)
    if as_json:
        typer.echo(result.model_dump_json(indent=2))
        return
    for side, K_rows in (("left", result.K_left), ("right", result.K_right)):
        K = np.asarray(K_rows)
        values = {"fu": K[0, 0], "fv": K[1, 1], "u0": K[0, 2], "v0": K[1, 2]}
        cells = [
            f"{name} {value:.3f}" + (f" +- {result.std[f'{side}.{name}']:.3f}" if result.std else "") for name, value in values.items()
        ]
        console.print(f"{side}: " + "  ".join(cells))
    console.print(
        f"T {np.round(result.T_mm, 3).tolist()} mm; wand score {result.wand_score:.4f}; {result.frames_used} of {result.frames} frames used"
    )
    _print_pair_skew(SessionDirectory(session))
