"""Is the lens model enough? The refinement's residuals binned by radius from the principal
point: with an adequate model their radial component averages to zero in every ring, within
its noise; a lens the model cannot represent (a wide lens's r^6 term fitted with k1 k2 p1 p2)
leaves a ring-to-ring pattern the fit's RMS hides (measured on a rendered wide lens: 0.023 px
RMS, a radial pattern of +-0.013 px, fu biased 20 sigma). Kalibr shows its residuals so.

The same residuals binned by azimuth (sectors around the principal point, beyond a third of
the largest radius, where a lens's errors are) show what no radial term can hold: a pattern
that turns with the direction, from a thin-prism lens, a sensor tilted behind the lens or a
decentred element the tangential terms do not follow. Each sector's mean residual, radial and
tangential, is tested against zero the same way."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

RINGS = 8
SECTORS = 8
SECTOR_INNER_SHARE = 1.0 / 3.0  # of the largest radius: nearer the centre a lens bends little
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
    azimuth_deg: np.ndarray = field(default_factory=lambda: np.empty(0))  # sector centres, from +u towards +v
    azimuth_mean_px: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))  # (radial, tangential) per sector
    azimuth_error_px: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    azimuth_chi2: float = 0.0
    azimuth_dof: int = 0
    azimuth_p_value: float = 1.0

    @property
    def significant(self) -> bool:
        """Whether the rings show a pattern noise alone is unlikely to draw, however small:
        what ``lens_model = "auto"`` grows the model on (a smaller pattern than the warning's
        biased fu 5 sigma on a rendered rational lens fitted with k1 k2 p1 p2 k3)."""
        return self.p_value < SIGNIFICANCE

    @property
    def azimuthally_significant(self) -> bool:
        """Whether the sectors show a pattern noise alone is unlikely to draw: what auto adds the
        thin prism on."""
        return self.azimuth_p_value < SIGNIFICANCE

    @property
    def radially_adequate(self) -> bool:
        pattern = float(np.max(np.abs(self.radial_mean_px))) if len(self.radial_mean_px) else 0.0
        return not (self.p_value < SIGNIFICANCE and pattern >= SMALLEST_PATTERN_OF_RMS * self.rms_px)

    @property
    def azimuthally_adequate(self) -> bool:
        pattern = float(np.max(np.abs(self.azimuth_mean_px))) if self.azimuth_mean_px.size else 0.0
        return not (self.azimuth_p_value < SIGNIFICANCE and pattern >= SMALLEST_PATTERN_OF_RMS * self.rms_px)

    @property
    def adequate(self) -> bool:
        return self.radially_adequate and self.azimuthally_adequate

    def warning(self, model: str) -> str | None:
        """One line naming the pattern when the lens model (``model``, in words) is not enough."""
        if self.adequate:
            return None
        if self.radially_adequate:
            sector, component = np.unravel_index(int(np.argmax(np.abs(self.azimuth_mean_px))), self.azimuth_mean_px.shape)
            return (
                f"the lens needs more than {model}: the residuals turn with the direction around the principal point"
                f" ({self.azimuth_mean_px[sector, component]:+.4f} px {('radial', 'tangential')[component]} towards"
                f" {self.azimuth_deg[sector]:.0f} degrees, against an RMS of {self.rms_px:.4f} px; chi-squared"
                f" {self.azimuth_chi2:.0f} for {self.azimuth_dof}), which no radial term holds: a thin-prism lens, a tilted"
                " sensor or a decentred element"
            )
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

    sectors = _sectors(offset[keep], radius, residual[keep])
    return LensAdequacy(centres, means, errors, chi2, rings, float(chdtrc(rings, chi2)), rms, *sectors)


def _sectors(offset: np.ndarray, radius: np.ndarray, residual: np.ndarray) -> tuple:
    """(sector centres in degrees, (radial, tangential) means and their standard errors, the
    chi-squared of the means against zero, its degrees of freedom, its p-value); empty when
    a sector has too few points beyond SECTOR_INNER_SHARE of the largest radius."""
    from scipy.special import chdtrc

    outer = radius > SECTOR_INNER_SHARE * radius.max()
    direction = offset[outer] / radius[outer, None]
    components = np.column_stack(
        [np.sum(residual[outer] * direction, axis=1), residual[outer, 1] * direction[:, 0] - residual[outer, 0] * direction[:, 1]]
    )
    angle = np.degrees(np.arctan2(direction[:, 1], direction[:, 0])) % 360.0
    sector = np.minimum((angle / (360.0 / SECTORS)).astype(int), SECTORS - 1)
    counts = np.bincount(sector, minlength=SECTORS)
    if counts.min() < 10:
        return (np.empty(0), np.empty((0, 2)), np.empty((0, 2)), 0.0, 0, 1.0)
    means = np.array([components[sector == k].mean(axis=0) for k in range(SECTORS)])
    errors = np.array([components[sector == k].std(axis=0, ddof=1) / np.sqrt(counts[k]) for k in range(SECTORS)])
    chi2 = float(np.sum((means / errors) ** 2))
    centres = (np.arange(SECTORS) + 0.5) * 360.0 / SECTORS
    return (centres, means, errors, chi2, 2 * SECTORS, float(chdtrc(2 * SECTORS, chi2)))
