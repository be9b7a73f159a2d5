"""Runs the rig CLI and SIGKILLs itself at a chosen moment, as a power cut or the OOM killer
would: ``python kill_harness.py MOMENT N rig-arguments...`` kills the process at the Nth
time it reaches MOMENT (and runs the command to its end when it reaches it fewer times).

The moments are places in the real code path, reached by wrapping the functions that the
acquisition calls there; nothing in the rig knows it is being killed.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable
from typing import Any

MOMENTS = (
    "start-up",  # connecting and homing, before the first frame of this run
    "between-frames",  # a frame handed to the writer, the next move not yet sent
    "during-move",  # the move command sent, the stage on its way
    "during-grab",  # the camera rendering a frame
    "image-half-written",  # the PNG's temporary file written, not yet renamed into place
    "image-written",  # the PNG durable under its name, its record not yet appended
    "record-appended",  # the record durable, the next frame not yet started
    "session-json-rewrite",  # session.json's replacement written, not yet renamed into place
    "marking-complete",  # every frame recorded, the rewrite that says "complete" not yet in place
)
# How many times a run reaches each moment at least (a frame-by-frame moment once a frame):
# a kill is drawn at one of its first occurrences, so that it strikes.
OCCURRENCES = {"start-up": 1, "session-json-rewrite": 1, "marking-complete": 1}
FRAME_MOMENT_OCCURRENCES = 3


def kill() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def main() -> None:
    moment, nth, arguments = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
    if moment not in MOMENTS:
        raise SystemExit(f"unknown moment {moment!r}; one of {', '.join(MOMENTS)}")
    reached = 0

    def count(name: str) -> None:
        nonlocal reached
        if name == moment:
            reached += 1
            if reached == nth:
                kill()

    def wrap(owner: Any, attribute: str, before: str | None = None, after: str | None = None) -> None:
        original: Callable[..., Any] = getattr(owner, attribute)

        def wrapped(*args: Any, **kwargs: Any) -> Any:
            if before:
                count(before)
            result = original(*args, **kwargs)
            if after:
                count(after)
            return result

        setattr(owner, attribute, wrapped)

    import fakes.camera
    import rig.acquisition.writer
    import rig.records
    import rig.storage
    from drivers.stage.grbl import GrblStage  # the built-in fake rig's driver

    wrap(GrblStage, "home", before="start-up")
    wrap(GrblStage, "move_to", before="between-frames")
    wrap(GrblStage, "_send_target", after="during-move")
    wrap(fakes.camera.FakeCamera, "_render", before="during-grab")
    wrap(rig.acquisition.writer, "write_png_atomic", after="image-written")
    wrap(rig.records, "append_line_durably", after="record-appended")

    replace = os.replace

    def replace_counting(source: Any, target: Any, *args: Any, **kwargs: Any) -> None:
        name = os.path.basename(os.fspath(target))
        if name.endswith(".png"):
            count("image-half-written")
        elif name == "session.json":
            with open(source, encoding="utf-8") as replacement:
                count("marking-complete" if '"status": "complete"' in replacement.read() else "session-json-rewrite")
        replace(source, target, *args, **kwargs)

    rig.storage.os.replace = replace_counting  # type: ignore[assignment]

    from rig.cli import app

    sys.argv = ["rig", *arguments]
    app()


if __name__ == "__main__":
    main()
