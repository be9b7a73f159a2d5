"""``rig camera ...``: what cameras this machine sees, one frame, the live view."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from drivers.camera import Frame
from rig.app.errors import Failure
from rig.config import RigConfig
from rig.devices import CAMERA_KINDS, Discovery


def discover_cameras() -> list[Discovery]:
    """Every camera kind's own account of the devices it finds (python-can's
    ``_detect_available_configs``: each backend looks for its own)."""
    return [kind.discover() for kind in CAMERA_KINDS.values() if kind.discover is not None]


def feature_lines(found: Discovery) -> list[tuple[str, list[str]]]:
    """Each found device's feature tree, headed by which device it is (for a kind that has
    one to show)."""
    kind = CAMERA_KINDS[found.kind]
    if kind.features is None:
        return []
    from drivers.camera import CameraError

    trees = []
    for device in found.devices:
        name = ", ".join(f"{key} {value}" for key, value in device.items() if value)
        try:
            trees.append((f"{found.kind} camera ({name}): features", kind.features(device)))
        except CameraError as error:
            trees.append((f"{found.kind} camera ({name}): its features cannot be read: {error}", []))
    return trees


def snap(config: RigConfig, out: Path, dry_run: bool) -> Frame:
    from rig.hardware import open_camera
    from rig.storage import write_png_atomic

    with open_camera(config, dry_run=dry_run) as camera:
        frame = camera.grab()
    write_png_atomic(out, frame.image)
    return frame


def live(config: RigConfig, port: int, dry_run: bool, started: Callable[[str], None]) -> None:
    """Serve the live view until Ctrl-C or SIGTERM; ``started`` is told its address."""
    from rig.acquisition import Interrupted, signals_raise_interrupted
    from rig.hardware import open_camera
    from rig.live import LiveView

    with open_camera(config, dry_run=dry_run) as camera:
        try:
            view = LiveView(camera, port).start()
        except OSError as error:
            raise Failure(f"cannot serve on 127.0.0.1:{port} ({error.strerror}); choose another --port") from None
        started(view.url)
        try:
            with signals_raise_interrupted():
                threading.Event().wait()
        except Interrupted:
            pass
        finally:
            view.close()
