"""A camera fired by the stage: after each move has settled, the stage pulses an output wired to
the camera's trigger input, and the grab takes the frame that pulse exposed. The camera waits
on its line (``trigger = "hardware"``); no frame is taken while the stage moves."""

from __future__ import annotations

from drivers.camera import Frame
from drivers.genicam import GenicamCamera, grab_together
from drivers.stage.grbl import GrblStage


class StageTriggeredCamera:
    """Implements ``drivers.camera.Camera``: ``camera`` triggered by ``stage.pulse_output(output)``."""

    def __init__(self, camera: GenicamCamera, stage: GrblStage, output: str) -> None:
        self.camera = camera
        self.stage = stage
        self.output = output

    def grab(self) -> Frame:
        return grab_together([self.camera], fire=lambda: self.stage.pulse_output(self.output))[0]

    def close(self) -> None:
        self.camera.close()
