"""Acquisition sessions on disk (format in docs/session-format.md).

A session directory is never inconsistent: ``session.json`` (atomic rewrites) holds the
config snapshot, plan and status; ``frames.jsonl`` gets one fsynced line per frame, written
only after the frame's PNG is complete; ``images/`` holds the frames; ``session.log`` the log.
Ctrl-C or SIGTERM stops the stage and leaves the session ``interrupted``, resumable.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from drivers.camera import Frame
from drivers.stage.base import Millimetres
from rig.config import RigConfig
from rig.plan import Plan, PlanError, check_plan
from rig.records import (
    RESUMABLE,
    FrameRecord,
    SessionDirectory,
    SessionError,
    SessionRecord,
    require_each_index_once,
    require_no_unnamed_images,
)
from rig.storage import leftover_temporaries

__all__ = ["SessionDirectory", "SessionError", "create_session", "open_for_resume"]

log = logging.getLogger("rig.session")


def image_name(index: int) -> str:
    """Where frame ``index``'s image lives, relative to the session directory."""
    return f"images/frame_{index:05d}.png"


def hardware_digest(config: RigConfig) -> str:
    """What must not change between the start of a session and its resume: the stage, the
    camera and the simulated world (plan defaults may, and so may the port a device is on)."""
    from rig.devices import STAGE_KINDS

    relevant = config.model_dump(mode="json", include={"stage", "camera", "fake"})
    # Where a device is plugged in is not what it is: a re-plugged adapter that comes back as
    # ttyUSB1 is the same stage. (Nor is the stage's stated geometry part of the hardware.)
    for location in STAGE_KINDS[config.stage.driver].location_keys:
        relevant["stage"].pop(location, None)
    relevant["stage"].pop("geometry", None)
    if config.fake.world:  # what the simulated world is, not only where its file is
        relevant["fake"]["world_sha256"] = hashlib.sha256(Path(config.fake.world).read_bytes()).hexdigest()
    return hashlib.sha256(json.dumps(relevant, sort_keys=True).encode()).hexdigest()


def resume_command(command: str, root: str | Path, config: RigConfig | None) -> str:
    """The command that continues the session at ``root`` (``command``: 'rig acquire', 'rig
    run' or 'rig wand acquire'), quoted, as a user types it: with the --config it began with
    when that came from a file."""
    where = f" --config {config.source_path}" if config is not None and config.source_path is not None else ""
    return f"'{command} --resume --out {root}{where}'"


def create_session(
    root: str | Path,
    config: RigConfig,
    plan: Plan | None,
    dry_run: bool,
    script: dict[str, Any] | None = None,
    resume_hint: str = ", or add --resume to continue it",
) -> SessionDirectory:
    """A new session directory (refusing a non-empty one) for a plan or a script;
    ``resume_hint`` ends the refusal."""
    session = SessionDirectory(root)
    session.create(
        SessionRecord(
            dry_run=dry_run,
            config=config.model_dump(mode="json"),
            hardware_digest=hardware_digest(config),
            plan=plan,
            script=script,
            frames_planned=len(plan.steps()) if plan else None,
        ),
        resume_hint=resume_hint,
    )
    return session


def open_for_resume(session: SessionDirectory, config: RigConfig, dry_run: bool) -> tuple[SessionRecord, Plan, list[FrameRecord]]:
    """Check that an interrupted plan session can go on: status, config, dry run, every
    recorded frame's sha256. Returns its record, its plan and its frames."""
    data = check_resumable(session, "selfcal", config, dry_run)
    if data.plan is None:
        raise SessionError(f"{session.root} is a scripted session; resume it with 'rig run --resume --out {session.root}'")
    try:  # the plan in session.json is checked again, as a new plan would be
        check_plan(data.plan, config.stage.axes)
    except PlanError as error:
        raise SessionError(f"{session.session_json}: its plan cannot be run: {error}") from None
    return data, data.plan, keep_recorded_frames(session)


def check_resumable(session: SessionDirectory, kind: Literal["selfcal", "wand"], config: RigConfig | None, dry_run: bool) -> SessionRecord:
    """session.json of a session of ``kind`` that may go on (interrupted, failed, or cut off
    while running) with the hardware of ``config`` (None: a wand session, which records none),
    asked for as a ``dry_run`` or not. A session goes on as it began: a dry run on the
    simulators, a real one on the hardware (never the simulators), so the caller takes the
    record's ``dry_run``."""
    data = session.read()
    if data.kind != kind:
        again = "rig wand acquire --resume" if data.kind == "wand" else "rig acquire --resume' or 'rig run --resume"
        raise SessionError(f"{session.root} is a {data.kind} session; resume it with '{again}'")
    if data.status not in RESUMABLE:
        raise SessionError(f"{session.root} is {data.status}; only an interrupted or failed session can be resumed")
    if dry_run and not data.dry_run:
        raise SessionError(f"{session.root} was acquired with the configured hardware; resume it without --dry-run")
    if config is not None and data.hardware_digest != hardware_digest(config):
        raise SessionError(
            f"{session.root}: the stage, camera or simulated world in the config differ from those the session started"
            " with; resume with the same config (it is saved in session.json)"
        )
    if not session.frames_jsonl.exists():
        raise SessionError(f"{session.root} has no frames.jsonl: what was recorded is unknown, so resuming could overwrite it")
    return data


def keep_recorded_frames(session: SessionDirectory) -> list[FrameRecord]:
    """The frames a resumed session keeps, after checking them (``keep_recorded``)."""
    records = session.frames()
    keep_recorded(
        session,
        [r.index for r in records],
        [(r.image, r.sha256, f"frame {r.index}") for r in records],
        {image_name(len(records))},
        "frames",
    )
    return records


def keep_recorded(
    session: SessionDirectory, indices: list[int], images: Sequence[tuple[str, str | None, str]], in_flight: set[str], unit: str
) -> None:
    """Check what a resumed session keeps: its ``unit`` recorded 0 to N-1 once each, each
    image (name, sha256, what it is) as recorded, no image no record names; then clear what a
    stop left half done.

    The writer makes a record's images durable, then appends the record: a process killed
    between the two leaves exactly the next record's images (``in_flight``) without it. That
    frame was never recorded, so it is taken again; any other unnamed image is not ours to replace."""
    require_each_index_once(session, indices, unit, "the session cannot be continued safely, calibrate what it has or start a new one")
    require_no_unnamed_images(session, {str(Path(name)) for name, _, _ in images}, in_flight=in_flight)
    for name, sha256, what in images:
        session.verify_image(name, sha256, what)
    for leftover in leftover_temporaries(session.root):
        leftover.unlink()
    for name in sorted(in_flight):
        if (session.root / name).exists():
            (session.root / name).unlink()
            log.warning(
                f"{session.root}: {name} was written but not its record (the acquisition stopped between the two); it is taken again"
            )


def frame_record(
    index: int,
    step: int,
    group: int | None,
    role: str,
    move: int | None,
    commanded_mm: Millimetres,
    read_back_mm: np.ndarray,
    frame: Frame,
) -> FrameRecord:
    """One line of frames.jsonl (its sha256 is filled in by the writer)."""
    return FrameRecord.model_validate(
        {
            "index": index,
            "step": step,
            "group": group,
            "role": role,
            "move": move,
            "commanded_mm": [float(v) for v in commanded_mm],
            "readback_mm": np.asarray(read_back_mm, float).round(6).tolist(),
            "camera_id": frame.metadata.get("camera_id"),
            "timestamp": frame.timestamp_s,
            "image": image_name(index),
            "device": device_frame(frame.metadata),
        }
    )


def device_frame(metadata: dict) -> dict | None:
    """The device's own account of a frame, from a driver that has one (GenICam)."""
    if "device_timestamp_ns" not in metadata:
        return None
    return {
        "timestamp_ns": metadata["device_timestamp_ns"],
        "frame_id": metadata["device_frame_id"],
        **{key: metadata.get(key) for key in ("exposure_us", "gain_db", "pixel_format", "trigger")},
    }
