"""The tables the CLI prints (rich), from the records the application layer returns."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from rich import box
from rich.table import Table

from calib import PARAMETER_NAMES

if TYPE_CHECKING:
    from rig.devices import Discovery
    from rig.geometry_check import GeometryCheck
    from rig.records import ErrorBudgetRecord, SelfcalResult, SplitCheck, ValidationResult


def intrinsics_table(title: str, result: SelfcalResult, truth: dict[str, float] | None = None) -> Table:
    table = Table(title=title)
    columns = ["parameter"] + (["truth"] if truth else []) + ["linear", "estimate", "1-sigma total", "1-sigma statistical"]
    for column in columns + (["error"] if truth else []):
        table.add_column(column, justify="right")
    estimate, linear = result.parameters(), result.linear.model_dump()
    for name in PARAMETER_NAMES:
        row = [name] + ([f"{truth[name]:.3f}"] if truth else []) + [f"{linear[name]:.3f}", f"{estimate[name]:.3f}"]
        for sigma in (result.std_total, result.std_statistical):
            row.append(f"{sigma[name]:.4f}" if sigma else "-")
        if truth:
            row.append(f"{estimate[name] - truth[name]:+.4f}")
        table.add_row(*row)
    _lens_rows(table, result, with_truth=truth is not None)
    return table


def _lens_rows(table: Table, result: SelfcalResult, with_truth: bool) -> None:
    """The lens model's estimated coefficients under K, with their 1-sigma: what ROS's
    camera_calibration and OpenCV print beside K. A coefficient held at zero has no 1-sigma
    and is left out; the model is named in the row that heads them."""
    if not result.distortion:
        return
    model = result.lens_check.lens_model if result.lens_check is not None and result.lens_check.lens_model else result.lens_model
    estimated = [name for name in result.distortion if (result.std_statistical or {}).get(name) is not None]
    if not estimated:
        return
    blank = [""] * (len(table.columns) - 1)
    table.add_row(f"lens {model}", *blank, end_section=False, style="bold")
    for name in estimated:
        row = [name] + ([""] if with_truth else []) + ["", f"{result.distortion[name]:+.6f}"]
        for sigma in (result.std_total, result.std_statistical):
            row.append(f"{sigma[name]:.6f}" if sigma and name in sigma else "-")
        if with_truth:
            row.append("")
        table.add_row(*row)


def budget_table(budget: ErrorBudgetRecord) -> Table:
    table = Table(title="Error budget (1-sigma, px)", box=box.SIMPLE_HEAD)  # no side rules: it fits 80 columns
    for column in ("parameter", "statistical", *budget.terms, "total"):
        table.add_column(column, justify="right", min_width=max(len(word) for word in column.split()))
    for name in PARAMETER_NAMES:
        terms = [f"{values[name]:.4f}" for values in budget.terms.values()]
        table.add_row(name, f"{budget.statistical[name]:.4f}", *terms, f"{budget.total[name]:.4f}")
    return table


def split_table(split: SplitCheck) -> Table:
    table = Table(title=f"Split check: groups {split.a.groups} against {split.b.groups}")
    for column in ("parameter", "half A", "half B", "A - B", "1-sigma of A - B", "sigmas"):
        table.add_column(column, justify="right")
    for name in PARAMETER_NAMES:
        a, b = getattr(split.a, name), getattr(split.b, name)
        sigma = float(np.hypot(split.a.std[name], split.b.std[name]))
        table.add_row(name, f"{a:.3f}", f"{b:.3f}", f"{a - b:+.4f}", f"{sigma:.4f}", f"{abs(a - b) / sigma:.1f}" if sigma else "-")
    return table


GEOMETRY_ROWS = ("squareness XY (deg)", "squareness XZ (deg)", "squareness YZ (deg)", "scale X (%)", "scale Y (%)", "scale Z (%)")


def geometry_table(result: GeometryCheck, read: str) -> Table:
    table = Table(title=f"Stage geometry from {result.fit.positions} positions (intrinsics: {read})")
    for column in ("", "measured", "1-sigma (fit)", "1-sigma (intrinsics)", "1-sigma"):
        table.add_column(column, justify="right")
    for index, name in enumerate(GEOMETRY_ROWS):
        unit = np.degrees(1.0) if index < 3 else 100.0
        intrinsic = f"{unit * result.intrinsics_sigma[index]:.4f}" if result.intrinsics_known else "unknown"
        table.add_row(
            name,
            f"{unit * result.fit.numbers[index]:+.4f}",
            f"{unit * result.fit.sigma[index]:.4f}",
            intrinsic,
            f"{unit * result.total_sigma[index]:.4f}",
        )
    return table


def discovery_table(found: Discovery) -> Table:
    """A kind's devices, a column per key they have (the first names one in the config)."""
    table = Table(*found.devices[0], title=f'driver = "{found.kind}"', box=box.SIMPLE)
    for device in found.devices:
        table.add_row(*device.values())
    return table


def _longest_word(column: str) -> int:
    return max(len(word) for word in column.split())


def validation_tables(record: ValidationResult) -> list[Table]:
    """``rig validate``: the rebuilt planes, the angles between them, and the checks."""
    planes = Table(
        title=f"Planes rebuilt from {record.point_pairs} point pairs",
        caption="normal: unit, stage axes, facing the camera; distance: mm, from the camera at stage zero; 1-sigma: total,"
        " the statistical (the groups' spread) and the calibration's in quadrature",
        box=box.SIMPLE_HEAD,
    )
    for column in ("plane", "normal", "distance", "1-sigma", "statistical", "calibration"):
        planes.add_column(column, justify="right", no_wrap=column.startswith("normal"), min_width=_longest_word(column))
    for plane in record.planes:
        d = plane.distance_mm
        values = (d.value, d.std_total, d.std_statistical, d.std_calibration)
        planes.add_row(str(plane.number), ",".join(f"{c:+.3f}" for c in plane.normal), *(f"{v:.3f}" for v in values))
    tables = [planes]
    if record.angles:
        angles = Table(title="Angles between the planes (their normals, both facing the camera)", box=box.SIMPLE_HEAD)
        for column in ("planes", "angle deg", "1-sigma", "statistical", "calibration"):
            angles.add_column(column, justify="right")
        for angle in record.angles:
            a = angle.angle_deg
            row = (f"{a.value:.4f}", f"{a.std_total:.4f}", f"{a.std_statistical:.4f}", f"{a.std_calibration:.4f}")
            angles.add_row(f"{angle.planes[0]} and {angle.planes[1]}", *row)
        tables.append(angles)
    if record.checks:
        checks = Table(title="Checks (1-sigma total)", box=box.SIMPLE_HEAD)
        for column in ("quantity", "measured", "1-sigma", "expected", "from", "sigmas", "verdict"):
            checks.add_column(column, justify="right", min_width=_longest_word(column))
        for check in record.checks:
            digits = 4 if check.name.startswith("angle") else 3
            checks.add_row(
                check.name,
                f"{check.measured:.{digits}f}",
                f"{check.std_total:.{digits}f}",
                f"{check.expected:.{digits}f}",
                "world" if check.source == "world" else "--known",
                f"{check.sigmas:.2f}",
                "consistent" if check.consistent else "INCONSISTENT",
            )
        tables.append(checks)
    return tables
