"""The camera interface every camera driver (and the fake camera) implements."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from drivers.errors import DeviceError


@dataclass(frozen=True)
class Frame:
    """One grabbed image.

    ``image`` is (H, W) or (H, W, C), uint8 or uint16, as the device delivered it;
    ``timestamp_s`` is the host's monotonic clock at the moment the frame was received;
    ``metadata`` holds what the device knows about it (exposure, gain, device ids, ...).
    """

    image: np.ndarray
    timestamp_s: float
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def bit_depth(self) -> int:
        return 16 if self.image.dtype == np.uint16 else 8


@runtime_checkable
class Camera(Protocol):
    """A source of frames. Exposure and gain are optional device features."""

    def grab(self) -> Frame:
        """Acquire one new frame (never a stale one)."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class LineTriggered(Protocol):
    """A camera that waits on a trigger line: ``grab_fired(fire)`` arms it, calls ``fire`` (which
    pulses the line) and returns the frame that pulse exposed."""

    def grab_fired(self, fire: Callable[[], None]) -> Frame: ...


@runtime_checkable
class Adjustable(Protocol):
    """A camera whose settings can be changed while it is open (``rig camera live``'s controls):
    ``settings()`` is what it has now and what it offers, ``change_settings`` sets what is
    given within what it offers, or raises CameraError naming the refused value (then nothing
    is changed)."""

    def settings(self) -> dict[str, Any]: ...

    def change_settings(
        self,
        exposure_us: float | None = None,
        gain_db: float | None = None,
        pixel_format: str | None = None,
        region: tuple[int, int, int, int] | None = None,
    ) -> dict[str, Any]: ...


class CameraError(DeviceError):
    """A camera could not be opened or delivered no frame."""
