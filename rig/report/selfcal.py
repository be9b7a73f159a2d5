"""The self-calibration report, built from ``calibration.json``, ``residuals.npz`` and the
session's plan, so ``rig report SESSION`` rebuilds it without calibrating again."""

from __future__ import annotations

import html
import io
from pathlib import Path

import numpy as np

from calib import PARAMETER_NAMES
from calib.compare import image_grid, projection_uncertainty
from rig.records import SelfcalResult, SessionDirectory, SessionError, SessionRecord
from rig.report import diagnostics, figures, page
from rig.storage import write_bytes_atomic

RESIDUALS_FILE = "residuals.npz"
# Beyond this multiple of the centre's projection 1-sigma, a region is called weakly constrained.
WEAK_FACTOR = 2.0


def save_residuals(root: Path, names: list[str], observed: np.ndarray, residual: np.ndarray) -> None:
    """Every observation of the refinement (frame name, pixel, residual) for the report."""
    unique = sorted(set(names), key=lambda name: (len(name), name))
    index = {name: i for i, name in enumerate(unique)}
    buffer = io.BytesIO()
    np.savez_compressed(buffer, frames=np.array(unique), frame_of=np.array([index[n] for n in names]), observed=observed, residual=residual)
    write_bytes_atomic(root / RESIDUALS_FILE, buffer.getvalue())


def _load_residuals(root: Path) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    path = root / RESIDUALS_FILE
    if not path.exists():
        raise SessionError(f"{root} has no {RESIDUALS_FILE}; run 'rig calibrate {root}' first")
    with np.load(path) as data:
        return [str(n) for n in data["frames"]], data["frame_of"], data["observed"], data["residual"]


def weak_region(grid: np.ndarray, sigma: np.ndarray, image_size: tuple[int, int]) -> str:
    """Where the projection is weakly constrained, in words."""
    centre = np.array([(image_size[0] - 1) / 2.0, (image_size[1] - 1) / 2.0])
    radius = np.linalg.norm(grid - centre, axis=-1) / np.linalg.norm(centre)
    centre_sigma = float(sigma.flat[np.argmin(radius)])
    weak = sigma > WEAK_FACTOR * centre_sigma
    if not weak.any():
        return f"the projection is constrained evenly across the image (1-sigma {sigma.min():.4f}-{sigma.max():.4f} px)"
    beyond = float(radius[weak].min())
    return (
        f"the image beyond {100 * beyond:.0f}% of its radius is weakly constrained (projection 1-sigma up to"
        f" {sigma.max():.4f} px, against {centre_sigma:.4f} px at the centre)"
    )


def verdict(result: SelfcalResult, weak: str) -> str:
    rms = result.rms_reprojection_px or 0.0
    fu = (result.std_statistical or {}).get("fu", float("nan"))
    known = f"fu known to +/-{fu:.4f} px"
    if result.budget is not None:
        total = (result.std_total or {}).get("fu", float("nan"))
        known = f"fu known to +/-{total:.4f} px total ({fu:.4f} statistical, the rest the stage's stated uncertainty)"
    return f"RMS {rms:.3f} px over {result.frames_used} frames; {known}; {weak}"


def build_selfcal_report(session: SessionDirectory, record: SessionRecord) -> Path:
    """Write ``report.html`` and ``report/*.png`` into a calibrated self-calibration session."""
    result_path = session.root / "calibration.json"
    if not result_path.exists():
        raise SessionError(f"{session.root} has no calibration.json; run 'rig calibrate {session.root}' first")
    result = SelfcalResult.load(result_path)
    names, frame_of, observed, residual = _load_residuals(session.root)
    size = result.image_size
    grid = image_grid(size, 32)
    sigma = projection_uncertainty(result.camera_model(), grid)
    weak = weak_region(grid, sigma, size)
    pictures: dict[str, bytes] = {}
    pictures["residual vectors"], _ = figures.residual_vectors(names, frame_of, observed, residual, size)
    pictures["residual histogram"] = figures.residual_histogram(residual)
    if result.lens_check is not None and result.lens_check.radius_px:
        check = result.lens_check
        pictures["residual against radius"] = figures.residual_against_radius(
            np.array(check.radius_px), np.array(check.radial_mean_px), np.array(check.radial_error_px), check.adequate
        )
    if result.distortion and any(result.distortion.values()):
        pictures["lens distortion"] = figures.distortion_field(result.camera_model(), size)
    pictures["feature coverage"] = figures.coverage(observed, size)
    pictures["projection uncertainty"] = figures.uncertainty_map(grid, sigma, size)
    if record.plan is not None:
        bases = np.array([g.base_mm for g in record.plan.groups])
        moves = [np.array(g.moves_mm) for g in record.plan.groups]
        pictures["motion plan"] = figures.motion_plan(bases, moves, record.plan.axes, record.plan.observability)
    if result.budget is not None:
        pictures["error budget"] = diagnostics.budget_shares(result.budget)
    pictures["frame residuals"] = diagnostics.frame_residuals(result.frame_rms_px, list(result.rejected))
    images = {f"frame {record.index}": session.root / record.image for record in session.frames()}
    first = _image(images, names[0]) if names else None
    if first is not None:
        pictures["tracked features"] = diagnostics.tracked_features(names[0], first, observed[frame_of == 0], size)
    rejected = [
        (name, reason or "rejected", image) for name, reason in result.rejected.items() if (image := _image(images, name)) is not None
    ]
    if rejected:
        pictures["rejected frames"] = diagnostics.thumbnails(rejected)
    return page.write(session.root, _page(session.root, result, pictures, weak), pictures)


def _image(images: dict[str, Path], name: str) -> np.ndarray | None:
    """A recorded frame's image by the name the calibration gives it ("frame N"); None when it
    is not there to show (a frame of another session, a file since removed)."""
    import cv2

    path = images.get(name)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path is not None and path.exists() else None
    return image if isinstance(image, np.ndarray) else None


def budget_section(result: SelfcalResult) -> str:
    """The error budget as a table, with the stage geometry it assumed."""
    budget = result.budget
    if budget is None:
        return ""
    rows = [
        (n, f"{budget.statistical[n]:.4f}", *(f"{values[n]:.4f}" for values in budget.terms.values()), f"{budget.total[n]:.4f}")
        for n in budget.statistical
        if n in PARAMETER_NAMES
    ]
    geometry = budget.stage_geometry
    stated = (
        f"squareness {list(geometry.squareness_deg)} +/- {list(geometry.squareness_sigma_deg)} degrees, scale errors"
        f" {list(geometry.scale_error_percent)} +/- {list(geometry.scale_sigma_percent)} %"
        if geometry.matrix is None
        else f"axis map {[list(r) for r in geometry.matrix]}, squareness +/- {list(geometry.squareness_sigma_deg)} degrees,"
        f" scale +/- {list(geometry.scale_sigma_percent)} %"
    )
    return f"""<h2>Error budget (1-sigma, px)</h2>
{page.table(("parameter", "statistical", *budget.terms, "total"), rows)}
<p>Stage geometry used: {html.escape(stated)}; repeatability {geometry.repeatability_mm} mm, rotation during moves
{geometry.rotation_sigma_deg} degrees ([stage.geometry]; docs/stage-geometry.md).</p>
"""


def _page(root: Path, result: SelfcalResult, pictures: dict[str, bytes], weak: str) -> str:
    statistical, total = result.std_statistical or {}, result.std_total or {}
    nan = float("nan")
    rows = [(n, f"{getattr(result, n):.4f}", f"{total.get(n, nan):.4f}", f"{statistical.get(n, nan):.4f}") for n in PARAMETER_NAMES]
    rows += [(n, f"{v:.6g}", f"{total.get(n, nan):.2g}", f"{statistical.get(n, nan):.2g}") for n, v in (result.distortion or {}).items()]
    worst = sorted(result.frame_rms_px.items(), key=lambda item: -item[1])[:5]

    def beside(name: str) -> str:
        """A figure placed under the table it draws, where it reads faster than the numbers."""
        return page.figure(name, pictures[name]) if name in pictures else ""

    zero_skew = (
        f"<p>Exports carry the refit with skew held at 0: RMS {result.zero_skew.rms_reprojection_px:.4f} px"
        f" ({result.zero_skew.rms_increase_px:+.4f} px).</p>"
        if result.zero_skew
        else ""
    )
    split = f"<p>Split check: {html.escape(result.split.verdict)}</p>" if result.split else ""
    messages = "".join(f"<li>{html.escape(m)}</li>" for m in result.messages)
    body = f"""<p>{result.method.value} calibration, image {result.image_size[0]}x{result.image_size[1]}, software {html.escape(result.software_version)},
{result.frames_used} frames used, {result.frames_rejected} rejected.</p>
{zero_skew}{split}
<h2>Parameters</h2>
{page.table(("parameter", "estimate", "1-sigma total", "1-sigma statistical"), rows)}
<p>The total 1-sigma is the one to judge the calibration by: the statistical part (the noise of the
measurements) and the stage's stated uncertainty together (the error budget below).</p>
{budget_section(result)}{beside("error budget")}
<h2>Largest correlations</h2>
{page.correlation_table(result.parameter_names, result.covariance)}
<h2>Worst frames</h2>
{page.table(("frame", "reprojection RMS (px)"), [(n, f"{v:.4f}") for n, v in worst])}{beside("frame residuals")}
<h2>Rejected frames</h2>
{page.table(("frame", "reason"), [(n, r or "") for n, r in result.rejected.items()])}{beside("rejected frames")}
<ul>{messages}</ul>
"""
    placed = frozenset({"error budget", "frame residuals", "rejected frames"})
    return page.document(f"Calibration of {root}", verdict(result, weak), body, pictures, placed)
