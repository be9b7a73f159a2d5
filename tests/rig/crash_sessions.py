"""Kill-and-resume of dry-run acquisitions, shared by tests/rig/test_crash_safety.py and
benchmarks/crash_safety.py: a noise-free world (an image is then a function of where the
stage put the camera, so a re-shot frame is byte-identical), the kill loop, and what a kill
may leave."""

import functools
import hashlib
import json
import os
import random
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from fakes.world import Photometry, StageImperfection, WorldCamera, default_world
from rig.cli import app
from rig.records import SessionDirectory
from rig.storage import leftover_temporaries, write_model_atomic
from tests.rig.kill_harness import FRAME_MOMENT_OCCURRENCES, MOMENTS, OCCURRENCES

HARNESS = Path(__file__).with_name("kill_harness.py")
SIGKILLED = -9

runner = CliRunner()


def noise_free_config(folder: Path, groups: int = 6) -> Path:
    world = default_world(7)
    world.camera = WorldCamera(width_px=320, height_px=256, fu=320.0, fv=320.0, skew=0.0, u0=159.5, v0=127.5)
    world.photometry = Photometry(read_noise=0.0, shot_noise=False)
    world.stage = StageImperfection()
    # A pixel here spans about 3 mm of the wall: texels of 1.5 mm suffice and build 4x faster
    # in each killed process.
    wall = world.planes[0]
    world.planes[0] = wall.model_copy(update={"texture": wall.texture.model_copy(update={"texel_mm": 1.5, "finest_mm": 3.0})})
    world.mount = world.mount.model_copy(update={"offset_mm": (150.0, 150.0, 150.0)})
    write_model_atomic(folder / "world.json", world)
    config = folder / "rig.toml"
    config.write_text(f'[stage]\nsettle_s = 0.0\n\n[fake]\nworld = "{folder / "world.json"}"\n\n[plan]\ngroups = {groups}\n')
    return config


def check_consistent(out: Path) -> None:
    """What a kill may leave: records 0..n-1 once each, each naming a complete image."""
    session = SessionDirectory(out)
    if not session.session_json.exists():
        return  # killed while creating it: nothing was recorded
    records = session.frames()
    assert [r.index for r in records] == list(range(len(records)))
    for record in records:
        assert hashlib.sha256((out / record.image).read_bytes()).hexdigest() == record.sha256


def kill_schedule(seed: int, kills: int) -> list[tuple[str, int]]:
    """``kills`` (moment, nth) pairs: the moments in seeded shuffles, each once per round, so
    every moment is struck; the last is always marking-complete (after it nothing is left to
    kill), and nth is drawn among a moment's first occurrences in a run."""
    chooser = random.Random(seed)
    during = [m for m in MOMENTS if m != "marking-complete"]
    moments: list[str] = []
    while len(moments) < kills - 1:
        moments += chooser.sample(during, len(during))
    moments = [*moments[: kills - 1], "marking-complete"]
    return [(m, chooser.randint(1, OCCURRENCES.get(m, FRAME_MOMENT_OCCURRENCES))) for m in moments]


def kill_and_resume(plan: Path, config: Path, out: Path, seed: int, kills_wanted: int) -> list[str]:
    """Runs the acquisition under the harness, killed as ``kill_schedule`` says and checked
    after every kill, then resumes it to the end; returns the moments that struck (fewer
    than scheduled when the plan ran out first)."""
    struck: list[str] = []
    environment = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    for moment, nth in kill_schedule(seed, kills_wanted):
        result = subprocess.run(
            [sys.executable, str(HARNESS), moment, str(nth), *acquire_arguments(plan, config, out)],
            capture_output=True,
            text=True,
            timeout=120,
            env=environment,
        )
        if result.returncode == 0:
            assert "session complete" in result.stdout
            return struck
        assert result.returncode == SIGKILLED, f"{moment} {nth}: exit {result.returncode}\n{result.stdout}\n{result.stderr}"
        struck.append(moment)
        check_consistent(out)
    result = runner.invoke(app, acquire_arguments(plan, config, out))
    assert result.exit_code == 0, result.output
    return struck


def acquire_arguments(plan: Path, config: Path, out: Path) -> list[str]:
    """A new acquisition, or a resume once session.json exists (a kill during the creation
    leaves none: the acquisition is started again)."""
    started = (out / "session.json").exists()
    return ["acquire", str(plan), "--out", str(out), "--config", str(config), "--dry-run", *(["--resume"] if started else [])]


@functools.lru_cache(maxsize=4)
def calibration(session: Path) -> dict:
    """What ``rig calibrate --json`` prints, less when it ran (once per complete session:
    the benchmark compares many against one reference)."""
    result = runner.invoke(app, ["calibrate", str(session), "--json"])
    assert result.exit_code == 0, result.output
    printed = json.loads(result.stdout)
    printed.pop("created")
    return printed


def plan_and_reference(folder: Path, groups: int = 6) -> tuple[Path, Path, Path]:
    """(config, plan, an uninterrupted session of it) in ``folder``."""
    config = noise_free_config(folder, groups)
    plan = folder / "plan.json"
    result = runner.invoke(app, ["plan", "selfcal", "--out", str(plan), "--config", str(config), "--seed", "3"])
    assert result.exit_code == 0, result.output
    reference = folder / "reference"
    result = runner.invoke(app, ["acquire", str(plan), "--out", str(reference), "--config", str(config), "--dry-run"])
    assert result.exit_code == 0, result.output
    return config, plan, reference


def differences(reference: Path, resumed: Path) -> list[str]:
    """How a killed-and-resumed session differs from the uninterrupted one (nothing, when
    every kill was survived): records, images, leftovers, status, calibration."""
    found = []
    if leftover_temporaries(resumed):
        found.append(f"temporary files left: {leftover_temporaries(resumed)}")
    first, second = SessionDirectory(reference), SessionDirectory(resumed)
    if second.read().status != "complete":
        found.append(f"status {second.read().status}")
    kept = [(r.index, r.image, r.sha256, r.readback_mm) for r in second.frames()]
    if kept != [(r.index, r.image, r.sha256, r.readback_mm) for r in first.frames()]:
        found.append("frame records or images differ")
    if sorted(p.name for p in second.images.iterdir()) != sorted(p.name for p in first.images.iterdir()):
        found.append("images/ holds other files")
    if not found and calibration(resumed) != calibration(reference):
        found.append("the calibrations differ")
    return found
