"""A GenICam camera unplugged in the middle of a session: the session ends `failed`, saying
which camera stopped answering and how to go on, with every frame taken before it kept."""

from __future__ import annotations

import pytest

from rig.acquisition.plan import acquire
from rig.config import load_config
from rig.hardware import open_rig
from rig.plan import plan_selfcal
from rig.records import SessionDirectory
from rig.session import create_session

# Every test here drives Aravis's fake GigE Vision camera.
pytestmark = pytest.mark.genicam


def test_a_camera_unplugged_mid_session_fails_it_and_keeps_the_frames(tmp_path, small_rig_config):
    from fakes.genicam_sim import GenicamSimulator
    from fakes.world import World

    config_path = tmp_path / "rig-genicam.toml"
    config_path.write_text(small_rig_config.read_text() + '\n[camera]\ndriver = "genicam"\nserial = "UNPLUG1"\nframe_timeout_s = 0.5\n')
    config = load_config(config_path)
    plan = plan_selfcal(config.stage.axes, config.plan, seed=1)
    simulator = GenicamSimulator(World.load(small_rig_config.parent / "world.json"), serial="UNPLUG1").__enter__()

    def unplug_after_three(done: int, total: int, step) -> None:
        if done == 3:
            simulator.close()

    try:
        session = create_session(tmp_path / "s", config, plan, dry_run=False)
        with open_rig(config) as rig:  # the built-in fake stage, and the camera on the network
            status = acquire(session, plan, rig, unplug_after_three)
    finally:
        simulator.close()
    directory = SessionDirectory(tmp_path / "s")
    record = directory.read()
    assert status == "failed" and record.status == "failed"
    assert "camera genicam-UNPLUG1 stopped answering" in record.reason and "to go on:" in record.reason
    frames = directory.frames()
    assert [f.index for f in frames] == [0, 1, 2]
    for frame in frames:
        directory.verify_image(frame.image, frame.sha256, f"frame {frame.index}")
