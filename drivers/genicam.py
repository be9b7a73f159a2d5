"""Machine-vision cameras (GigE Vision, USB3 Vision) through Aravis's GenICam layer.

A frame after a move is never a stale one: with the software trigger (the default) every
grab drops what the stream already holds and triggers a new exposure; free-running or on a
hardware line, a grab takes the first frame whose exposure began after the call. Every frame
carries the device's own timestamp and frame id and the settings it was exposed with."""

from __future__ import annotations

import contextlib
import itertools
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from drivers.aravis import aravis, buffer_bytes, device_error, gobject_pointer
from drivers.camera import CameraError, Frame

TriggerMode = Literal["software", "free-running", "hardware"]
# GenICam names a Bayer pattern by its first row, OpenCV by its second.
BAYER_TO_GRAY = {
    "BayerRG8": cv2.COLOR_BayerBG2GRAY,
    "BayerBG8": cv2.COLOR_BayerRG2GRAY,
    "BayerGR8": cv2.COLOR_BayerGB2GRAY,
    "BayerGB8": cv2.COLOR_BayerGR2GRAY,
}
SIXTEEN_BIT = ("Mono10", "Mono12", "Mono14", "Mono16")  # unpacked: one little-endian 16-bit word a pixel
SUPPORTED_FORMATS = ("Mono8", *SIXTEEN_BIT, *BAYER_TO_GRAY, "RGB8")
INCOMPLETE_FRAME_RETRIES = 3


def grab_together(cameras: Sequence[GenicamCamera], fire: Callable[[], None] | None = None) -> list[Frame]:
    """One new frame from each camera, exposed as nearly together as a host can make it: the
    frames each stream already holds are dropped, then the software triggers go out back to
    back (or ``fire`` pulses the hardware line the cameras share), then each frame is
    collected. A frame that came incomplete even after packet resends has the trigger
    repeated for all, three times at most."""
    statuses: list[str] = []
    for _ in range(INCOMPLETE_FRAME_RETRIES):
        requested_ns = time.time_ns()
        for camera in cameras:
            camera._arm()
        if fire is not None:
            fire()
        else:
            for camera in cameras:
                camera._fire()
        collected = [camera._collect(requested_ns) for camera in cameras]
        frames = [frame for frame in collected if isinstance(frame, Frame)]
        if len(frames) == len(cameras):
            return frames
        statuses = [f"{camera.camera_id}: {status}" for camera, status in zip(cameras, collected, strict=True) if isinstance(status, str)]
    raise CameraError(
        f"{INCOMPLETE_FRAME_RETRIES} frames in a row arrived incomplete ({'; '.join(statuses)}) even after packet resends:"
        " check the cable, the MTU and the packet size (docs/hardware.md)"
    )


@dataclass(frozen=True)
class FoundCamera:
    device_id: str
    vendor: str
    model: str
    serial: str
    address: str
    protocol: str


def list_cameras() -> list[FoundCamera]:
    """The GenICam cameras this machine sees now (GigE Vision discovery on every interface,
    and USB3 Vision)."""
    module = aravis()
    module.update_device_list()
    return [
        FoundCamera(
            device_id=module.get_device_id(i),
            vendor=module.get_device_vendor(i) or "",
            model=module.get_device_model(i) or "",
            serial=module.get_device_serial_nbr(i) or "",
            address=module.get_device_address(i) or "",
            protocol=module.get_device_protocol(i) or "",
        )
        for i in range(module.get_n_devices())
    ]


@dataclass(frozen=True)
class Feature:
    """One node of a camera's GenICam feature tree: a category (``value`` None, ``kind``
    "category") or a feature with its value as the camera reports it (None for a command, or
    one that cannot be read now)."""

    depth: int
    name: str
    kind: str
    value: str | None


def feature_tree(serial: str) -> list[Feature]:
    """The feature tree of the camera with ``serial``, from its Root category down, as its
    GenICam XML describes it (opened for reading only: nothing is set or started)."""
    module = aravis()
    found_cameras = list_cameras()
    matching = [c.device_id for c in found_cameras if c.serial == serial]
    if not matching:
        raise CameraError(f"no GenICam camera with serial {serial}: {_describe(found_cameras)}")
    device_id = matching[0]
    try:
        camera = module.Camera.new(device_id)
    except Exception as error:
        raise CameraError(f"cannot open GenICam camera {device_id}: {_error_text(error)}") from None
    genicam = camera.get_device().get_genicam()
    found: list[Feature] = []

    def walk(name: str, depth: int) -> None:
        node = genicam.get_node(name)
        if node is None:
            return
        if isinstance(node, module.GcCategory):
            found.append(Feature(depth, name, "category", None))
            for child in node.get_features() or []:
                walk(child, depth + 1)
            return
        kind = type(node).__name__.removeprefix("Gc")
        value = None
        if not isinstance(node, module.GcCommand):
            try:
                value = str(node.get_value_as_string())
            except Exception:  # a node the camera will not read now (unavailable, write-only)
                value = None
        found.append(Feature(depth, name, kind, value))

    walk("Root", 0)
    del camera
    return found


def _describe(found: list[FoundCamera]) -> str:
    if not found:
        return "no GenICam camera is seen at all: check its power and cable, and for GigE that it is on this machine's subnet (docs/hardware.md)"
    return "seen: " + "; ".join(f"{c.vendor} {c.model} serial {c.serial} at {c.address}" for c in found)


def _error_text(error: Exception) -> str:
    return str(getattr(error, "message", None) or error)


class GenicamCamera:
    """Implements ``drivers.camera.Camera`` for one GenICam device, found by ``serial``,
    ``user_id`` (the DeviceUserID a user wrote into it) or ``address``. Settings left None
    are left as the camera has them."""

    def __init__(
        self,
        *,
        serial: str | None = None,
        user_id: str | None = None,
        address: str | None = None,
        exposure_us: float | None = None,
        gain_db: float | None = None,
        pixel_format: str = "Mono8",
        region: tuple[int, int, int, int] | None = None,
        trigger: TriggerMode = "software",
        trigger_line: str = "Line0",
        bayer: Literal["gray", "raw"] = "gray",
        packet_size: int | None = None,
        frame_timeout_s: float = 2.0,
        buffers: int = 4,
        camera_id: str | None = None,
    ) -> None:
        module = aravis()
        self.trigger = trigger
        self.trigger_line = trigger_line
        self.bayer = bayer
        self.frame_timeout_s = frame_timeout_s
        self._index = itertools.count()
        self._acquiring = False
        self._clock_offset_ns: int | None = None
        self._latch_tried = False
        self._lost = False
        self._buffer_count = buffers
        device_id = self._find(serial, user_id, address)
        try:
            self._camera = module.Camera.new(device_id)
        except Exception as error:
            raise CameraError(f"cannot open GenICam camera {device_id}: {_error_text(error)}") from None
        self.serial = self._camera.get_device_serial_number() or ""
        self.model = f"{self._camera.get_vendor_name() or ''} {self._camera.get_model_name() or ''}".strip()
        self.camera_id = camera_id or f"genicam-{self.serial or device_id}"
        failure = None
        try:
            self._configure(pixel_format, exposure_us, gain_db, region, trigger, trigger_line, packet_size)
            self._start_streaming()
        except CameraError as error:
            failure = str(error)
        except Exception as error:
            failure = f"camera {self.camera_id}: {_error_text(error)}"
        if failure is not None:
            # Raised here, with no traceback holding the device: it is released now, while it
            # still answers (a simulator stopped next), not when the error is finally dropped.
            self.close()
            raise CameraError(failure)

    def _find(self, serial: str | None, user_id: str | None, address: str | None) -> str:
        if sum(value is not None for value in (serial, user_id, address)) != 1:
            raise CameraError("a GenICam camera is chosen by exactly one of serial, user_id and address")
        found = list_cameras()
        for camera in found:
            if (serial is not None and camera.serial == serial) or (address is not None and camera.address == address):
                return camera.device_id
        if user_id is not None:
            for camera in found:
                try:
                    opened = aravis().Camera.new(camera.device_id)
                    if opened.get_string("DeviceUserID") == user_id:
                        del opened
                        return camera.device_id
                except Exception:  # a camera without DeviceUserID, or one another program holds
                    continue
        wanted = f"serial {serial}" if serial is not None else f"user id {user_id}" if user_id is not None else f"address {address}"
        raise CameraError(f"no GenICam camera with {wanted}: {_describe(found)}")

    def _configure(
        self,
        pixel_format: str,
        exposure_us: float | None,
        gain_db: float | None,
        region: tuple[int, int, int, int] | None,
        trigger: TriggerMode,
        trigger_line: str,
        packet_size: int | None,
    ) -> None:
        camera = self._camera
        self._check_pixel_format(pixel_format)
        camera.set_pixel_format_from_string(pixel_format)
        if region is not None:
            self._set_region(*region)
        if exposure_us is not None:
            self._check_exposure(exposure_us)
            self._set_exposure(exposure_us)
        if gain_db is not None:
            self._check_gain(gain_db)
            self._set_gain(gain_db)
        camera.set_acquisition_mode(aravis().AcquisitionMode.CONTINUOUS)
        if trigger == "free-running":
            camera.clear_triggers()
        else:
            source = "Software" if trigger == "software" else trigger_line
            sources = list(camera.dup_available_trigger_sources() or [])
            if source not in sources:
                raise CameraError(
                    f"camera {self.camera_id}: TriggerSource {source} is not offered; it offers {', '.join(sources) or 'none'}"
                )
            camera.set_trigger(source)
        if camera.is_gv_device():
            if packet_size is None:
                camera.gv_auto_packet_size()  # the largest the path to this host carries
            else:
                camera.gv_set_packet_size(packet_size)

    def _start_streaming(self) -> None:
        """A stream with buffers of the current payload (it follows the format and region), and
        the acquisition started."""
        module = aravis()
        self._stream = self._camera.create_stream(None, None)
        if self._camera.is_gv_device():
            # A lost packet is asked for again instead of leaving a hole in the frame.
            self._stream.set_property("packet-resend", module.GvStreamPacketResend.ALWAYS)
        payload = self._camera.get_payload()
        for _ in range(self._buffer_count):
            self._stream.push_buffer(module.Buffer.new_allocate(payload))
        # Read back once: what every frame is exposed with (a register read per frame
        # would cost a GVCP round trip each).
        self._exposed_with: dict[str, float | str] = {
            "exposure_us": self.exposure_us,
            "gain_db": self.gain_db,
            "pixel_format": self.pixel_format,
        }
        self._camera.start_acquisition()
        self._acquiring = True

    def settings(self) -> dict[str, Any]:
        """What the camera has now and what it offers: exposure (us) and gain (dB) with their
        bounds (None where it has no such control), the pixel formats it offers that are read
        here, and the region (x, y, width, height) with the width and height it takes."""
        camera = self._camera
        with self._answering():
            exposure = camera.is_exposure_time_available()
            gain = camera.is_gain_available()
            offered = [f for f in (camera.dup_available_pixel_formats_as_strings() or []) if f in SUPPORTED_FORMATS]
            width, height = camera.get_width_bounds(), camera.get_height_bounds()
            return {
                "camera": self.camera_id,
                "model": self.model,
                "serial": self.serial,
                "exposure_us": self.exposure_us if exposure else None,
                "exposure_bounds_us": list(camera.get_exposure_time_bounds()) if exposure else None,
                "gain_db": self.gain_db if gain else None,
                "gain_bounds_db": list(camera.get_gain_bounds()) if gain else None,
                "pixel_format": self.pixel_format,
                "pixel_formats": offered,
                "region_px": list(self.region),
                "width_bounds_px": [int(width[0]), int(width[1])],
                "height_bounds_px": [int(height[0]), int(height[1])],
                "trigger": self.trigger,
            }

    def change_settings(
        self,
        exposure_us: float | None = None,
        gain_db: float | None = None,
        pixel_format: str | None = None,
        region: tuple[int, int, int, int] | None = None,
    ) -> dict[str, Any]:
        """Set what is given while the camera is open (``drivers.camera.Adjustable``): every
        value is checked against what the camera offers before any is set, so a refused one
        (CameraError, naming it and what is offered) changes nothing; a new format or region
        restarts the stream, whose buffers follow the payload. Returns ``settings()``."""
        camera = self._camera
        with self._answering():
            if exposure_us is not None:
                self._check_exposure(exposure_us)
            if gain_db is not None:
                self._check_gain(gain_db)
            if pixel_format is not None:
                self._check_pixel_format(pixel_format)
            if region is not None:
                self._check_region(*region)
            restream = (pixel_format is not None and pixel_format != self.pixel_format) or (
                region is not None and tuple(region) != self.region
            )
            if restream:
                camera.stop_acquisition()
                self._acquiring = False
                self._stream = None
            if pixel_format is not None:
                camera.set_pixel_format_from_string(pixel_format)
            if region is not None:
                self._set_region(*region)
            if exposure_us is not None:
                self._set_exposure(exposure_us)
            if gain_db is not None:
                self._set_gain(gain_db)
            if restream:
                self._start_streaming()
            else:
                self._exposed_with.update(exposure_us=self.exposure_us, gain_db=self.gain_db)
        return self.settings()

    def _check_exposure(self, exposure_us: float) -> None:
        camera = self._camera
        self._check_bounded("exposure time", "us", exposure_us, camera.is_exposure_time_available, camera.get_exposure_time_bounds)

    def _check_gain(self, gain_db: float) -> None:
        self._check_bounded("gain", "dB", gain_db, self._camera.is_gain_available, self._camera.get_gain_bounds)

    def _set_exposure(self, exposure_us: float) -> None:
        """The exposure time, its auto mode off first (else the camera would change it again)."""
        if self._camera.is_exposure_auto_available():
            self._camera.set_exposure_time_auto(aravis().Auto.OFF)
        self._camera.set_exposure_time(exposure_us)

    def _set_gain(self, gain_db: float) -> None:
        if self._camera.is_gain_auto_available():
            self._camera.set_gain_auto(aravis().Auto.OFF)
        self._camera.set_gain(gain_db)

    def _check_pixel_format(self, pixel_format: str) -> None:
        offered = list(self._camera.dup_available_pixel_formats_as_strings() or [])
        if pixel_format not in offered:
            raise CameraError(f"camera {self.camera_id}: PixelFormat {pixel_format} is not offered; it offers {', '.join(offered)}")
        if pixel_format not in SUPPORTED_FORMATS:
            raise CameraError(
                f"camera {self.camera_id}: PixelFormat {pixel_format} is not read here; use one of {', '.join(f for f in offered if f in SUPPORTED_FORMATS)}"
            )

    def _check_bounded(self, name: str, unit: str, value: float, available: Any, bounds: Any) -> None:
        if not available():
            raise CameraError(f"camera {self.camera_id}: it has no {name} control; leave it unset")
        low, high = bounds()
        if not low <= value <= high:
            raise CameraError(f"camera {self.camera_id}: {name} {value:g} {unit} is outside what it offers, {low:g} to {high:g} {unit}")

    def _set_region(self, x: int, y: int, width: int, height: int) -> None:
        camera = self._camera
        self._check_region(x, y, width, height)
        camera.set_region(x, y, width, height)
        actual = tuple(camera.get_region())
        if actual != (x, y, width, height):
            raise CameraError(
                f"camera {self.camera_id}: region {x},{y} {width}x{height} became {actual[0]},{actual[1]} {actual[2]}x{actual[3]}"
            )

    def _check_region(self, x: int, y: int, width: int, height: int) -> None:
        camera = self._camera
        if x < 0 or y < 0:
            raise CameraError(f"camera {self.camera_id}: a region starts at x, y >= 0, not {x}, {y}")
        for name, value, bounds, increment in (
            ("Width", width, camera.get_width_bounds, camera.get_width_increment),
            ("Height", height, camera.get_height_bounds, camera.get_height_increment),
        ):
            low, high = bounds()
            step = max(1, increment())
            if not low <= value <= high or (value - low) % step:
                raise CameraError(f"camera {self.camera_id}: {name} {value} is not offered; it takes {low} to {high} in steps of {step}")
        sensor_width, sensor_height = camera.get_sensor_size()
        if x + width > sensor_width or y + height > sensor_height:
            raise CameraError(f"camera {self.camera_id}: region {x},{y} {width}x{height} leaves the {sensor_width}x{sensor_height} sensor")

    @property
    def exposure_us(self) -> float:
        return float(self._camera.get_exposure_time())

    @property
    def gain_db(self) -> float:
        return float(self._camera.get_gain())

    @property
    def pixel_format(self) -> str:
        return str(self._camera.get_pixel_format_as_string())

    @property
    def region(self) -> tuple[int, int, int, int]:
        x, y, width, height = self._camera.get_region()
        return int(x), int(y), int(width), int(height)

    def statistics(self) -> dict[str, int]:
        """The stream's counters, by the names Aravis gives them (for GigE Vision among others
        n_missing_packets, n_resend_requests, n_resent_packets, n_completed_buffers)."""
        stream = self._stream
        return {
            stream.get_info_name(i): int(stream.get_info_uint64(i))
            for i in range(stream.get_n_infos())
            if stream.get_info_type(i).name == "guint64"
        }

    def grab_fired(self, fire: Callable[[], None]) -> Frame:
        """The frame a pulse on the trigger line exposes: armed, ``fire()`` pulses the line."""
        return grab_together([self], fire=fire)[0]

    def grab(self) -> Frame:
        return grab_together([self])[0]

    @contextlib.contextmanager
    def _answering(self) -> Iterator[None]:
        """Aravis's errors of a device that stopped answering, as this camera's CameraError."""
        try:
            yield
        except device_error() as error:
            self._lost = True  # nothing answers to be told to stop: closing must not wait on it
            raise CameraError(
                f"camera {self.camera_id} stopped answering ({_error_text(error)}): it was unplugged, lost power, or its link dropped"
            ) from None

    def _arm(self) -> None:
        """Drop the frames the stream already holds: none of them is the next exposure."""
        with self._answering():
            while (buffer := self._stream.try_pop_buffer()) is not None:
                self._stream.push_buffer(buffer)

    def _fire(self) -> None:
        if self.trigger == "software":
            with self._answering():
                self._camera.software_trigger()

    def _collect(self, requested_ns: int) -> Frame | str:
        """The frame begun after ``requested_ns``, or the status of one that came incomplete."""
        with self._answering():
            buffer = self._next_frame_after(requested_ns)
            try:
                status = buffer.get_status()
                return self._frame(buffer) if status == aravis().BufferStatus.SUCCESS else str(status.value_nick)
            finally:
                self._stream.push_buffer(buffer)

    def _next_frame_after(self, requested_ns: int) -> Any:
        """The first frame that began after ``requested_ns`` (host clock): a triggered one, or
        in free-running mode the first whose exposure started after the call."""
        deadline = time.monotonic() + self.frame_timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            buffer = self._stream.timeout_pop_buffer(int(remaining * 1e6))
            if buffer is None:
                break
            if self.trigger == "software" or self._began_after(buffer, requested_ns):
                return buffer
            self._stream.push_buffer(buffer)
        if self.trigger == "hardware":
            raise CameraError(
                f"camera {self.camera_id}: no frame within {self.frame_timeout_s:g} s: nothing fired its trigger line"
                f" ({self.trigger_line}; [stage] trigger_output fires it after each move), or the camera was unplugged"
            )
        raise CameraError(
            f"camera {self.camera_id}: no frame within {self.frame_timeout_s:g} s: the camera was unplugged, lost power,"
            " or its link dropped"
        )

    def _began_after(self, buffer: Any, requested_ns: int) -> bool:
        """Whether the frame's exposure began after ``requested_ns`` on the host's clock."""
        exposed_ns = self._on_host_clock(int(buffer.get_timestamp()), int(buffer.get_system_timestamp()))
        if exposed_ns is None:
            raise CameraError(
                f"camera {self.camera_id}: a {self.trigger} frame cannot be told fresh from stale: the camera's clock"
                ' can be neither latched nor read as this host\'s; use trigger = "software"'
            )
        return exposed_ns >= requested_ns

    def _on_host_clock(self, device_ns: int, arrived_ns: int) -> int | None:
        """A device timestamp on the host's real-time clock: the device clock is related to the
        host's by a latch read once, or is the host's own (a PTP-synchronised camera, the
        simulator: within a second of the arrival); None when neither."""
        if self._clock_offset_ns is None and not self._latch_tried:
            self._latch_tried = True  # once: each try is a few register reads
            self._clock_offset_ns = self._latched_clock_offset_ns()
        if self._clock_offset_ns is None:
            if abs(arrived_ns - device_ns) > 1_000_000_000:
                return None
            self._clock_offset_ns = 0
        return device_ns + self._clock_offset_ns

    def _latched_clock_offset_ns(self) -> int | None:
        """Host time minus device time, from the SFNC or GigE Vision timestamp latch."""
        device = self._camera.get_device()
        for latch, value, frequency in (
            ("TimestampLatch", "TimestampLatchValue", None),
            ("GevTimestampControlLatch", "GevTimestampValue", "GevTimestampTickFrequency"),
        ):
            if device.is_feature_available(latch) and device.is_feature_available(value):
                before = time.time_ns()
                device.execute_command(latch)
                after = time.time_ns()
                ticks = device.get_integer_feature_value(value)
                hertz = device.get_integer_feature_value(frequency) if frequency else 1_000_000_000
                return (before + after) // 2 - int(ticks * 1e9 / hertz)
        return None

    def _frame(self, buffer: Any) -> Frame:
        received = time.monotonic()
        width, height = buffer.get_image_width(), buffer.get_image_height()
        pixel_format = str(self._exposed_with["pixel_format"])
        raw = np.frombuffer(buffer_bytes(gobject_pointer(buffer)), dtype=np.uint8)
        image = self._convert(raw, width, height, pixel_format)
        device_ns, arrived_ns = int(buffer.get_timestamp()), int(buffer.get_system_timestamp())
        metadata = {
            "camera_id": self.camera_id,
            "frame_index": next(self._index),
            "device_frame_id": int(buffer.get_frame_id()),
            "device_timestamp_ns": device_ns,
            "host_timestamp_ns": arrived_ns,
            "exposed_host_ns": self._on_host_clock(device_ns, arrived_ns),
            **self._exposed_with,
            "trigger": self.trigger,
        }
        return Frame(image=image, timestamp_s=received, metadata=metadata)

    def _convert(self, raw: np.ndarray, width: int, height: int, pixel_format: str) -> np.ndarray:
        if pixel_format in SIXTEEN_BIT:
            return raw[: 2 * width * height].view("<u2").reshape(height, width).copy()
        if pixel_format == "RGB8":
            return cv2.cvtColor(raw[: 3 * width * height].reshape(height, width, 3), cv2.COLOR_RGB2GRAY)
        image = raw[: width * height].reshape(height, width).copy()
        if pixel_format in BAYER_TO_GRAY and self.bayer == "gray":
            return cv2.cvtColor(image, BAYER_TO_GRAY[pixel_format])
        return image

    def close(self) -> None:
        camera = getattr(self, "_camera", None)
        if camera is None:
            return
        if self._acquiring and not self._lost:
            with contextlib.suppress(Exception):
                camera.stop_acquisition()
        self._acquiring = False
        # Releasing a GigE device that no longer answers waits out Aravis's register timeouts
        # (about 10 s, in Aravis, holding the interpreter).
        self._stream, self._camera = None, None

    def __enter__(self) -> GenicamCamera:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
