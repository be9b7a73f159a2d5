"""One session's life while a source's steps run into it."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path
from types import TracebackType
from typing import Generic, Protocol, TypeVar

from rig.acquisition.signals import Interrupted, signals_raise_interrupted
from rig.acquisition.writer import FrameWriter
from rig.records import SessionDirectory
from rig.remedies import failure_reason

Devices = TypeVar("Devices")


class Source(Protocol[Devices]):
    """Where a kind of session's steps come from, and what it knows of its devices."""

    def go_on(self, root: Path) -> str:
        """How to go on after an interrupt or a failure, as the session's reason ends: the
        command that resumes the session at ``root``."""
        ...

    def resume(self, session: SessionDirectory) -> int:
        """Check, under the session's lock, that what the session kept can be continued
        (SessionError if not; nothing is changed then); the frames it holds."""
        ...

    def connect(self) -> AbstractContextManager[Devices]: ...

    def start(self, acquisition: Acquisition[Devices]) -> None:
        """What must hold before the first step (the stage homed, the same controller)."""
        ...

    def stop(self, devices: Devices, failure: BaseException | None, log: logging.Logger) -> str:
        """Stop whatever moves, without raising, on the way out after ``failure`` (None for an
        interrupt); what became of it, in words ('' if nothing moves)."""
        ...


def session_logger(session: SessionDirectory) -> logging.Logger:
    logger = logging.getLogger(f"rig.session.{session.root.resolve()}")
    logger.setLevel(logging.INFO)
    if not logger.handlers:
        handler = logging.FileHandler(session.log)
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        logger.addHandler(handler)
    return logger


class Acquisition(Generic[Devices]):
    """A session acquiring: entered, it holds the session's lock, turns SIGINT and SIGTERM
    into Interrupted, checks a resume (``resume``), connects the source's devices and starts
    a frame writer; on the way out every grabbed frame reaches the disk, anything moving is
    stopped, and the session ends ``complete``, ``interrupted`` or ``failed`` with its reason.
    Exceptions are not swallowed (``run`` turns them into the status)."""

    def __init__(self, session: SessionDirectory, source: Source[Devices], resume: bool = False) -> None:
        self.session, self.source, self.resuming = session, source, resume
        self.status: str | None = None  # set once the session's end is recorded
        self.kept = 0  # frames the session held when this acquisition began
        self.log = session_logger(session)
        self._stack = contextlib.ExitStack()
        self._devices: Devices | None = None
        self._writer: FrameWriter | None = None

    @property
    def devices(self) -> Devices:
        assert self._devices is not None, "the devices are connected once the acquisition is entered"
        return self._devices

    @property
    def writer(self) -> FrameWriter:
        assert self._writer is not None, "the writer starts once the acquisition is entered"
        return self._writer

    def __enter__(self) -> Acquisition[Devices]:
        stack = self._stack
        try:
            stack.enter_context(self.session.owned())
            stack.enter_context(signals_raise_interrupted())
            try:
                self.kept = self.source.resume(self.session) if self.resuming else 0
            except Interrupted as error:
                self._end(error, starting=True)
                raise
            # From here on the session says how it ended, even during start-up (connecting,
            # homing) before the first step.
            self.session.update(status="running", reason=None)
            self.log.info("acquisition %s at frame %d", "resumed" if self.kept else "started", self.kept)
            try:
                self._devices = stack.enter_context(self.source.connect())
                self.source.start(self)
            except BaseException as error:
                self._end(error, starting=True)
                raise
            self._writer = FrameWriter(self.session)
        except BaseException:
            stack.close()
            raise
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, traceback: TracebackType | None) -> None:
        write_error: BaseException | None = None
        try:
            try:
                self.writer.close()  # every frame grabbed so far reaches the disk before the status is written
            except Exception as raised:
                write_error = None if raised is error else raised
            self._end(write_error or error, starting=False)
        finally:
            self._stack.close()
        if write_error is not None:  # a lost frame outranks what ended the steps
            raise write_error from error

    def _end(self, error: BaseException | None, starting: bool) -> None:
        if error is None:
            status, reason = "complete", None
            self.log.info("complete: %d frames", self.session.frame_count())
        elif isinstance(error, Interrupted | KeyboardInterrupt):
            stopped = self._stop(None)
            signal_name = str(error) if isinstance(error, Interrupted) else "SIGINT"
            said = f"{signal_name} received{' during start-up' if starting else ''}"
            status, reason = "interrupted", "; ".join(part for part in (said, stopped, self.source.go_on(self.session.root)) if part)
        else:
            stopped = self._stop(error)
            status, reason = "failed", failure_reason(error, stopped, f"then {self.source.go_on(self.session.root)}")
        if reason is not None:
            self.log.warning("%s: %s", status, reason)
        self.session.update(status=status, reason=reason)
        # Only once it is on disk: a session.json that cannot be written (a full disk) leaves
        # the session 'running', resumable, and the error is the caller's to see.
        self.status = status

    def _stop(self, failure: BaseException | None) -> str:
        if self._devices is None:
            return ""
        return self.source.stop(self._devices, failure, self.log)


def run(acquisition: Acquisition[Devices], steps: Callable[[Acquisition[Devices]], None]) -> str:
    """Run ``steps`` in ``acquisition``; the session's final status ('complete', 'interrupted'
    or 'failed', with its reason in session.json). What refused to start the session (one that
    cannot resume, another process holding it) is raised."""
    try:
        with acquisition:
            steps(acquisition)
    except Exception:
        if acquisition.status is None:
            raise
    assert acquisition.status is not None
    return acquisition.status
