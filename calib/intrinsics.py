"""The five-parameter pinhole camera of paper 000, section 2.1."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PARAMETER_NAMES = ("fu", "fv", "skew", "u0", "v0")


def camera_matrix(fu: float, fv: float, skew: float, u0: float, v0: float) -> np.ndarray:
    """K = [[fu, s, u0], [0, fv, v0], [0, 0, 1]] as a (3, 3) array."""
    return np.array([[fu, skew, u0], [0.0, fv, v0], [0.0, 0.0, 1.0]])


def intrinsic_parameters(K: np.ndarray) -> np.ndarray:
    """(fu, fv, skew, u0, v0) of a (3, 3) upper-triangular K with K[2, 2] = 1."""
    return np.array([K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2]])


@dataclass(frozen=True)
class Intrinsics:
    """Intrinsics as a camera matrix with the named parameters read from it."""

    K: np.ndarray

    @property
    def fu(self) -> float:
        return float(self.K[0, 0])

    @property
    def fv(self) -> float:
        return float(self.K[1, 1])

    @property
    def skew(self) -> float:
        return float(self.K[0, 1])

    @property
    def u0(self) -> float:
        return float(self.K[0, 2])

    @property
    def v0(self) -> float:
        return float(self.K[1, 2])

    def parameters(self) -> np.ndarray:
        """(5,) array in the order of ``PARAMETER_NAMES``."""
        return intrinsic_parameters(self.K)

    def as_dict(self) -> dict[str, float]:
        return dict(zip(PARAMETER_NAMES, (float(p) for p in self.parameters())))
