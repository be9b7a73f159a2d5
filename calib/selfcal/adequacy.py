"""Is the lens model enough? The refinement's residuals binned by radius from the principal
point: with an adequate model their radial component averages to zero in every ring, within
its noise; a lens the model cannot represent (a wide lens's r^6 term fitted with k1 k2 p1 p2)
leaves a ring-to-ring pattern the fit's RMS hides (measured on a rendered wide lens: 0.023 px
RMS, a radial pattern of +-0.013 px, fu biased 20 sigma). Kalibr shows its residuals so."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RINGS = 8
# A pattern is named when it is both significant (the chance that noise alone draws it
# below this) and large enough to matter beside the residuals themselves.
SIGNIFICANCE = 1e-6
SMALLEST_PATTERN_OF_RMS = 0.1


@dataclass(frozen=True)
class LensAdequacy:
    """Per ring (equal numbers of observations, inner to outer): its mean radius (px), the mean
    radial residual (px, model less observed along the direction away from the principal
    point) and that mean's standard error; the chi-squared of the means against zero, its
    degrees of freedom and the chance that noise alone gives as much."""

    radius_px: np.ndarray
    radial_mean_px: np.ndarray
    radial_error_px: np.ndarray
    chi2: float
    dof: int
    p_value: float
    rms_px: float

    @property
    def significant(self) -> bool:
        """Whether the rings show a pattern noise alone is unlikely to draw, however small:
        what ``lens_model = "auto"`` grows the model on (a smaller pattern than the warning's
        biased fu 5 sigma on a rendered rational lens fitted with k1 k2 p1 p2 k3)."""
        return self.p_value < SIGNIFICANCE

    @property
    def adequate(self) -> bool:
        pattern = float(np.max(np.abs(self.radial_mean_px))) if len(self.radial_mean_px) else 0.0
        return not (self.p_value < SIGNIFICANCE and pattern >= SMALLEST_PATTERN_OF_RMS * self.rms_px)

    def warning(self, model: str) -> str | None:
        """One line naming the pattern when the lens model (``model``, in words) is not enough."""
        if self.adequate:
            return None
        worst = int(np.argmax(np.abs(self.radial_mean_px)))
        return (
            f"the lens needs more than {model}: the residuals' radial component varies with the radius"
            f" ({self.radial_mean_px[worst]:+.4f} px at {self.radius_px[worst]:.0f} px from the principal point, against"
            f" an RMS of {self.rms_px:.4f} px; chi-squared {self.chi2:.0f} for {self.dof} rings), which biases the"
            " focal length beyond its 1-sigma"
        )


def lens_adequacy(observed_px: np.ndarray, residual_px: np.ndarray, principal_point: np.ndarray, rings: int = RINGS) -> LensAdequacy:
    """The radial pattern of the residuals (``residual_px``, model less observed, at
    ``observed_px``) around ``principal_point``."""
    observed, residual = np.asarray(observed_px, float), np.asarray(residual_px, float)
    offset = observed - np.asarray(principal_point, float)
    radius = np.linalg.norm(offset, axis=1)
    keep = radius > 1.0  # the direction of a point on the principal point is not defined
    radial = np.sum(residual[keep] * offset[keep] / radius[keep, None], axis=1)
    radius = radius[keep]
    rms = float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))) if len(residual) else 0.0
    if len(radius) < 10 * rings:
        empty = np.empty(0)
        return LensAdequacy(empty, empty, empty, 0.0, 0, 1.0, rms)
    order = np.argsort(radius)
    chunks = np.array_split(order, rings)
    centres = np.array([radius[c].mean() for c in chunks])
    means = np.array([radial[c].mean() for c in chunks])
    errors = np.array([radial[c].std(ddof=1) / np.sqrt(len(c)) for c in chunks])
    chi2 = float(np.sum((means / errors) ** 2))
    from scipy.special import chdtrc  # the calibration has scipy imported by now; a bare import of this module need not

    return LensAdequacy(centres, means, errors, chi2, rings, float(chdtrc(rings, chi2)), rms)
