"""A camera fired by the stage: after each move has settled, the stage pulses an output wired to
the camera's trigger input, and the grab takes the frame that pulse exposed. The camera waits
on its line; no frame is taken while the stage moves. Which kinds can do either is on their
kinds (``pulses_output``, ``waits_on_line``), and the config refuses a wiring they cannot."""

from __future__ import annotations

from drivers.camera import Camera, Frame, LineTriggered
from drivers.stage.base import PulsesOutput


class StageTriggeredCamera:
    """Implements ``drivers.camera.Camera``: ``camera`` triggered by ``stage.pulse_output(output)``."""

    def __init__(self, camera: Camera, stage: object, output: str) -> None:
        if not isinstance(camera, LineTriggered) or not isinstance(stage, PulsesOutput):
            raise TypeError(f"{type(stage).__name__} cannot fire {type(camera).__name__} (the config's check should have refused this)")
        self.camera, self._triggered, self.stage, self.output = camera, camera, stage, output

    def grab(self) -> Frame:
        return self._triggered.grab_fired(lambda: self.stage.pulse_output(self.output))

    def close(self) -> None:
        self.camera.close()
