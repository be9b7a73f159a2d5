"""Crash safety: ``rig acquire --dry-run`` killed with SIGKILL at seeded moments (start-up,
moves, grabs, half-written images, records, session.json rewrites), resumed after each,
ends as the session an uninterrupted run gives, image for image and digit for digit.

The world is noise-free, so an image is a function of where the stage put the camera and a
resumed frame is byte-identical to the uninterrupted run's (with noise, a re-shot frame
gets fresh noise, as from a real camera). ``benchmarks/crash_safety.py`` runs more kills.
"""

import hashlib
import json
import os
import random
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from fakes.world import CameraModel, Photometry, StageImperfection, default_world
from rig.cli import app
from rig.records import SessionDirectory
from rig.storage import leftover_temporaries, write_model_atomic
from tests.rig.kill_harness import MOMENTS

HARNESS = Path(__file__).with_name("kill_harness.py")
SIGKILLED = -9

runner = CliRunner()


def noise_free_config(folder: Path) -> Path:
    world = default_world(7)
    world.camera = CameraModel(width_px=320, height_px=256, fu=320.0, fv=320.0, skew=0.0, u0=159.5, v0=127.5)
    world.photometry = Photometry(read_noise=0.0, shot_noise=False)
    world.stage = StageImperfection()
    world.mount = world.mount.model_copy(update={"offset_mm": (150.0, 150.0, 150.0)})
    write_model_atomic(folder / "world.json", world)
    config = folder / "rig.toml"
    config.write_text(f'[stage]\nsettle_s = 0.0\n\n[fake]\nworld = "{folder / "world.json"}"\n\n[plan]\ngroups = 6\n')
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


def kill_and_resume(plan: Path, config: Path, out: Path, seed: int, kills_wanted: int) -> list[str]:
    """Runs the acquisition under the harness until ``kills_wanted`` kills have struck (or it
    completes), then resumes it to the end; returns the moments that struck."""
    chooser = random.Random(seed)
    struck: list[str] = []
    environment = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    for _ in range(4 * kills_wanted):
        if len(struck) == kills_wanted:
            break
        moment, nth = chooser.choice(MOMENTS), chooser.randint(1, 2)
        started = (out / "session.json").exists()
        arguments = ["acquire", str(plan), "--out", str(out), "--config", str(config), "--dry-run", *(["--resume"] if started else [])]
        result = subprocess.run(
            [sys.executable, str(HARNESS), moment, str(nth), *arguments], capture_output=True, text=True, timeout=120, env=environment
        )
        if result.returncode == 0:
            assert "session complete" in result.stdout
            return struck
        assert result.returncode == SIGKILLED, f"{moment} {nth}: exit {result.returncode}\n{result.stdout}\n{result.stderr}"
        struck.append(moment)
        check_consistent(out)
    result = runner.invoke(app, ["acquire", "--resume", "--out", str(out), "--config", str(config), "--dry-run"])
    assert result.exit_code == 0, result.output
    return struck


def calibration(session: Path) -> dict:
    """What ``rig calibrate --json`` prints, less when it ran."""
    result = runner.invoke(app, ["calibrate", str(session), "--json"])
    assert result.exit_code == 0, result.output
    printed = json.loads(result.stdout)
    printed.pop("created")
    return printed


def test_sigkill_at_seeded_moments_then_resume_gives_the_uninterrupted_session(tmp_path):
    config = noise_free_config(tmp_path)
    plan = tmp_path / "plan.json"
    assert runner.invoke(app, ["plan", "selfcal", "--out", str(plan), "--config", str(config), "--seed", "3"]).exit_code == 0
    reference = tmp_path / "reference"
    result = runner.invoke(app, ["acquire", str(plan), "--out", str(reference), "--config", str(config), "--dry-run"])
    assert result.exit_code == 0, result.output

    killed = tmp_path / "killed"
    struck = kill_and_resume(plan, config, killed, seed=12, kills_wanted=8)
    assert len(struck) >= 6, struck  # the seeded moments mostly strike before the plan runs out

    assert not leftover_temporaries(killed)
    uninterrupted, resumed = SessionDirectory(reference).frames(), SessionDirectory(killed).frames()
    assert [(r.index, r.image, r.sha256, r.readback_mm) for r in resumed] == [
        (r.index, r.image, r.sha256, r.readback_mm) for r in uninterrupted
    ]
    assert sorted(p.name for p in (killed / "images").iterdir()) == sorted(p.name for p in (reference / "images").iterdir())
    assert SessionDirectory(killed).read().status == "complete"
    assert calibration(killed) == calibration(reference)
