"""One acquisition runner for every source: a plan (rig acquire), a script (rig run) and
the wand's capture (rig wand acquire) end interrupted or failed the same way, keep every
frame, refuse a second owner, and resume to the frames an uninterrupted session records."""

from __future__ import annotations

import errno
import os
import signal
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import rig.acquisition.writer
from rig.cli import app
from rig.records import SessionDirectory

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
runner = CliRunner()


@dataclass(frozen=True)
class Source:
    name: str
    frames: int  # records a complete session holds
    images_per_record: int

    def start(self, tmp_path: Path, config: Path, out: Path) -> list[str]:
        if self.name == "plan":
            plan = tmp_path / "plan.json"
            if not plan.exists():
                made = runner.invoke(app, ["plan", "selfcal", "--out", str(plan), "--config", str(config), "--seed", "2"])
                assert made.exit_code == 0, made.output
            return ["acquire", str(plan), "--out", str(out), "--config", str(config), "--dry-run"]
        if self.name == "script":
            return ["run", str(EXAMPLES / "selfcal_script.toml"), "--out", str(out), "--config", str(config), "--dry-run"]
        return ["wand", "acquire", "--out", str(out), "--frames", str(self.frames), "--seed", "3", "--dry-run"]

    def resume(self, config: Path, out: Path) -> list[str]:
        if self.name == "plan":
            return ["acquire", "--resume", "--out", str(out), "--config", str(config)]
        if self.name == "script":
            return ["run", "--resume", "--out", str(out), "--config", str(config)]
        return ["wand", "acquire", "--resume", "--out", str(out)]

    def fingerprint(self, out: Path) -> list[tuple]:
        session = SessionDirectory(out)
        if self.name == "wand":
            return [(r.index, *(view.sha256 for view in r.views)) for r in session.wand_frames()]
        return [(r.index, r.step, r.group, r.role, tuple(r.commanded_mm)) for r in session.frames()]


SOURCES = [Source("plan", 18, 1), Source("script", 21, 1), Source("wand", 24, 2)]


def strike_at_image(monkeypatch: pytest.MonkeyPatch, nth: int, strike) -> None:
    """``strike()`` as the writer writes its ``nth`` image, from the writer's thread (as a
    full disk or the user's Ctrl-C arrives in the middle of an acquisition)."""
    real = rig.acquisition.writer.write_png_atomic
    written = 0

    def counting(path, image):
        nonlocal written
        written += 1
        if written == nth:
            strike()
        return real(path, image)

    monkeypatch.setattr(rig.acquisition.writer, "write_png_atomic", counting)


def full_disk() -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.mark.parametrize("source", SOURCES, ids=[s.name for s in SOURCES])
def test_an_interrupted_session_resumes_to_what_an_uninterrupted_one_records(tmp_path, small_rig_config, monkeypatch, source):
    whole = tmp_path / "whole"
    result = runner.invoke(app, source.start(tmp_path, small_rig_config, whole))
    assert result.exit_code == 0, result.output
    assert len(source.fingerprint(whole)) == source.frames
    cut = tmp_path / "cut"
    with monkeypatch.context() as patch:
        strike_at_image(patch, 4 * source.images_per_record, lambda: os.kill(os.getpid(), signal.SIGINT))
        result = runner.invoke(app, source.start(tmp_path, small_rig_config, cut))
    assert result.exit_code == 130 and "Traceback" not in result.output, result.output
    data = SessionDirectory(cut).read()
    # The command the session says to type is the one that resumes it below.
    resumed_by = f"rig {' '.join(source.resume(small_rig_config, cut))}"
    assert (
        data.status == "interrupted" and data.reason.startswith("SIGINT received") and data.reason.endswith(f"; resume with '{resumed_by}'")
    )
    kept = source.fingerprint(cut)
    assert 4 <= len(kept) < source.frames and kept == source.fingerprint(whole)[: len(kept)]  # every grabbed frame reached the disk
    result = runner.invoke(app, source.resume(small_rig_config, cut))
    assert result.exit_code == 0, result.output
    assert SessionDirectory(cut).read().status == "complete" and source.fingerprint(cut) == source.fingerprint(whole)


@pytest.mark.parametrize("source", SOURCES, ids=[s.name for s in SOURCES])
def test_a_failed_session_says_why_keeps_its_frames_refuses_a_second_owner_and_resumes(tmp_path, small_rig_config, monkeypatch, source):
    out = tmp_path / "session"
    with monkeypatch.context() as patch:
        strike_at_image(patch, 3 * source.images_per_record + 1, full_disk)
        result = runner.invoke(app, source.start(tmp_path, small_rig_config, out))
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    data = SessionDirectory(out).read()
    assert data.status == "failed" and data.reason.startswith("OSError: [Errno 28] No space left on device")
    resumed_by = f"rig {' '.join(source.resume(small_rig_config, out))}"
    assert data.reason.endswith(f"; to go on: free space on the disk, then resume with '{resumed_by}'"), data.reason
    assert [record[0] for record in source.fingerprint(out)] == [0, 1, 2]  # all before the failed write, none after
    with SessionDirectory(out).owned():  # another process acquiring it
        result = runner.invoke(app, source.resume(small_rig_config, out))
    assert result.exit_code == 1 and f"{out} is being acquired by process {os.getpid()}" in result.output, result.output
    assert SessionDirectory(out).read().status == "failed"  # the refused resume changed nothing
    result = runner.invoke(app, source.resume(small_rig_config, out))
    assert result.exit_code == 0, result.output
    assert [record[0] for record in source.fingerprint(out)] == list(range(source.frames))


def test_a_python_session_resumes_only_by_retracing_the_frames_it_kept(tmp_path, small_rig_config):
    from rig.config import load_config
    from rig.records import SessionError
    from rig.scripting import Session

    config, out = load_config(small_rig_config), tmp_path / "python"
    targets = [[-150.0, -150.0, -150.0], [-120.0, -150.0, -150.0], [-120.0, -100.0, -150.0]]

    def program(session: Session, first: list[float], stop_after: int | None = None) -> None:
        session.home()
        for number, target in enumerate([first, *targets[1:]]):
            if number == stop_after:
                raise RuntimeError("the user's program fails here")
            session.move_to(target)
            session.grab()

    with pytest.raises(RuntimeError), Session(out, config, dry_run=True) as session:
        program(session, targets[0], stop_after=2)
    assert SessionDirectory(out).read().status == "failed" and len(SessionDirectory(out).frames()) == 2
    with pytest.raises(SessionError, match="step 3 does not retrace frame 0 of the session"), Session(out, config, resume=True) as session:
        program(session, [-140.0, -150.0, -150.0])  # not the program that started it
    assert len(SessionDirectory(out).frames()) == 2
    with Session(out, config, resume=True) as session:  # a dry run goes on as one
        program(session, targets[0])
    records = SessionDirectory(out).frames()
    assert SessionDirectory(out).read().status == "complete" and [r.commanded_mm for r in records] == targets
    assert np.allclose(records[2].readback_mm, targets[2], atol=0.01)
