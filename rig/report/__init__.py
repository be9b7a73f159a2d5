"""The calibration report: one self-contained HTML page per session (figures embedded, also
saved as PNG in ``report/``), built from ``calibration.json``, ``residuals.npz`` and the
session's plan, so ``rig report SESSION`` rebuilds it without calibrating again."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from calib import PARAMETER_NAMES
from calib.compare import image_grid, projection_uncertainty
from rig.records import SelfcalResult, SessionDirectory, SessionError
from rig.report import figures
from rig.storage import write_bytes_atomic, write_text_atomic

RESIDUALS_FILE = "residuals.npz"
REPORT_FILE = "report.html"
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


def _correlations(result: SelfcalResult, count: int = 5) -> list[tuple[str, str, float]]:
    if result.covariance is None:
        return []
    covariance = np.asarray(result.covariance, float)
    sigma = np.sqrt(np.diag(covariance))
    with np.errstate(divide="ignore", invalid="ignore"):
        correlation = covariance / np.outer(sigma, sigma)
    names = result.parameter_names
    pairs = [(names[i], names[j], float(correlation[i, j])) for i in range(len(names)) for j in range(i + 1, len(names))]
    return sorted((p for p in pairs if np.isfinite(p[2])), key=lambda p: -abs(p[2]))[:count]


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
    fu = (result.std or {}).get("fu", float("nan"))
    return f"RMS {rms:.3f} px over {result.frames_used} frames; fu known to +/-{fu:.4f} px; {weak}"


def _img(title: str, png: bytes) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (
        f'<figure><img alt="{html.escape(title)}" src="data:image/png;base64,{data}"><figcaption>{html.escape(title)}</figcaption></figure>'
    )


def build_report(root: str | Path) -> Path:
    """Write ``report.html`` and ``report/*.png`` into a calibrated session; returns the page."""
    session = SessionDirectory(root)
    record = session.read()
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
    pictures["feature coverage"] = figures.coverage(observed, size)
    pictures["projection uncertainty"] = figures.uncertainty_map(grid, sigma, size)
    if record.plan is not None:
        bases = np.array([g.base_mm for g in record.plan.groups])
        moves = [np.array(g.moves_mm) for g in record.plan.groups]
        pictures["motion plan"] = figures.motion_plan(bases, moves, record.plan.axes, record.plan.observability)
    folder = session.root / "report"
    folder.mkdir(exist_ok=True)
    for title, png in pictures.items():
        write_bytes_atomic(folder / f"{title.replace(' ', '_')}.png", png)
    page = _page(session.root, result, pictures, weak)
    write_text_atomic(session.root / REPORT_FILE, page)
    return session.root / REPORT_FILE


def _page(root: Path, result: SelfcalResult, pictures: dict[str, bytes], weak: str) -> str:
    std = result.std or {}
    rows = "".join(
        f"<tr><td>{n}</td><td>{getattr(result, n):.4f}</td><td>{std.get(n, float('nan')):.4f}</td></tr>" for n in PARAMETER_NAMES
    )
    if result.distortion:
        rows += "".join(
            f"<tr><td>{n}</td><td>{v:.6g}</td><td>{std.get(n, float('nan')):.2g}</td></tr>" for n, v in result.distortion.items()
        )
    correlations = "".join(f"<tr><td>{a} / {b}</td><td>{r:+.3f}</td></tr>" for a, b, r in _correlations(result))
    worst = sorted(result.frame_rms_px.items(), key=lambda item: -item[1])[:5]
    worst_rows = "".join(f"<tr><td>{html.escape(n)}</td><td>{v:.4f}</td></tr>" for n, v in worst)
    rejected = "".join(f"<tr><td>{html.escape(n)}</td><td>{html.escape(r or '')}</td></tr>" for n, r in result.rejected.items())
    zero_skew = (
        f"<p>Exports carry the refit with skew held at 0: RMS {result.zero_skew.rms_reprojection_px:.4f} px"
        f" ({result.zero_skew.rms_increase_px:+.4f} px).</p>"
        if result.zero_skew
        else ""
    )
    split = f"<p>Split check: {html.escape(result.split.verdict)}</p>" if result.split else ""
    messages = "".join(f"<li>{html.escape(m)}</li>" for m in result.messages)
    figures_html = "".join(_img(title, png) for title, png in pictures.items())
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Calibration of {html.escape(str(root))}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; max-width: 1100px; }}
table {{ border-collapse: collapse; margin: 0.5em 0 1.5em; }}
td, th {{ border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }}
#verdict {{ font-size: 1.2em; font-weight: bold; padding: 0.6em; background: #eef6ee; }}
figure {{ margin: 1em 0; }} img {{ max-width: 100%; }}
</style></head>
<body>
<h1>Calibration of {html.escape(str(root))}</h1>
<p id="verdict">{html.escape(verdict(result, weak))}</p>
<p>{result.method.value} calibration, image {result.image_size[0]}x{result.image_size[1]}, software {html.escape(result.software_version)},
{result.frames_used} frames used, {result.frames_rejected} rejected.</p>
{zero_skew}{split}
<h2>Parameters</h2>
<table><tr><th>parameter</th><th>estimate</th><th>1-sigma</th></tr>{rows}</table>
<h2>Largest correlations</h2>
<table><tr><th>pair</th><th>correlation</th></tr>{correlations}</table>
<h2>Worst frames</h2>
<table><tr><th>frame</th><th>reprojection RMS (px)</th></tr>{worst_rows}</table>
<h2>Rejected frames</h2>
<table><tr><th>frame</th><th>reason</th></tr>{rejected or '<tr><td colspan="2">none</td></tr>'}</table>
<ul>{messages}</ul>
<h2>Figures</h2>
{figures_html}
<script>
window.addEventListener("load", () => {{
  const images = Array.from(document.images);
  document.body.dataset.figures = images.length;
  document.body.dataset.loaded = images.filter((i) => i.complete && i.naturalWidth > 0).length;
}});
</script>
</body></html>
"""
