"""A wand session of the first format (version 1: a pair as left_* and right_* fields) still
reads, resumes and calibrates to the very numbers of the same session in today's format
(views as lists); a version-1 wand_calibration.json reads as its two cameras."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rig.cli import app
from rig.records import SessionDirectory, WandResult

runner = CliRunner()


def as_version_1(root: Path) -> None:
    """Rewrite a session of today's format as version 1 wrote it: its lines, its image names,
    its session.json's version and, if calibrated, its wand_calibration.json."""
    lines = []
    for line in (root / "frames.jsonl").read_text().splitlines():
        record = json.loads(line)
        first, second = record["views"]
        old = {"index": record["index"], "role": "wand"}
        for side, view in (("left", first), ("right", second)):
            name = f"images/{side}_{record['index']:05d}.png"
            (root / view["image"]).rename(root / name)
            old.update({f"{side}_image": name, f"{side}_sha256": view["sha256"]})
        old.update({"left_timestamp_s": first["timestamp_s"], "right_timestamp_s": second["timestamp_s"]})
        old.update({"skew_ms": second["offset_ms"], "skew_timebase": record["skew_timebase"]})
        lines.append(json.dumps(old, separators=(",", ":")))
    (root / "frames.jsonl").write_text("".join(line + "\n" for line in lines))
    session = json.loads((root / "session.json").read_text())
    (root / "session.json").write_text(json.dumps({**session, "schema_version": 1}, indent=2))
    calibration = root / "wand_calibration.json"
    if calibration.exists():
        data = json.loads(calibration.read_text())
        first, second = data.pop("cameras")
        data.update(schema_version=1, image_size=first["image_size"], K_left=first["K"], K_right=second["K"])
        data.update(distortion_left=first["distortion"], distortion_right=second["distortion"], R=second["R"], T_mm=second["T_mm"])
        data["convention"] = "a point X in the left camera's frame is R @ X + T_mm in the right camera's frame"
        calibration.write_text(json.dumps(data, indent=2))


def copy_session(source: Path, target: Path, names: tuple[str, ...] = ("session.json", "frames.jsonl")) -> None:
    (target / "images").mkdir(parents=True)
    for name in names:
        (target / name).write_bytes((source / name).read_bytes())
    for image in (source / "images").iterdir():
        (target / "images" / image.name).write_bytes(image.read_bytes())


def numbers(result: dict) -> dict:
    return {key: result[key] for key in ("cameras", "std", "covariance", "wand_score", "rms_reprojection_px", "frames_used")}


@pytest.fixture(scope="module")
def today(tmp_path_factory):
    """A calibrated dry-run wand session in today's format, and its calibration."""
    out = tmp_path_factory.mktemp("today") / "wand"
    result = runner.invoke(app, ["wand", "acquire", "--out", str(out), "--frames", "40", "--seed", "4", "--dry-run"])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["wand", "calibrate", str(out), "--json"])
    assert result.exit_code == 0, result.output
    return out, json.loads(result.stdout)


def test_a_version_1_session_calibrates_to_the_same_numbers(today, tmp_path):
    out, calibrated = today
    old = tmp_path / "old"
    copy_session(out, old)
    as_version_1(old)
    assert "left_image" in (old / "frames.jsonl").read_text() and not list((old / "images").glob("cam*"))
    records = SessionDirectory(old).wand_frames()
    assert [view.image for view in records[3].views] == ["images/left_00003.png", "images/right_00003.png"]
    assert records[3].views[1].offset_ms == SessionDirectory(out).wand_frames()[3].views[1].offset_ms
    result = runner.invoke(app, ["wand", "calibrate", str(old), "--json"])
    assert result.exit_code == 0, result.output
    assert numbers(json.loads(result.stdout)) == numbers(calibrated)  # to the digit


def test_an_interrupted_version_1_session_resumes_in_todays_format(today, tmp_path):
    out, calibrated = today
    old = tmp_path / "old"
    old.mkdir()
    (old / "images").mkdir()
    kept = (out / "frames.jsonl").read_text().splitlines()[:25]
    (old / "frames.jsonl").write_text("".join(line + "\n" for line in kept))
    for line in kept:
        for view in json.loads(line)["views"]:
            (old / view["image"]).write_bytes((out / view["image"]).read_bytes())
    session = json.loads((out / "session.json").read_text())
    (old / "session.json").write_text(json.dumps({**session, "status": "interrupted", "reason": "SIGINT received"}))
    as_version_1(old)
    (old / "images" / "left_00025.png").write_bytes(b"half a frame")  # the version-1 pair in flight when it stopped
    result = runner.invoke(app, ["wand", "acquire", "--resume", "--out", str(old)])
    assert result.exit_code == 0 and "wand session complete: 40 frame pairs" in result.output, result.output
    assert not (old / "images" / "left_00025.png").exists()
    data = SessionDirectory(old).read()
    assert data.schema_version == 2 and data.status == "complete"
    lines = (old / "frames.jsonl").read_text().splitlines()
    assert all("left_image" in line for line in lines[:25]) and all('"views"' in line for line in lines[25:])
    # A dry run resumed records the frames an uninterrupted one would: the same images, so the same numbers.
    today_hashes = [[view.sha256 for view in r.views] for r in SessionDirectory(out).wand_frames()]
    assert [[view.sha256 for view in r.views] for r in SessionDirectory(old).wand_frames()] == today_hashes
    result = runner.invoke(app, ["wand", "calibrate", str(old), "--json"])
    assert result.exit_code == 0 and numbers(json.loads(result.stdout)) == numbers(calibrated), result.output


def test_a_version_1_wand_calibration_reads_as_its_two_cameras_and_exports_the_same(today, tmp_path):
    out, calibrated = today
    old = tmp_path / "old"
    copy_session(out, old, ("session.json", "frames.jsonl", "wand_calibration.json"))
    as_version_1(old)
    loaded = WandResult.load(old / "wand_calibration.json")
    assert loaded.schema_version == 2 and numbers(loaded.model_dump(mode="json")) == numbers(calibrated)
    for fmt in ("opencv", "kalibr"):
        for session, name in ((out, f"today.{fmt}.yaml"), (old, f"old.{fmt}.yaml")):
            result = runner.invoke(app, ["export", str(session), "--format", fmt, "--out", str(tmp_path / name)])
            assert result.exit_code == 0, result.output
        assert (tmp_path / f"old.{fmt}.yaml").read_bytes() == (tmp_path / f"today.{fmt}.yaml").read_bytes()
