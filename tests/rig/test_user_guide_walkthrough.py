"""The user guide's rehearsal, run line by line exactly as the guide prints it, in a folder
holding a rig.toml of the fake rig; Ctrl-C (SIGINT) is pressed during the first acquisition,
as the guide says, and every later step must go on from what the earlier ones left."""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.records import SessionDirectory

ROOT = Path(__file__).resolve().parents[2]
GUIDE = ROOT / "docs" / "user-guide.md"
HARDWARE = ROOT / "docs" / "hardware.md"


def rehearsal_lines(page: Path = GUIDE, heading: str = "## A rehearsal from start to end") -> list[str]:
    section = page.read_text().split(heading + "\n", 1)[1]
    block = section.split("```sh\n", 1)[1].split("```", 1)[0]
    return [line.strip() for line in block.splitlines() if line.strip()]


def run(line: str, folder: Path, environment: dict[str, str], interrupt_after_frames: int | None = None) -> subprocess.CompletedProcess:
    command = [sys.executable, "-c", "from rig.cli import app; app()", *shlex.split(line)[1:]]
    if interrupt_after_frames is None:
        return subprocess.run(command, cwd=folder, env=environment, capture_output=True, text=True, timeout=300)
    process = subprocess.Popen(command, cwd=folder, env=environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    records = folder / "s1" / "frames.jsonl"
    deadline = time.monotonic() + 120
    while not (records.exists() and len(records.read_text().splitlines()) >= interrupt_after_frames):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "the acquisition never got going"
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)  # the user's Ctrl-C
    out, err = process.communicate(timeout=60)
    return subprocess.CompletedProcess(command, process.returncode, out, err)


def test_the_rehearsal_in_the_user_guide_runs_as_printed(tmp_path, small_rig_config):
    folder = tmp_path / "rig"
    folder.mkdir()
    (folder / "rig.toml").write_text(small_rig_config.read_text())  # the fake rig, with a small camera
    lines = rehearsal_lines()
    assert lines[0].startswith("rig sim start") and lines[-1] == "rig sim stop"
    walk(lines, folder, tmp_path)
    assert (folder / "camera.yaml").exists() and (folder / "pair.yaml").exists()


@pytest.mark.genicam
def test_the_genicam_rig_s_rehearsal_runs_as_printed(tmp_path, small_rig_config):
    # The shipped example as a user copies it, on the small world so that the test is quick.
    folder = tmp_path / "rig"
    folder.mkdir()
    example = (ROOT / "examples" / "rig-grbl-genicam.toml").read_text()
    (folder / "rig-genicam.toml").write_text(example + "\n" + small_rig_config.read_text())
    lines = rehearsal_lines(HARDWARE, "### A GenICam rig's rehearsal")
    assert lines[0].startswith("rig sim start") and "rig sim stop" in lines
    walk(lines, folder, tmp_path)
    frames = SessionDirectory(folder / "s1").frames()
    assert {f.camera_id for f in frames} == {"genicam-23456789"} and all(f.device is not None for f in frames)
    assert (folder / "camera.yaml").exists() and (folder / "s1" / "report.html").exists()


def walk(lines: list[str], folder: Path, tmp_path: Path) -> None:
    """Every line in ``folder`` as a user types it; Ctrl-C during the first acquisition."""
    environment = {**os.environ, "XDG_STATE_HOME": str(tmp_path / "state"), "OPENBLAS_NUM_THREADS": "1", "COLUMNS": "200"}
    interrupted = False
    try:
        for line in lines:
            first_acquire = line.startswith("rig acquire plan.json") and not interrupted
            result = run(line, folder, environment, interrupt_after_frames=3 if first_acquire else None)
            if first_acquire:
                interrupted = True
                assert result.returncode == 130 and "continue with 'rig acquire --resume --out s1" in result.stderr, result.stderr
                assert SessionDirectory(folder / "s1").read().status == "interrupted"
                continue
            assert result.returncode == 0, f"{line}\n{result.stdout}\n{result.stderr}"
            if line.startswith("rig stage position"):
                assert "homed" in result.stdout and "not homed" not in result.stdout  # homed in the step before
    finally:
        run("rig sim stop", folder, environment)
    assert interrupted
    assert SessionDirectory(folder / "s1").read().status == "complete"
