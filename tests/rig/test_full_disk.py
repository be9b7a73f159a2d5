"""A disk that fills up mid-acquisition: the session's own writers (the atomic writer and the
durable line append, through which every byte of a session goes) are given a byte budget,
after which the filesystem answers ENOSPC as a full disk does. The session ends failed with
the reason in words when session.json can still be written, stays resumable when even that
fails, keeps every earlier frame intact, and resumes to complete once space is free.
"""

from __future__ import annotations

import errno
import hashlib

import pytest
from typer.testing import CliRunner

import rig.records
import rig.storage
from rig.cli import app
from rig.records import SessionDirectory

runner = CliRunner()


class FillingDisk:
    """Counts what the session writes; past ``budget`` bytes every write fails with ENOSPC
    (``spare`` bytes more are allowed for small files, as a filesystem's last free blocks)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, budget: int, spare: int = 0) -> None:
        self.budget, self.spare, self.written = budget, spare, 0
        write_bytes, append_line = rig.storage.write_bytes_atomic, rig.storage.append_line_durably

        def spend(path, size: int) -> None:
            allowed = self.budget + (self.spare if size < 10_000 else 0)
            if self.written + size > allowed:
                self.budget = self.written  # full: what is left is the spare, if any
                raise OSError(errno.ENOSPC, "No space left on device", str(path))
            self.written += size

        def bounded_write(path, data: bytes) -> None:
            spend(path, len(data))
            write_bytes(path, data)

        def bounded_append(path, line: str) -> None:
            spend(path, len(line) + 1)
            append_line(path, line)

        monkeypatch.setattr(rig.storage, "write_bytes_atomic", bounded_write)
        monkeypatch.setattr(rig.storage, "append_line_durably", bounded_append)
        monkeypatch.setattr(rig.records, "append_line_durably", bounded_append)


def intact(out) -> list[int]:
    session = SessionDirectory(out)
    records = session.frames()
    for record in records:
        assert hashlib.sha256((out / record.image).read_bytes()).hexdigest() == record.sha256
    return [r.index for r in records]


@pytest.mark.parametrize("session_json_fits", [True, False], ids=["reason-recorded", "even-session.json-fails"])
def test_a_full_disk_ends_the_session_with_its_frames_kept_and_it_resumes_once_space_is_free(
    tmp_path, small_rig_config, monkeypatch, session_json_fits
):
    plan = tmp_path / "plan.json"
    assert runner.invoke(app, ["plan", "selfcal", "--out", str(plan), "--config", str(small_rig_config), "--seed", "2"]).exit_code == 0
    out = tmp_path / "session"
    with monkeypatch.context() as patch:
        FillingDisk(patch, budget=1_200_000, spare=100_000 if session_json_fits else 0)
        result = runner.invoke(app, ["acquire", str(plan), "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    kept = intact(out)
    assert 0 < len(kept) < 18 and kept == list(range(len(kept)))
    data = SessionDirectory(out).read()
    if session_json_fits:
        assert data.status == "failed" and "No space left on device" in data.reason and "free space on the disk" in data.reason
        assert "acquisition failed" in result.output
    else:  # the status could not be written either: still 'running', its owner gone, so resumable
        assert data.status == "running"
        assert "the disk is full writing" in result.output and "--resume" in result.output
    result = runner.invoke(app, ["acquire", "--resume", "--out", str(out), "--config", str(small_rig_config), "--dry-run"])
    assert result.exit_code == 0, result.output
    assert intact(out) == list(range(18)) and SessionDirectory(out).read().status == "complete"
