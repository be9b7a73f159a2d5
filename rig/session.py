"""Acquisition sessions on disk (format in docs/session-format.md).

A session directory is never inconsistent: ``session.json`` (atomic rewrites) holds the
config snapshot, plan and status; ``frames.jsonl`` gets one fsynced line per frame, written
only after the frame's PNG is complete; ``images/`` holds the frames; ``session.log`` the log.
Ctrl-C or SIGTERM stops the stage and leaves the session ``interrupted``, resumable.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from drivers.camera import Frame
from drivers.stage import NotHomedError, StageError
from drivers.stage.base import Millimetres
from rig.config import RigConfig
from rig.hardware import Rig
from rig.plan import Plan, PlanError, PlanStep, check_plan
from rig.records import FrameRecord, SessionDirectory, SessionError, SessionRecord, require_each_index_once, require_no_unnamed_images
from rig.remedies import failure_reason
from rig.storage import leftover_temporaries, write_png_atomic

__all__ = ["FrameWriter", "Interrupted", "SessionDirectory", "SessionError", "acquire", "create_session", "open_for_resume"]

RESUMABLE = ("interrupted", "failed", "running")

log = logging.getLogger("rig.session")


class Interrupted(Exception):
    """Ctrl-C or SIGTERM during an acquisition."""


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


def create_session(
    root: str | Path,
    config: RigConfig,
    plan: Plan | None,
    dry_run: bool,
    script: dict[str, Any] | None = None,
    resume_hint: str = ", or add --resume to continue it",
) -> SessionDirectory:
    """A new session directory (refusing a non-empty one) for a plan or a script;
    ``resume_hint`` ends the refusal (only commands that can resume offer it)."""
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
        resume_hint=resume_hint if plan is not None else "",
    )
    return session


def open_for_resume(root: str | Path, config: RigConfig) -> tuple[SessionDirectory, Plan, list[FrameRecord]]:
    """Check that an interrupted session can go on: status, config, every recorded frame's
    sha256. Returns the session, its plan and its records."""
    session = SessionDirectory(root)
    data = session.read()
    if data.plan is None:
        raise SessionError(f"{session.root} was a scripted session; scripts are not resumable, run the script again with a new --out")
    if data.status not in RESUMABLE:
        raise SessionError(f"{session.root} is {data.status}; only an interrupted or failed session can be resumed")
    if data.hardware_digest != hardware_digest(config):
        raise SessionError(
            f"{session.root}: the stage, camera or simulated world in the config differ from those the session started"
            " with; resume with the same config (it is saved in session.json)"
        )
    try:  # the plan in session.json is checked again, as a new plan would be
        check_plan(data.plan, config.stage.axes)
    except PlanError as error:
        raise SessionError(f"{session.session_json}: its plan cannot be run: {error}") from None
    if not session.frames_jsonl.exists():
        raise SessionError(f"{session.root} has no frames.jsonl: what was recorded is unknown, so resuming could overwrite it")
    records = session.frames()
    require_each_index_once(
        session, [r.index for r in records], "frames", "the session cannot be continued safely, calibrate what it has or start a new one"
    )
    # The writer makes a frame's image durable, then appends its record: a process killed
    # between the two leaves exactly the next frame's image without a record. That frame was
    # never recorded, so it is taken again; any other unnamed image is not ours to replace.
    in_flight = session.root / image_name(len(records))
    require_no_unnamed_images(session, {str(Path(r.image)) for r in records}, in_flight={image_name(len(records))})
    for record in records:
        session.verify_image(record.image, record.sha256, f"frame {record.index}")
    for leftover in leftover_temporaries(session.root):
        leftover.unlink()
    if in_flight.exists():
        in_flight.unlink()
        log.warning(
            f"{session.root}: frame {len(records)}'s image was written but not its record (the acquisition stopped between"
            " the two); it is taken again"
        )
    return session, data.plan, records


@contextlib.contextmanager
def signals_raise_interrupted() -> Iterator[None]:
    """SIGTERM (and SIGINT) raise Interrupted in the main thread for the duration."""

    def handler(signum: int, frame: FrameType | None) -> None:
        raise Interrupted(signal.Signals(signum).name)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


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


class FrameWriter:
    """Writes frames on a worker thread, in order, so PNG encoding (10-35 ms a frame here)
    overlaps the next move. A frame's record is appended only after its image is durable;
    ``close()`` waits for every queued frame, so nothing grabbed is lost on an interrupt or
    a fault. A write error is re-raised in the acquisition loop."""

    def __init__(self, session: SessionDirectory, depth: int = 4) -> None:
        self._session = session
        self._queue: queue.Queue[tuple[Frame, FrameRecord] | None] = queue.Queue(maxsize=depth)
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="frame-writer", daemon=True)
        self._thread.start()

    def submit(self, frame: Frame, record: FrameRecord) -> None:
        """Queue a frame; its ``image`` is first read on the worker thread (a simulated
        camera may still be rendering it)."""
        if self.error is not None:
            raise self.error
        self._queue.put((frame, record))

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self.error is not None:
                continue
            frame, record = item
            try:
                record.sha256 = write_png_atomic(self._session.root / record.image, frame.image)
                self._session.append(record)
            except BaseException as error:  # handed to the acquisition loop, which re-raises it
                self.error = error

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()
        if self.error is not None:
            raise self.error


def session_logger(session: SessionDirectory) -> logging.Logger:
    logger = logging.getLogger(f"rig.session.{session.root.resolve()}")
    logger.setLevel(logging.INFO)
    if not logger.handlers:
        handler = logging.FileHandler(session.log)
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        logger.addHandler(handler)
    return logger


def acquire(
    session: SessionDirectory,
    plan: Plan,
    rig: Rig,
    records: list[FrameRecord] | None = None,
    on_frame: Callable[[int, int, PlanStep], None] | None = None,
) -> str:
    """Visit every remaining plan step: move, verify, settle, grab, store. Returns the final
    status ('complete', 'interrupted' or 'failed') written to session.json."""
    log = session_logger(session)
    steps = plan.steps()
    done = len(records or [])
    session.update(status="running", reason=None)
    log.info("acquisition %s at frame %d of %d", "resumed" if done else "started", done, len(steps))
    writer = FrameWriter(session)
    index = done
    try:
        with signals_raise_interrupted():
            try:
                check_stage_identity(session, rig)
                status = rig.stage.status()
                if rig.simulator is not None and not status.homed:
                    # A dry run's simulator starts in GRBL's boot lock, as hardware does; the
                    # user asked for the rehearsal, so it is homed for them.
                    log.info("homing the simulated stage")
                    rig.stage.home()
                elif status.alarm:
                    raise StageError(
                        f"the stage is in alarm ({status.alarm}); check the machine, then 'rig stage home' ('rig stage"
                        " unlock' first if homing is refused), and resume with --resume"
                    )
                elif not status.homed:  # a real stage is the user's to home
                    raise NotHomedError("the stage is not homed; run 'rig stage home', then resume with --resume")
                for index in range(done, len(steps)):
                    step = steps[index]
                    started = time.monotonic()
                    read_back = rig.stage.move_to(step.target_mm)
                    frame = rig.camera.grab()
                    record = frame_record(index, index, step.group, step.role, step.move, step.target_mm, read_back, frame)
                    writer.submit(frame, record)
                    log.info(
                        "frame %d group %d %s at %s mm (%.3f s)",
                        index,
                        step.group,
                        step.role,
                        record.readback_mm,
                        time.monotonic() - started,
                    )
                    if on_frame is not None:
                        on_frame(index + 1, len(steps), step)
            finally:
                # Every frame grabbed so far reaches the disk before the status is written.
                writer.close()
    except Interrupted as signal_name:
        stopped = stop_quietly(rig, log, None)
        log.warning("interrupted by %s at frame %d", signal_name, index)
        session.update(status="interrupted", reason=f"{signal_name} received; {stopped}; resume with --resume")
        return "interrupted"
    except Exception as error:  # any failure at all: the stage is stopped and the session says why
        stopped = stop_quietly(rig, log, error)
        log.error("failed: %s", error)
        session.update(status="failed", reason=failure_reason(error, stopped))
        return "failed"
    session.update(status="complete", reason=None)
    log.info("complete: %d frames", len(steps))
    return "complete"


def check_stage_identity(session: SessionDirectory, rig: Rig) -> None:
    """Record what the stage controller says it is when a session starts; on a resume,
    refuse a different one (a swapped controller), whatever port it is plugged into now."""
    identity = rig.stage.identity()
    recorded = session.read().stage_identity
    if recorded is None:
        session.update(stage_identity=identity)
    elif recorded != identity:
        raise SessionError(
            f"the stage controller connected is {identity!r}, the session started with {recorded!r}; connect that"
            " controller (on any port) and resume, or start a new session"
        )


def stop_quietly(rig: Rig, log: logging.Logger, failure: BaseException | None) -> str:
    """Stop the stage on the way out and say what is known of it; a stage that cannot even
    stop is logged, not raised, so the session status is still written."""
    try:
        rig.stage.stop()
    except Exception as error:  # the original failure is what the user needs
        log.error("stop after the failure also failed: %s", error)
        if failure is not None and type(error) is type(failure):
            return "stopping it failed the same way: the stage may still be moving"
        return f"stopping it failed too ({error}): the stage may still be moving"
    return "the stage was stopped"
