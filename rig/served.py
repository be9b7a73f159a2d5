"""The simulator ``rig sim start`` serves, as the commands that use it see it: where its
record is, whether one runs, and its camera (frames over a Unix socket)."""

from __future__ import annotations

import json
import os
from multiprocessing.connection import Client
from pathlib import Path
from typing import Any

from drivers.camera import CameraError, Frame
from rig.devices.grbl import state_directory


def sim_folder() -> Path:
    return state_directory() / "sim"


def record_path() -> Path:
    return sim_folder() / "sim.json"


def alive(pid: int) -> bool:
    try:  # a simulator this process started is its child: reap it, or it lingers as a zombie
        reaped, _ = os.waitpid(pid, os.WNOHANG)
        if reaped == pid:
            return False
    except ChildProcessError:
        pass
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def running() -> dict[str, Any] | None:
    """The served simulator's record (pid, driver, port, socket), or None when none runs; a
    record left by a simulator that died is removed."""
    path = record_path()
    try:
        record = json.loads(path.read_text())
        pid = int(record["pid"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not alive(pid):
        path.unlink(missing_ok=True)
        return None
    return dict(record)


def served_camera_kind(record: dict[str, Any]) -> str:
    """The kind of camera the served simulator shows its world through (a record written
    before it said so served the fake camera)."""
    return str(record.get("camera", "fake"))


def trigger_wired(record: dict[str, Any]) -> bool:
    """Whether the served stage's trigger output fires the served camera's line."""
    return bool(record.get("trigger_wired", False))


class ServedCamera:
    """Implements ``drivers.camera.Camera``: frames of the served simulator's fake camera,
    which sees the world where the served stage has put it."""

    def __init__(self, record: dict[str, Any]) -> None:
        try:
            self._connection = Client(record["socket"], family="AF_UNIX", authkey=bytes.fromhex(record["authkey"]))
        except OSError as error:
            raise CameraError(f"cannot reach the simulator's camera ({error}); 'rig sim stop', then 'rig sim start'") from error

    def grab(self) -> Frame:
        try:
            self._connection.send("grab")
            image, timestamp_s, metadata = self._connection.recv()
        except (EOFError, OSError) as error:
            raise CameraError(f"the simulator's camera stopped answering ({error}); was 'rig sim stop' run?") from error
        return Frame(image=image, timestamp_s=timestamp_s, metadata=metadata)

    def close(self) -> None:
        self._connection.close()
