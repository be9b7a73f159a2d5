import os

# Two test workers share two cores (pytest-xdist, -n 2): one BLAS thread each, or they
# oversubscribe (a Monte Carlo run was 6x slower so).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

from calib import camera_matrix


@pytest.fixture(autouse=True)
def isolated_state_home(tmp_path_factory, monkeypatch):
    """Every test gets its own XDG_STATE_HOME: what rig keeps between commands (homed markers,
    the record of a simulator 'rig sim start' serves) is the user's, and a test must neither
    see it nor leave anything in it. Subprocesses a test starts inherit it."""
    state = tmp_path_factory.mktemp("state")
    monkeypatch.setenv("XDG_STATE_HOME", str(state))
    return state


@pytest.fixture(autouse=True)
def genicam_needs_aravis(request):
    """A test marked ``genicam`` needs Aravis: checked before its other fixtures run (autouse
    fixtures come first), a skip where it is missing, a failure under ACTIVECAL_REQUIRE_GENICAM."""
    if request.node.get_closest_marker("genicam") is not None:
        from tests.genicam_support import require_aravis

        require_aravis()


@pytest.fixture
def paper_camera() -> np.ndarray:
    """Paper 000 section 5: fu = fv = 1000, s = 0.2, principal point at the origin."""
    return camera_matrix(1000.0, 1000.0, 0.2, 0.0, 0.0)


PAPER_BOUNDS = (-512.0, -512.0, 512.0, 512.0)
