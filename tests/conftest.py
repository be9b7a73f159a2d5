import os

# Two test workers share two cores (pytest-xdist, -n 2): one BLAS thread each, or they
# oversubscribe (a Monte Carlo run was 6x slower so).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

from calib import camera_matrix


@pytest.fixture
def paper_camera() -> np.ndarray:
    """Paper 000 section 5: fu = fv = 1000, s = 0.2, principal point at the origin."""
    return camera_matrix(1000.0, 1000.0, 0.2, 0.0, 0.0)


PAPER_BOUNDS = (-512.0, -512.0, 512.0, 512.0)
