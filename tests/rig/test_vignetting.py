"""A vignetted camera's session: rig calibrate measures the field from the tracks, says it
divided it out, and records it in calibration.json; a camera without one records that too."""

import pytest

from fakes.world import Photometry, WorldCamera, default_world
from tests.rig.small_sessions import calibrated_session


@pytest.mark.parametrize("vignetting", [0.0, 1.0])
def test_rig_calibrate_records_the_vignetting_it_measured(tmp_path, vignetting):
    world = default_world(3)
    world.camera = WorldCamera(width_px=640, height_px=512, fu=600.0, fv=600.0, skew=0.2, u0=319.5, v0=255.5)
    world.photometry = Photometry(read_noise=0.01, vignetting=vignetting)
    said, result, _ = calibrated_session(tmp_path, world)
    recorded = result["vignetting"]
    corner = 1.0 / (1.0 + (319.5**2 + 255.5**2) / 600.0**2) ** 2  # cos^4 at the corner: 0.57 of the centre
    if vignetting:
        assert recorded["divided_out"] is True and abs(recorded["darkest_share"] - corner) < 0.04, recorded
        assert "vignetting measured from the tracks: " in said and "divided out" in said, said
    else:
        assert recorded["divided_out"] is False and recorded["darkest_share"] > 0.8, recorded
        assert "vignetting" not in said, said
    assert recorded["tracks_used"] > 1000
