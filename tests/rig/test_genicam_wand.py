"""`rig wand acquire` with two GenICam cameras: each pair triggered together and its skew read
from the cameras' clocks; a pair exposed too far apart is dropped by name, and cameras that are
never in step end the session failed, saying so (two simulated GigE Vision cameras)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from fakes.world import WorldCamera, default_world
from rig.records import SessionDirectory
from tests.genicam_support import second_loopback_address

# Every test here drives Aravis's fake GigE Vision camera.
pytestmark = pytest.mark.genicam

CONFIG = """
[wand]
bar_length_mm = 750.6
max_pair_skew_ms = 25.0
[[wand.cameras]]
driver = "genicam"
serial = "WANDL"
[[wand.cameras]]
driver = "genicam"
serial = "WANDR"
"""


def wand_acquire(tmp_path, right_clock_offset_ns: int) -> subprocess.CompletedProcess:
    from fakes.genicam_sim import GenicamSimulator

    address = second_loopback_address()
    world = default_world(4)
    world.camera = WorldCamera(width_px=320, height_px=256, fu=320.0, fv=320.0, skew=0.0, u0=159.5, v0=127.5)
    (tmp_path / "rig.toml").write_text(CONFIG)
    environment = {**os.environ, "XDG_STATE_HOME": str(tmp_path / "state")}
    command = [
        sys.executable,
        "-c",
        "from rig.cli import app; app()",
        "wand",
        "acquire",
        "--out",
        "w1",
        "--frames",
        "20",
        "--config",
        "rig.toml",
    ]
    with (
        GenicamSimulator(world, serial="WANDL"),
        GenicamSimulator(world, serial="WANDR", address=address, clock_offset_ns=right_clock_offset_ns),
    ):
        return subprocess.run(command, cwd=tmp_path, env=environment, capture_output=True, text=True, timeout=120)


def test_pairs_are_taken_together_and_their_skew_is_recorded(tmp_path):
    result = wand_acquire(tmp_path, 0)
    assert result.returncode == 0, result.stderr
    assert "pair skew by the cameras' clocks: median" in result.stdout
    records = SessionDirectory(tmp_path / "w1").wand_frames()
    assert [r.index for r in records] == list(range(20))
    assert all(r.skew_timebase == "device" and abs(r.skew_ms) <= 25.0 for r in records)


def test_cameras_never_in_step_fail_the_session_naming_the_dropped_pairs(tmp_path):
    result = wand_acquire(tmp_path, 200_000_000)  # the right camera exposes 200 ms after the left
    assert result.returncode == 1
    session = SessionDirectory(tmp_path / "w1")
    record = session.read()
    assert record.status == "failed" and "the cameras were not exposed together: 10 frames in a row" in record.reason
    log = (tmp_path / "w1" / "session.log").read_text()
    assert "frame 0 dropped: the cameras exposed +" in log and "ms after camera 0 (max_pair_skew_ms = 25)" in log
    assert session.wand_frames() == []


@pytest.fixture(autouse=True)
def _aravis():
    second_loopback_address()
