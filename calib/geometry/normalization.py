"""Image-coordinate normalisation applied before every SVD of the core.

Measured (benchmarks/paper_tables.py): solving in raw pixels with the origin at the corner
is several times less accurate than after centring on the image centre and scaling by the
half-size, because the SVD then weighs the unit homogeneous coordinate against values near
a thousand.
"""

from __future__ import annotations

import numpy as np


def normalizing_transform(image_size: tuple[float, float], image_center: tuple[float, float] | None = None) -> np.ndarray:
    """(3, 3) N with N @ m = the normalised homogeneous pixel m.

    ``image_size`` is (width, height) in pixels. ``image_center`` defaults to the centre of
    pixel space with the origin at the top-left pixel's centre, ((w - 1) / 2, (h - 1) / 2);
    pass (0, 0) when the coordinates are already centred, as in the paper's simulations.
    """
    width, height = image_size
    if width <= 0 or height <= 0:
        raise ValueError(f"image_size must be positive (width, height), got {image_size}")
    if image_center is None:
        image_center = ((width - 1) / 2.0, (height - 1) / 2.0)
    cx, cy = image_center
    scale = 2.0 / max(width, height)
    return np.array([[scale, 0.0, -scale * cx], [0.0, scale, -scale * cy], [0.0, 0.0, 1.0]])
