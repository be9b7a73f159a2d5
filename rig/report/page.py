"""The report page's frame: one self-contained HTML file with its figures embedded, and the
tables both reports share."""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rig.storage import write_bytes_atomic, write_text_atomic

Covariance = np.ndarray | Sequence[Sequence[float]] | None

STYLE = """
body { font-family: sans-serif; margin: 2em; max-width: 1100px; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
td, th { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
#verdict { font-size: 1.2em; font-weight: bold; padding: 0.6em; background: #eef6ee; }
figure { margin: 1em 0; } img { max-width: 100%; }
"""

# The browser test reads these attributes: how many figures the page has and how many decoded.
LOADED_SCRIPT = """
window.addEventListener("load", () => {
  const images = Array.from(document.images);
  document.body.dataset.figures = images.length;
  document.body.dataset.loaded = images.filter((i) => i.complete && i.naturalWidth > 0).length;
});
"""


def figure(title: str, png: bytes) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (
        f'<figure><img alt="{html.escape(title)}" src="data:image/png;base64,{data}"><figcaption>{html.escape(title)}</figcaption></figure>'
    )


def table(headings: Sequence[str], rows: Sequence[Sequence[str]], empty: str = "none") -> str:
    """An HTML table of already formatted cells (escaped here)."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headings)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(cell)}</td>" for cell in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body or f'<tr><td colspan={len(headings)}>{html.escape(empty)}</td></tr>'}</table>"


def largest_correlations(names: Sequence[str], covariance: Covariance, count: int = 5) -> list[tuple[str, str, float]]:
    """The ``count`` parameter pairs whose estimates are most correlated."""
    if covariance is None:
        return []
    covariance = np.asarray(covariance, float)
    sigma = np.sqrt(np.abs(np.diag(covariance)))
    with np.errstate(divide="ignore", invalid="ignore"):
        correlation = covariance / np.outer(sigma, sigma)
    pairs = [(names[i], names[j], float(correlation[i, j])) for i in range(len(names)) for j in range(i + 1, len(names))]
    return sorted((p for p in pairs if np.isfinite(p[2])), key=lambda p: -abs(p[2]))[:count]


def correlation_table(names: Sequence[str], covariance: Covariance) -> str:
    return table(("pair", "correlation"), [(f"{a} / {b}", f"{r:+.3f}") for a, b, r in largest_correlations(names, covariance)])


def document(title: str, verdict: str, body: str, pictures: dict[str, bytes], placed: frozenset[str] = frozenset()) -> str:
    """The whole page: title, the verdict line, the body's sections, then every figure the body
    has not ``placed`` beside its own table."""
    figures_html = "".join(figure(name, png) for name, png in pictures.items() if name not in placed)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{STYLE}</style></head>
<body>
<h1>{html.escape(title)}</h1>
<p id="verdict">{html.escape(verdict)}</p>
{body}
<h2>Figures</h2>
{figures_html}
<script>{LOADED_SCRIPT}</script>
</body></html>
"""


REPORT_FILE = "report.html"


def write(root: Path, html_page: str, pictures: dict[str, bytes]) -> Path:
    """The page as ``report.html`` and each figure as ``report/<title>.png``; returns the page."""
    folder = root / "report"
    folder.mkdir(exist_ok=True)
    for title, png in pictures.items():
        write_bytes_atomic(folder / f"{title.replace(' ', '_')}.png", png)
    write_text_atomic(root / REPORT_FILE, html_page)
    return root / REPORT_FILE
