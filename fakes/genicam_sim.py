"""A GigE Vision camera that shows the simulated world: Aravis's own fake camera (discovery and
register access over GVCP, frames over GVSP, UDP on a loopback address, with its GenICam XML),
its frames rendered from the world at the stage's current pose. A driver talks to it exactly as
to a camera on the network.

GigE Vision fixes the control port (3956), so one simulated camera runs per address: the first
on 127.0.0.1 (the interface ``lo``), a second needs another loopback address on ``lo``
(``ip addr add 127.0.0.2/8 dev lo``, as root). A lock file per address keeps two processes from
starting a camera on the same one."""

from __future__ import annotations

import fcntl
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from drivers.aravis import FILL_CALLBACK, aravis, buffer_bytes, buffer_region, set_fill_callback, shift_buffer_timestamp
from drivers.camera import CameraError
from fakes.render import Renderer
from fakes.world import World

# arv-fake-camera.xml's registers.
SENSOR_WIDTH_REGISTER = 0x11C
SENSOR_HEIGHT_REGISTER = 0x118
WIDTH_REGISTER = 0x100
HEIGHT_REGISTER = 0x104
TRIGGER_SOURCE_REGISTER = 0x304  # of the FrameStart trigger; 1 is Software
TRIGGER_SOFTWARE_REGISTER = 0x30C
SOFTWARE_SOURCE = 1
# PFNC values of the two formats rendered at their own depth; any other is rendered as Mono8.
MONO16 = 0x01100007
NOMINAL_EXPOSURE_US = 10000.0  # the fake camera's default: the world's own exposure
LOCK_TIMEOUT_S = 60.0
# A third of a lossy frame's packets are lost: of a frame of 60 packets or more, all arrive
# with a chance of 1e-10, none with less.
LOSSY_RATIO = 1 / 3


class GenicamSimulator:
    """``with GenicamSimulator(world, serial="SIM0001"):`` serves a GigE Vision camera
    ``Aravis-Fake-SIM0001`` at ``address`` until the block ends. Its sensor is the world
    camera's size; exposure (µs, relative to 10 ms) and gain (raw, as dB) scale the world's
    exposure. ``clock_offset_ns`` sets its device clock that far from the host's (Aravis's fake
    camera stamps frames with the host's real-time clock, as a PTP-synchronised camera
    would); a pair of simulators with different offsets exposes frames that far apart as
    the driver sees it. ``lossy_frames`` lists frames (counted from 0 as they are sent) of
    which the camera loses a third of the packets on the wire, so that none of them arrives
    whole (Aravis's fake camera does not answer packet resend requests, so a lost packet stays
    lost). ``frames_rendered`` counts the frames it filled."""

    def __init__(
        self,
        world: World,
        serial: str = "SIM0001",
        address: str = "127.0.0.1",
        clock_offset_ns: int = 0,
        lossy_frames: frozenset[int] = frozenset(),
    ) -> None:
        self.world = world
        self.clock_offset_ns = clock_offset_ns
        self.lossy_frames = lossy_frames
        self.serial = serial
        self.address = address
        self.frames_rendered = 0
        self._renderers: dict[int, Renderer] = {}
        self._lock = threading.Lock()
        self._fill = FILL_CALLBACK(self._fill_buffer)  # kept: the C side holds only its pointer
        self._lock_file: Any = None
        self._camera: Any = None
        self._line_source: int | None = None  # the line's source value while a line trigger is served

    @property
    def device_id(self) -> str:
        return f"Aravis-Fake-{self.serial}"

    def __enter__(self) -> GenicamSimulator:
        self._hold_address()
        interface = "lo" if self.address == "127.0.0.1" else self.address
        camera = aravis().GvFakeCamera.new(interface, self.serial)
        if not camera.is_running():
            self._release_address()
            raise CameraError(
                f"the GigE Vision simulator cannot serve at {self.address}: the address is not on this machine"
                " (ip addr add ADDRESS/8 dev lo) or its port 3956 is taken"
            )
        self._camera = camera
        fake = camera.get_fake_camera()
        width, height = self.world.camera.width_px, self.world.camera.height_px
        for register, value in (
            (SENSOR_WIDTH_REGISTER, width),
            (SENSOR_HEIGHT_REGISTER, height),
            (WIDTH_REGISTER, width),
            (HEIGHT_REGISTER, height),
        ):
            fake.write_register(register, value)
        self._render(False, 1.0)  # the texture is built now, not during the first trigger
        set_fill_callback(fake, self._fill)
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        if self._camera is not None:
            self._camera.run_dispose()
            self._camera = None
        self._release_address()

    def _fill_buffer(self, buffer: int, _data: int, exposure_us: int, gain: int, pixel_format: int) -> None:
        try:
            with self._lock:
                x, y, width, height = buffer_region(buffer)
                image = self._render(pixel_format == MONO16, exposure_us * 10 ** (gain / 20.0) / NOMINAL_EXPOSURE_US)
                view = image[y : y + height, x : x + width]
                target = np.frombuffer(buffer_bytes(buffer, view.nbytes), dtype=view.dtype).reshape(view.shape)
                target[...] = view
                if self.clock_offset_ns:
                    shift_buffer_timestamp(buffer, self.clock_offset_ns)
                if self._line_source is not None:
                    self._fake().write_register(TRIGGER_SOURCE_REGISTER, self._line_source)  # the line again
                    self._line_source = None
                if self.lossy_frames:
                    # Read by the camera as it sends this frame's packets, after this fill.
                    self._camera.set_property("gvsp-lost-ratio", LOSSY_RATIO if self.frames_rendered in self.lossy_frames else 0.0)
                self.frames_rendered += 1
        except Exception as error:  # an exception must not cross into Aravis's thread
            print(f"GigE Vision simulator: a frame could not be rendered: {error}", flush=True)

    def _fake(self) -> Any:
        return self._camera.get_fake_camera()

    def fire_line(self) -> None:
        """A pulse on the camera's trigger input line: with the camera set to trigger on a line
        it exposes one frame (Aravis's fake camera simulates no input line, so the pulse is
        served as a software trigger, the source set back to the line once the frame is taken)."""
        fake = self._fake()
        _, source = fake.read_register(TRIGGER_SOURCE_REGISTER)
        if source == SOFTWARE_SOURCE or fake.is_in_free_running_mode():
            return  # not waiting for a line: a real camera ignores the pulse too
        with self._lock:
            self._line_source = source
            fake.write_register(TRIGGER_SOURCE_REGISTER, SOFTWARE_SOURCE)
            fake.write_register(TRIGGER_SOFTWARE_REGISTER, 1)

    def on_output(self, output: str, on: bool) -> None:
        """For a stage simulator's output wired to this camera's line: a rising edge fires it."""
        if on:
            self.fire_line()

    def _render(self, sixteen_bit: bool, relative_exposure: float) -> np.ndarray:
        photometry = self.world.photometry.model_copy(
            update={"bit_depth": 16 if sixteen_bit else 8, "exposure": self.world.photometry.exposure * relative_exposure}
        )
        world = self.world.model_copy(update={"photometry": photometry})
        depth = photometry.bit_depth
        if depth not in self._renderers:
            self._renderers[depth] = Renderer(world)
        return self._renderers[depth].render(world)

    def _hold_address(self) -> None:
        path = Path(tempfile.gettempdir()) / f"activecal-gige-{self.address}.lock"
        self._lock_file = open(path, "w")  # noqa: SIM115 - held until close()
        deadline = time.monotonic() + LOCK_TIMEOUT_S
        while True:
            try:
                fcntl.flock(self._lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
                self._lock_file.write(str(os.getpid()))
                self._lock_file.flush()
                return
            except BlockingIOError:
                if time.monotonic() > deadline:
                    self._lock_file.close()
                    self._lock_file = None
                    raise CameraError(
                        f"another GigE Vision simulator has served at {self.address} for over {LOCK_TIMEOUT_S:g} s (rig sim stop?)"
                    ) from None
                time.sleep(0.05)

    def _release_address(self) -> None:
        if self._lock_file is not None:
            fcntl.flock(self._lock_file, fcntl.LOCK_UN)
            self._lock_file.close()
            self._lock_file = None
