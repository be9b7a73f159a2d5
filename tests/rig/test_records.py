"""Typed records: they round-trip, their schemas in docs/ are current, and every file the
rig writes is atomic and readable under the user's umask."""

import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from rig.records import ALL_RECORDS, FrameRecord, SessionDirectory, SessionError, SessionRecord, write_schemas
from rig.storage import write_bytes_atomic, write_file_storage_atomic

DOCS_SCHEMAS = Path(__file__).resolve().parents[2] / "docs" / "schemas"


def _fields(schema: dict) -> tuple[list[str], list[str]]:
    # What a reader of a schema relies on; the rest of pydantic's output may vary by version.
    return sorted(schema["properties"]), sorted(schema.get("required", []))


def test_the_schemas_in_docs_are_generated_from_the_models(tmp_path):
    written = write_schemas(tmp_path)
    for path in written:
        shipped = DOCS_SCHEMAS / path.name
        assert shipped.exists(), f"{shipped} missing: run 'python -m rig.records docs/schemas'"
        stale = f"{shipped} is stale: run 'python -m rig.records docs/schemas'"
        assert _fields(json.loads(shipped.read_text())) == _fields(json.loads(path.read_text())), stale
    assert len(written) == len(ALL_RECORDS)


def test_a_session_record_round_trips_and_a_damaged_one_is_named(tmp_path):
    session = SessionDirectory(tmp_path / "s")
    session.create(SessionRecord(dry_run=True, frames_planned=3))
    session.append(
        FrameRecord(
            index=0,
            step=0,
            group=1,
            role="base",
            move=0,
            commanded_mm=[1.0],
            readback_mm=[1.0],
            camera_id="c",
            timestamp=1.5,
            image="images/frame_00000.png",
            sha256="ab",
        )
    )
    assert session.update(status="failed", reason="test").status == "failed"
    assert session.read().reason == "test" and session.frames()[0].group == 1
    with pytest.raises(ValidationError, match="status"):
        session.update(status="exploded")
    assert session.read().status == "failed"  # a bad update writes nothing
    session.frames_jsonl.write_text('{"index": 0}\n')
    with pytest.raises(SessionError, match="line 1 is not a FrameRecord"):
        session.frames()
    with pytest.raises(SessionError, match="missing or does not match its sha256"):
        session.verify_image("images/frame_00000.png", "ab", "frame 0")


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_honour_the_umask(tmp_path, umask, mode):
    previous = os.umask(umask)
    try:
        write_bytes_atomic(tmp_path / "a.bin", b"x")
        write_file_storage_atomic(tmp_path / "camera.yaml", {"camera_matrix": np.eye(3)})
    finally:
        os.umask(previous)
    for name in ("a.bin", "camera.yaml"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == mode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bin", "camera.yaml"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "calibration.json"
    target.write_text("old")

    class Boom:
        def __bytes__(self):
            raise RuntimeError

    with pytest.raises(TypeError):
        write_bytes_atomic(target, Boom())  # type: ignore[arg-type]
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["calibration.json"]


def test_a_wrong_method_is_one_line_naming_the_choices(tmp_path):
    from typer.testing import CliRunner

    from rig.cli import app

    result = CliRunner().invoke(app, ["calibrate", str(tmp_path), "--method", "magic"])
    assert result.exit_code == 1
    assert result.output.strip() == "error: --method must be one of 'linear', 'refined', got 'magic'"


def test_calibrating_the_wrong_kind_or_an_unfinished_session_says_what_to_do(tmp_path):
    from rig.calibration import calibrate_session
    from rig.wand import calibrate_wand_session

    wand = SessionDirectory(tmp_path / "wand")
    wand.create(SessionRecord(kind="wand", dry_run=True, bar_length_mm=750.6))
    with pytest.raises(SessionError, match=r"is a wand session, not a selfcal one; calibrate it with 'rig wand calibrate SESSION'"):
        calibrate_session(wand.root)
    with pytest.raises(SessionError) as unfinished:
        calibrate_wand_session(wand.root)
    assert str(unfinished.value) == f"{wand.root} is running, not complete; finish it with 'rig wand acquire --resume --out {wand.root}'"
