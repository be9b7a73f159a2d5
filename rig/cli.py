"""The `rig` command line: it parses arguments, calls the application layer (``rig.app``) and
prints what comes back. Nothing heavy is imported at module level (numpy, scipy, pydantic, the
drivers): each command imports what it needs, so that `rig --help` and a mistyped command answer
at once.

A user's mistake becomes one line on stderr and a non-zero exit in one place, ``_Commands.invoke``
(``rig.app.errors`` decides what a user's mistake is); any other error is a bug and keeps its
traceback."""

from __future__ import annotations

import contextlib
import enum
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import typer
from rich.console import Console
from typer.core import TyperGroup

if TYPE_CHECKING:
    from calib.progress import ProgressCallback
    from rig.app.acquisition import FrameProgress
    from rig.config import RigConfig
    from rig.hardware import StageRig
    from rig.records import SelfcalResult

console = Console()
errors = Console(stderr=True)


def say_error(message: str) -> None:
    errors.print(f"error: {message}", markup=False, highlight=False, soft_wrap=True)


class _Commands(TyperGroup):
    """The top-level group: every command runs inside its ``invoke``, so this is where a user's
    mistake, from any command, becomes one line and an exit code."""

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except Exception as error:  # typer's own Exit, Abort and usage errors are none of these
            from rig.app.errors import exit_code, explain, is_user_error

            if not is_user_error(error):
                raise
            say_error(explain(error))
            raise typer.Exit(code=exit_code(error)) from None


def _group(help: str) -> typer.Typer:
    return typer.Typer(help=help, no_args_is_help=True, rich_markup_mode=None)


app = typer.Typer(
    cls=_Commands,
    help="activecal: drive a camera-calibration rig and calibrate from it.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode=None,
)
plan_app = _group("Make motion plans.")
stage_app = _group("Manual stage control.")
camera_app = _group("Manual camera control.")
config_app = _group("Check configuration files.")
session_app = _group("Session housekeeping.")
sim_app = _group("A simulated machine that stays on between commands.")
wand_app = _group("Two-camera calibration from a moving three-marker wand.")
for group, name in (
    (plan_app, "plan"),
    (stage_app, "stage"),
    (camera_app, "camera"),
    (sim_app, "sim"),
    (config_app, "config"),
    (wand_app, "wand"),
    (session_app, "session"),
):
    app.add_typer(group, name=name)

CONFIG_OPTION = typer.Option(None, "--config", help="rig.toml; the built-in fake rig when omitted.")
STAGE_DRY_RUN = typer.Option(
    False, "--dry-run", help="Use the configured stage's simulator: the one 'rig sim start' serves, else one for this command only."
)


def fail(message: str, code: int = 1) -> NoReturn:
    """Stop the command with one line and exit ``code`` (printed by ``_Commands.invoke``)."""
    from rig.app.errors import Failure

    raise Failure(message, exit_code=code)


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


def _method(kind: Any, value: str) -> Any:
    from calib.methods import parse_method

    try:
        return parse_method(kind, value)
    except ValueError as error:
        fail(f"--{error}")


def _print(text: str) -> None:
    console.print(text, markup=False, soft_wrap=True)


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


@contextlib.contextmanager
def _stages(renamed: dict[str, str] | None = None) -> Iterator[ProgressCallback]:
    """A bar on stderr that follows a long computation's stages (calib's progress callback),
    each stage shown under its ``renamed`` words when given."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with _bar(columns) as update:

        def report(stage: str, done: int, total: int) -> None:
            update(description=(renamed or {}).get(stage, stage), completed=done, total=total)

        yield report


@contextlib.contextmanager
def _frames(what: str) -> Iterator[FrameProgress]:
    """A bar on stderr counting frames (so stdout stays data, for --json)."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn

    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[group]}"))
    with _bar((*columns, TimeRemainingColumn())) as update:

        def report(done: int, total: int, label: str) -> None:
            update(description=what, completed=done, total=total, group=label)

        yield report


@contextlib.contextmanager
def _bar(columns: tuple[Any, ...]) -> Iterator[Callable[..., None]]:
    """A rich bar on a terminal's stderr, drawn from its first report on (a command refused
    before any work shows none). Where stderr is not a terminal (a log file, a pipe) no bar is
    drawn: each stage gets one line once it is done, so a log holds what finished and the
    error, not a bar's first frame."""
    from rich.progress import Progress, TaskID

    shown: list[tuple[Progress, TaskID]] = []
    finished: set[str] = set()

    def update(**fields: Any) -> None:
        if not errors.is_terminal:
            description, done, total = str(fields.get("description", "")), fields.get("completed"), fields.get("total")
            if total and done == total and description not in finished:
                finished.add(description)
                errors.print(f"{description} {done}/{total}", markup=False, highlight=False)
            return
        if not shown:
            bar = Progress(*columns, console=errors, transient=False)
            bar.start()
            shown.append((bar, bar.add_task(fields.get("description", ""), total=None, group="")))
        bar, task = shown[0]
        bar.update(task, **fields)

    try:
        yield update
    finally:
        if shown:
            shown[0][0].stop()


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
    plan = plan_selfcal(rig_config.stage.axes, rig_config.plan, groups=groups, seed=seed)
    plan.save(out)
    console.print(f"plan with {len(plan.groups)} groups ({len(plan.steps())} frames), observability {plan.observability:.3f}: {out}")


# -- acquisition ---------------------------------------------------------------------


@app.command()
def acquire(
    plan: Path | None = typer.Argument(None, help="The plan (JSON); with --resume the session's own plan is used."),
    out: Path = typer.Option(..., "--out", help="Session directory."),
    config: Path | None = CONFIG_OPTION,
    dry_run: bool = typer.Option(False, "--dry-run", help="Replace the configured hardware by its simulators."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted session from its last frame."),
) -> None:
    """Run a plan: move, settle, grab and store every frame of it."""
    from rig.app.acquisition import acquire_plan_file, session_outcome
    from rig.session import resume_command

    rig_config = _config(config)
    with _frames("frames") as progress:
        status = acquire_plan_file(rig_config, plan, out, dry_run, resume, progress)
    console.print(session_outcome(status, out, resume_command("rig acquire", out, rig_config)))


@app.command("run")
def run_command(
    script: Path | None = typer.Argument(
        None, help="A session script (TOML; see docs/user-guide.md); with --resume the session's own script is used."
    ),
    out: Path = typer.Option(..., "--out", help="Session directory."),
    config: Path | None = CONFIG_OPTION,
    dry_run: bool = typer.Option(False, "--dry-run", help="Replace the configured hardware by its simulators."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted scripted session after its last frame."),
) -> None:
    """Run a scripted session: your own moves, waits and grabs."""
    from rig.app.acquisition import run_script_file, session_outcome
    from rig.session import resume_command

    rig_config = _config(config)
    with _stages() as progress:
        status = run_script_file(script, out, rig_config, dry_run, resume, progress)
    console.print(session_outcome(status, out, resume_command("rig run", out, rig_config)))


# -- calibration ---------------------------------------------------------------------


EXPORT_FORMATS = "opencv, ros (camera_info), kalibr (camchain), colmap (cameras.txt), mrcal, json"


@app.command()
def calibrate(
    session: Path = typer.Argument(..., help="A complete session directory."),
    method: str = typer.Option("refined", help="linear (paper 000) or refined (bundle adjustment)."),
    out: Path | None = typer.Option(None, "--out", help="Also write the camera to this file, as --export says."),
    export_format: str = typer.Option("opencv", "--export", help=f"Format of --out: {EXPORT_FORMATS}."),
    keep_skew: bool = typer.Option(
        False, "--keep-skew", help="opencv only: keep K[0,1] (OpenCV's own functions ignore it; the default is the zero-skew refit)."
    ),
    split: bool = typer.Option(False, "--split", help="Also calibrate two disjoint halves of the groups and compare them."),
    config: Path | None = typer.Option(
        None, "--config", help="rig.toml whose [stage.geometry] and [calibration] to use (default: the session's own)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Calibrate the camera from a session's frames; writes calibration.json into it
    (calibration_linear.json for --method linear). The stage's [stage.geometry] gives the
    true displacements and the systematic part of the 1-sigma."""
    from calib import SelfcalMethod
    from rig.app import calibrate as application

    chosen = _method(SelfcalMethod, method)
    _check_output_folder(out)
    decoded = application.start_decoding(session)  # before the checks that import the records
    request = application.export_request(chosen, out, export_format, keep_skew)
    # The linear estimate is reported, but the frames are screened by the refinement all the same.
    screening = {"refining": "refining, to screen the frames (the linear estimate is reported)"}
    with _stages(screening if chosen is SelfcalMethod.LINEAR else None) as progress:
        result, sequence = application.calibrate(session, chosen, split, config, progress, decoded)
    if not as_json:  # the numbers first; the zero-skew refit and the files they do not need follow
        _print_calibration(session, chosen.value, result)
    with _stages() as progress:
        result, note = application.complete(session, result, sequence, request, progress)
    if note is not None:
        errors.print(f"{out}: {note}", markup=False, highlight=False, soft_wrap=True)
    if as_json:
        typer.echo(result.model_dump_json(indent=2))
    if chosen is SelfcalMethod.REFINED:
        # The report comes after the numbers are printed: matplotlib and its figures are over a
        # quarter of the command's time, and what a user waits for is the calibration.
        with _stages() as progress:
            page = application.write_report(session, sequence, progress)
        if not as_json:
            console.print(f"report: {page}", markup=False)


@app.command("export")
def export_command(
    session: Path = typer.Argument(..., help="A calibrated session (rig calibrate or rig wand calibrate has run on it)."),
    export_format: str = typer.Option(..., "--format", help=f"{EXPORT_FORMATS}; a wand pair: opencv, ros, kalibr, json."),
    out: Path = typer.Option(..., "--out", help="The file to write (ros for a pair: <out>_left and <out>_right)."),
    keep_skew: bool = typer.Option(False, "--keep-skew", help="opencv only: keep K[0,1] instead of the zero-skew refit."),
) -> None:
    """Write a session's existing calibration for another tool, without recalibrating."""
    from rig.app.calibrate import export_existing

    _check_output_folder(out)
    note, written = export_existing(session, export_format, out, keep_skew)
    errors.print(f"{out}: {note}", markup=False, highlight=False, soft_wrap=True)
    for file in written:
        _print(f"wrote {file}")


def _print_calibration(session: Path, method: str, result: SelfcalResult) -> None:
    from rig.calibration import budget_note
    from rig.printing import budget_table, intrinsics_table, split_table

    console.print(intrinsics_table(f"Calibration of {session} ({method})", result))
    for message in result.messages:
        console.print(message, markup=False)
    if result.rms_reprojection_px is not None:
        console.print(
            f"RMS reprojection {result.rms_reprojection_px:.3f} px; {result.frames_used} frames used, {result.frames_rejected} rejected"
        )
    if result.budget is not None:
        console.print(budget_table(result.budget))
        console.print(budget_note(result.budget), markup=False)
    if result.split is not None:
        console.print(split_table(result.split))
        console.print(result.split.verdict, markup=False)


# -- the demo ------------------------------------------------------------------------


class DemoCamera(str, enum.Enum):
    fake = "fake"
    genicam = "genicam"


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
    from rig.app.demo import acquire_demo, calibrate_demo, demo_config, demo_plan
    from rig.calibration import budget_note, write_report
    from rig.printing import intrinsics_table

    config = demo_config(seed, camera_driver.value)
    plan = demo_plan(config, groups, seed)
    with _frames("frames") as frames:
        out = acquire_demo(config, plan, out, frames)
    with _stages() as progress:
        result, sequence, truth, K = calibrate_demo(config, out, progress)
    if not as_json:  # the numbers first, as rig calibrate prints them; the report follows
        console.print(intrinsics_table(f"Self-calibration on the fake rig ({groups} groups, seed {seed})", result, truth))
        console.print(
            f"RMS reprojection {result.rms_reprojection_px or 0.0:.3f} px; {result.frames_used} frames used; session kept in {out}"
        )
        if result.budget is not None:
            _print(
                "The total 1-sigma covers the stage's stated uncertainty ([stage.geometry], docs/stage-geometry.md), not only the"
                " noise; " + budget_note(result.budget)
            )
    with _stages() as progress:
        page = write_report(out, sequence, progress)
    if as_json:
        report = {**result.model_dump(mode="json"), "truth": {"K": K, **truth}, "session": str(out), "report": str(page)}
        typer.echo(json.dumps(report, indent=2))
        return
    console.print(f"report: {page}", markup=False)


# -- manual control ------------------------------------------------------------------


def _with_stage(config: Path | None, action: Any, dry_run: bool = False) -> Any:
    from rig.app.stage import with_stage

    return with_stage(_config(config), action, dry_run)


def _position(position: Any) -> list[float]:
    import numpy as np

    return np.round(position, 4).tolist()


@stage_app.command("home")
def stage_home(config: Path | None = CONFIG_OPTION, dry_run: bool = STAGE_DRY_RUN) -> None:
    """Home the stage."""
    from rig.app.stage import home

    console.print(f"homed at {_position(_with_stage(config, home, dry_run=dry_run))} mm")


# Every GRBL target is negative: "-100" must read as a number, not as an unknown option.
@stage_app.command("move", context_settings={"ignore_unknown_options": True})
def stage_move(
    position: list[float] = typer.Argument(..., help="Target, one value per axis (mm), e.g. rig stage move -100 -100 -50."),
    relative: bool = typer.Option(False, "--relative", help="Move by POSITION instead of to it."),
    config: Path | None = CONFIG_OPTION,
    dry_run: bool = STAGE_DRY_RUN,
) -> None:
    """Move to an absolute position (or by a relative one)."""
    from rig.app.stage import move

    def move_it(rig: StageRig) -> Any:
        return move(rig, position, relative)

    console.print(f"at {_position(_with_stage(config, move_it, dry_run=dry_run))} mm")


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
    from rig.app.stage import check_geometry, geometry_request
    from rig.printing import geometry_table
    from rig.storage import write_text_atomic

    request = geometry_request(board, square_mm, intrinsics, travel_mm, centre, home)
    _check_output_folder(out)
    rig_config = _config(config)
    with _stages() as progress:
        result, read = check_geometry(rig_config, request, dry_run, progress)
    console.print(geometry_table(result, read))
    console.print(f"fit residual {result.fit.residual_rms_mm:.4f} mm RMS (board pose noise and the stage's repeatability)")
    if not result.intrinsics_known:
        _print("the intrinsics carry no covariance: their own uncertainty is not in the 1-sigma")
    section = result.config_section(rig_config.stage.geometry)
    console.print(section, markup=False, highlight=False)
    if out is not None:
        write_text_atomic(out, section)
        _print(f"written to {out}")


@stage_app.command("position")
def stage_position(config: Path | None = CONFIG_OPTION, dry_run: bool = STAGE_DRY_RUN) -> None:
    """Print the stage's read-back position and state."""
    status = _with_stage(config, lambda rig: rig.stage.status(), dry_run=dry_run)
    homed = "homed" if status.homed else "not homed"
    _print(f"{_position(status.position_mm)} mm, {status.state}, {homed}" + (f", alarm: {status.alarm}" if status.alarm else ""))


@stage_app.command("stop")
def stage_stop(config: Path | None = CONFIG_OPTION, dry_run: bool = STAGE_DRY_RUN) -> None:
    """Stop any motion (controlled deceleration), saying what was found."""
    from rig.app.stage import stop

    _print(_with_stage(config, stop, dry_run=dry_run))


@stage_app.command("unlock")
def stage_unlock(config: Path | None = CONFIG_OPTION, dry_run: bool = STAGE_DRY_RUN) -> None:
    """Clear an alarm or fault, after you have checked the machine (never done automatically)."""
    from rig.app.stage import unlock

    _print(_with_stage(config, unlock, dry_run=dry_run))


@sim_app.command("start")
def sim_start(config: Path | None = CONFIG_OPTION) -> None:
    """Start the configured stage's simulator and the fake camera in the background: a
    machine that stays on, which every --dry-run command (and the built-in fake rig) uses."""
    from rig.sim import start

    _config(config)  # one clear line for a bad config before anything starts
    record = start(config)
    _print(f"simulator running: {record['driver']} on {record['port']} (process {record['pid']}); stop it with 'rig sim stop'")


@sim_app.command("stop")
def sim_stop() -> None:
    """Stop the simulator 'rig sim start' started."""
    from rig.sim import stop

    record = stop()
    _print("no simulator was running" if record is None else f"simulator stopped ({record['driver']} on {record['port']})")


@sim_app.command("status")
def sim_status() -> None:
    """Say whether a simulator runs, and where."""
    from rig.served import running

    record = running()
    _print("no simulator running" if record is None else f"{record['driver']} on {record['port']} (process {record['pid']})")


@camera_app.command("live")
def camera_live(
    port: int = typer.Option(8765, "--port", min=0, max=65535, help="Port on 127.0.0.1 to serve the page on (0: any free one)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Show the fake camera in the simulated world instead."),
    config: Path | None = CONFIG_OPTION,
) -> None:
    """A focusing aid: a local page with the live frame, a sharpness figure and the exposure
    histogram, a few updates a second; Ctrl-C stops it."""
    from rig.app.camera import live

    live(_config(config), port, dry_run, lambda url: _print(f"live view on {url} (Ctrl-C to stop)"))
    console.print("live view stopped")


@camera_app.command("list")
def camera_list(
    features: bool = typer.Option(False, "--features", help="Also print each GenICam camera's feature tree (names, values, kinds)."),
) -> None:
    """The cameras this machine sees, as each camera kind finds them (GenICam cameras on GigE
    Vision and USB3 Vision, video devices OpenCV can open), with the keys that name one in [camera]."""
    from rig.app.camera import discover_cameras, feature_lines
    from rig.printing import discovery_table

    for found in discover_cameras():
        if found.devices:
            console.print(discovery_table(found))
        if found.note:
            _print(f'driver = "{found.kind}": {found.note}')
        if features:
            for heading, lines in feature_lines(found):
                _print(heading)
                for line in lines:
                    _print(line)


@camera_app.command("snap")
def camera_snap(
    out: Path = typer.Option(..., "--out", help="PNG file to write."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Grab from the fake camera in the simulated world instead."),
    config: Path | None = CONFIG_OPTION,
) -> None:
    """Grab one frame and save it losslessly."""
    from rig.app.camera import snap

    _check_output_folder(out)
    frame = snap(_config(config), out, dry_run)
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
    directory.read()
    actions = repair_plan(directory) if dry_run else repair(directory)
    if not actions:
        _print(f"{session}: nothing to repair")
        return
    for action in actions:
        _print(("would " if dry_run else "") + action)
    if not dry_run:
        _print(f"{session}: repaired; {directory.frame_count()} frames kept")


@app.command("report")
def report_command(session: Path = typer.Argument(..., help="A calibrated session.")) -> None:
    """Rebuild the HTML report of a calibrated session (report.html, figures in report/)."""
    from rig.report import build_report

    console.print(f"report: {build_report(session)}", markup=False)


@app.command("validate")
def validate_command(
    session: Path = typer.Argument(..., help="A complete session whose frames see planes (walls, a box)."),
    calibration: Path | None = typer.Option(
        None,
        "--calibration",
        help="The calibration to rebuild with: a calibrated session or its calibration.json (default: SESSION's own).",
    ),
    known: list[str] = typer.Option([], "--known", help="What you know of the scene, repeatable: angle=DEG, angleIJ=DEG, distanceN=MM."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Rebuild the session's scene in 3-D from the stage's moves and a calibration, find its
    planes, and measure the angles between them and their distances, with their 1-sigma,
    against a simulated world's truth or --known values (paper 000, section 5.3.2). Writes
    validation.json into the session; exits 1 when a check is more than 3 sigma off."""
    from rig.app.validate import parse_known, validate_session
    from rig.printing import validation_tables

    wanted = parse_known(known)
    with _stages() as progress:
        record = validate_session(session, calibration, wanted, progress)
    if as_json:
        typer.echo(record.model_dump_json(indent=2))
    else:
        for table in validation_tables(record):
            console.print(table)
        for message in record.messages:
            _print(message)
        if record.checks:
            failed = [c.name for c in record.checks if not c.consistent]
            _print(f"not consistent: {', '.join(failed)} (more than 3 sigma off)" if failed else "every check within 3 sigma")
    if not record.consistent:
        raise typer.Exit(code=1)


@app.command("compare")
def compare_command(
    first: Path = typer.Argument(..., help="A calibrated session, a calibration JSON, or an export of one (any format)."),
    second: Path = typer.Argument(..., help="The calibration to compare it with (same kinds)."),
    out: Path | None = typer.Option(None, "--out", help="Also draw the projection-difference map as PNG."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Two calibrations of one camera side by side: how far apart they project each ray,
    against what their uncertainties allow (a check for drift after a bump or a refocus)."""
    from rig.app.compare import compare_files

    _check_output_folder(out)
    _, summary = compare_files(first, second, out)
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
        return
    console.print(f"A: {summary['a']}\nB: {summary['b']}", markup=False)
    console.print(summary["verdict"], markup=False)
    if out is not None:
        console.print(f"map: {out}", markup=False)


@config_app.command("check")
def config_check(
    path: Path = typer.Argument(..., help="rig.toml to check."),
    probe: bool = typer.Option(False, "--probe", help="Also open the configured stage and camera and say what answered (nothing moves)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="With --probe: ask their simulators instead."),
) -> None:
    """Print every problem of a config file with its field path and a hint; with --probe, what
    the configured devices say they are."""
    from rig.config import ConfigError, load_config

    try:
        loaded = load_config(path)
    except ConfigError as error:
        for where, what in error.problems:
            errors.print(f"{error.path}: {where}: {what}", markup=False, highlight=False, soft_wrap=True)
        raise typer.Exit(code=1) from None
    console.print(f"{path}: ok")
    if probe:
        from rig.app.probe import probe as probe_devices

        lines = probe_devices(loaded, dry_run)
        for line in lines:
            (console if line.answered else errors).print(f"{line.device}: {line.said}", markup=False, highlight=False, soft_wrap=True)
        if not all(line.answered for line in lines):
            raise typer.Exit(code=1)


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
    from rig.app.wand import acquire as acquire_pairs

    rig_config = _config(config)
    with _frames("frame pairs") as progress:
        said, skew = acquire_pairs(out, rig_config, frames, dry_run, seed, resume, lambda done, total: progress(done, total, ""))
    console.print(said)
    if skew is not None:
        _print(skew)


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
    from calib import WandMethod
    from rig.app.wand import calibrate as calibrate_pair

    chosen = _method(WandMethod, method)
    _check_output_folder(out)
    with _stages() as progress:
        result, refined, written, skew = calibrate_pair(session, chosen, out, export_format, progress)
    for file in written:
        errors.print(f"wrote {file}", markup=False, highlight=False)
    if as_json:
        typer.echo(result.model_dump_json(indent=2))
        return
    for line in _pair_lines(result):
        console.print(line)
    if refined is not None:
        _print("the bundle adjustment of the same frames gives (--method ba; not saved):")
        for line in _pair_lines(refined):
            _print(f"  {line}")
    if skew is not None:
        _print(skew)


def _pair_lines(result: Any) -> list[str]:
    import numpy as np

    from rig.report.wand import camera_name

    lines = []
    for index, camera in enumerate(result.cameras):
        side, K = camera_name(index, len(result.cameras)), np.asarray(camera.K)
        values = {"fu": K[0, 0], "fv": K[1, 1], "u0": K[0, 2], "v0": K[1, 2]}
        cells = [
            f"{name} {value:.3f}" + (f" +- {result.std[f'{side}.{name}']:.3f}" if result.std else "") for name, value in values.items()
        ]
        lines.append(f"{side}: " + "  ".join(cells))
    for index, camera in enumerate(result.cameras[1:], start=1):
        angle_deg = np.degrees(np.arccos(np.clip((np.trace(np.asarray(camera.R)) - 1.0) / 2.0, -1.0, 1.0)))
        side = camera_name(index, len(result.cameras))
        lines.append(
            f"{side} from {camera_name(0, len(result.cameras))}: T {np.round(camera.T_mm, 3).tolist()} mm, rotated {angle_deg:.3f} deg"
        )
    rms = f"RMS {result.rms_reprojection_px:.3f} px; " if result.rms_reprojection_px is not None else ""
    lines.append(
        f"{rms}wand score {result.wand_score:.4f} % (the reconstructed bar's length: 100 x its std / mean);"
        f" {result.frames_used} of {result.frames} frames used"
    )
    if result.method.value == "es":
        lines.append(
            "--method es is paper 002's evolution strategy: one focal length shared by the cameras (fu = fv = f in each:"
            " Sturm's equal-focal case, as the paper assumes), no lens distortion and no 1-sigma; --method ba (the default) refines each camera's fu fv u0 v0 from it,"
            " with their 1-sigma"
        )
    return lines
