"""The `rig` command line."""

from __future__ import annotations

import json
from typing import NoReturn

import typer
from rich.console import Console
from rich.table import Table

from calib import CalibrationError

app = typer.Typer(help="activecal: drive a camera-calibration rig and calibrate from it.", no_args_is_help=True, add_completion=False)
console = Console()
errors = Console(stderr=True)


@app.callback()
def main() -> None:
    """activecal: drive a camera-calibration rig and calibrate from it."""


def fail(message: str) -> NoReturn:
    """One line on stderr and exit status 1: what a user's mistake gets instead of a traceback."""
    errors.print(f"error: {message}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(code=1)


@app.command()
def demo(
    seed: int = typer.Option(0, help="Seed of the simulated world."),
    groups: int = typer.Option(8, min=1, help="Number of orthogonal translation groups."),
    noise_px: float = typer.Option(0.3, help="Feature-position noise, 1-sigma, pixels."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
) -> None:
    """Calibrate a simulated camera from simulated stage translations; print estimate and truth."""
    from rig.demo import run_demo, stage_to_camera_error_deg

    try:
        run = run_demo(seed=seed, groups=groups, noise_px=noise_px)
    except (CalibrationError, ValueError) as error:
        fail(str(error))
    if as_json:
        typer.echo(json.dumps(run.as_json(), indent=2))
        return
    refined = run.calibration.refined
    table = Table(title=f"Self-calibration of the simulated camera ({groups} groups, {noise_px} px noise, seed {seed})")
    for column in ("parameter", "truth", "linear", "refined", "error", "1-sigma"):
        table.add_column(column, justify="right")
    for row in run.rows():
        table.add_row(
            str(row["parameter"]), f"{row['truth']:.3f}", f"{row['linear']:.3f}", f"{row['refined']:.3f}",
            f"{row['error']:+.3f}", f"{row['std']:.3f}",
        )
    console.print(table)
    console.print(
        f"RMS reprojection {refined.rms_px:.3f} px (seed {refined.seed_rms_px:.3f} px); linear system condition"
        f" {run.calibration.linear.condition_number:.1f}; stage-to-camera rotation error"
        f" {stage_to_camera_error_deg(run):.3f} deg"
    )
