"""``rig sim start``/``stop``: the configured stage's simulator and the fake camera as a
machine that stays on between commands.

``serve`` runs in a background process: the stage simulator on a pseudo-terminal (GRBL and
Zaber; CiA 402's virtual CAN bus lives inside one process, so it cannot be served) moving one
simulated world, and the fake camera rendering that world, handed out frame by frame over a
Unix socket. ``sim.json`` in the state directory says where; every simulated command
(``--dry-run``, the built-in fake rig) then connects its real driver to that pty and grabs
through the socket, so manual commands, acquisitions and scripts see one persistent machine:
homed once, it stays homed; moved, it stays where it was moved.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from multiprocessing.connection import Connection, Listener
from pathlib import Path
from typing import Any

from rig.devices import CAMERA_KINDS, STAGE_KINDS
from rig.errors import SimError
from rig.served import alive, record_path, running, sim_folder
from rig.storage import write_json_atomic

START_TIMEOUT_S = 20.0
STOP_TIMEOUT_S = 10.0


def start(config_path: Path | None) -> dict[str, Any]:
    """Start ``serve`` in the background for the config (the built-in fake rig when None);
    returns its record once it serves. SimError when one already runs or it does not start."""
    from rig.config import load_config

    config = load_config(config_path)
    if STAGE_KINDS[config.stage.driver].serve is None:
        raise SimError(
            f"rig sim serves GRBL and Zaber stages; a {config.stage.driver} simulator runs on an in-process CAN bus,"
            " so use --dry-run, which starts one for each command"
        )
    existing = running()
    if existing is not None:
        raise SimError(
            f"a simulator already runs (process {existing['pid']}, {existing['driver']} on {existing['port']}); 'rig sim stop' first"
        )
    sim_folder().mkdir(parents=True, exist_ok=True)
    arguments = [sys.executable, "-m", "rig.sim", "serve", *([str(Path(config_path).resolve())] if config_path else [])]
    with (sim_folder() / "sim.log").open("w") as log:  # the child keeps its own handle on it
        process = subprocess.Popen(arguments, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        record = running()
        if record is not None and record["pid"] == process.pid:
            return record
        if process.poll() is not None:
            raise SimError(f"the simulator exited at start (code {process.returncode}); see {sim_folder() / 'sim.log'}")
        time.sleep(0.05)
    process.terminate()
    raise SimError(f"the simulator did not start within {START_TIMEOUT_S:g} s; see {sim_folder() / 'sim.log'}")


def stop() -> dict[str, Any] | None:
    """SIGTERM the served simulator and wait for it; its record, or None when none ran."""
    record = running()
    if record is None:
        return None
    os.kill(int(record["pid"]), signal.SIGTERM)
    deadline = time.monotonic() + STOP_TIMEOUT_S
    while alive(int(record["pid"])):
        if time.monotonic() > deadline:
            raise SimError(f"the simulator (process {record['pid']}) did not stop within {STOP_TIMEOUT_S:g} s")
        time.sleep(0.05)
    record_path().unlink(missing_ok=True)
    return record


def serve(config_path: str | None) -> None:
    """The background process: simulator, world and camera until SIGTERM."""
    from fakes.simulator import WiredOutputs
    from rig.config import load_config
    from rig.devices import FakeCameraConfig
    from rig.hardware import simulated_world

    config = load_config(config_path)
    kind = STAGE_KINDS[config.stage.driver]
    assert kind.serve is not None  # start() refuses the others
    world = simulated_world(config)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    with contextlib.ExitStack() as stack:
        simulator = kind.serve(config.stage, config.fake, world, stack)
        # The configured camera's own simulator when its kind has one that can be served
        # (GenICam: commands connect their real driver to it), beside the fake camera every
        # other camera is rehearsed with.
        camera_kind = CAMERA_KINDS[config.camera.driver]
        served_camera, wired = "fake", False
        if camera_kind.serve is not None:
            camera_simulator = camera_kind.serve(config.camera, world, stack)
            served_camera = camera_kind.name
            if kind.trigger_output(config.stage) is not None and isinstance(simulator, WiredOutputs):
                simulator.output_listeners.append(camera_simulator.on_output)
                wired = True
        camera = CAMERA_KINDS["fake"].open(config.camera if camera_kind.simulated else FakeCameraConfig(), world)
        lock = threading.Lock()
        # A socket's path is limited to 107 bytes: a folder of its own under the temporary
        # directory (mode 0700), not the state directory, which may lie deep.
        socket_folder = Path(tempfile.mkdtemp(prefix="rig-sim-"))
        stack.callback(shutil.rmtree, socket_folder, True)
        socket_path = socket_folder / "camera.sock"
        authkey = secrets.token_bytes(16)
        listener = stack.enter_context(Listener(str(socket_path), family="AF_UNIX", authkey=authkey))
        stack.callback(lambda: record_path().unlink(missing_ok=True))
        write_json_atomic(
            record_path(),
            {
                "pid": os.getpid(),
                "driver": config.stage.driver,
                "port": simulator.port,
                "socket": str(socket_path),
                "authkey": authkey.hex(),
                "camera": served_camera,
                "trigger_wired": wired,
            },
        )

        def answer(connection: Connection) -> None:
            with connection:
                while True:
                    try:
                        request = connection.recv()
                    except (EOFError, OSError):
                        return
                    if request != "grab":
                        return
                    with lock:  # one world, one renderer: grabs from two commands take turns
                        frame = camera.grab()
                    connection.send((frame.image, frame.timestamp_s, frame.metadata))

        while True:
            connection = listener.accept()
            threading.Thread(target=answer, args=(connection,), daemon=True).start()


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "serve":
        serve(sys.argv[2] if len(sys.argv) > 2 else None)
