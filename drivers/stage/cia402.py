"""CANopen CiA 402 stage driver: one drive (node) per axis, through canopen's BaseNode402.

The state machine (controlword 0x6040 / statusword 0x6041), operation modes and homing are
canopen's; this driver adds the profile-position set-point handshake (new set-point bit 4,
set-point acknowledge bit 12, target reached bit 10), units (counts per mm from the
config), limits, timeouts and error mapping: EMCY messages become DeviceAlarm with the
drive's error code, a lost heartbeat becomes Disconnected, an unanswered SDO ReplyTimeout.
Objects are accessed by SDO, which every drive supports whatever its PDO mapping.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

import can
import canopen
import numpy as np
from canopen.profiles.p402 import BaseNode402

from drivers.stage.base import AxisLimits, StageBase, StageStatus, move_timeout_s, trapezoid_time_s, units_inside
from drivers.stage.errors import DeviceAlarm, Disconnected, ReplyTimeout, StageError

T = TypeVar("T")

CW_ENABLE = 0x000F
CW_NEW_SETPOINT = 0x0010
CW_CHANGE_IMMEDIATELY = 0x0020
CW_HALT = 0x0100
SW_FAULT = 0x0008
SW_TARGET_REACHED = 0x0400
SW_SETPOINT_ACK = 0x1000
SW_STATE_MASK = 0x006F
SW_OPERATION_ENABLED = 0x0027
PROFILE_POSITION_MODE = 1
NOTIFIER_CYCLE_S = 0.1
HOMING_MODE = 6


@contextlib.contextmanager
def generic_eds() -> Iterator[Path]:
    """The path of the generic CiA 402 axis EDS shipped in this package, for as long as the
    context lasts (a zipped install extracts it to a temporary file)."""
    with resources.as_file(resources.files("drivers.stage") / "data" / "cia402_axis.eds") as path:
        yield path


class _NoSdoFallbackWarnings(logging.Filter):
    # Using SDO for the statusword is this driver's choice, not an accident to warn about.
    def filter(self, record: logging.LogRecord) -> bool:
        return "fallback to SDO" not in record.getMessage()


logging.getLogger("canopen.profiles.p402").addFilter(_NoSdoFallbackWarnings())


def fault_alarm(node_id: int, code: int) -> DeviceAlarm:
    """A drive's fault by its error code (0x603F, or the EMCY that announced it), described the
    same way whichever was read first."""
    description = canopen.emcy.EmcyError(code, 0, b"", 0).get_desc() or "drive fault"
    return DeviceAlarm(f"0x{code:04X}", f"{description} (drive fault)", f"CiA 402 node {node_id}")


@dataclass(frozen=True)
class Cia402Axis:
    """One stage axis on one drive: node id, counts per mm, soft limits (mm), the profile
    speed and acceleration (mm/s, mm/s^2) written to the drive, and the homing method."""

    name: str
    node_id: int
    counts_per_mm: float
    minimum_mm: float
    maximum_mm: float
    speed_mm_s: float = 50.0
    acceleration_mm_s2: float = 500.0
    homing_method: int = 35

    def __post_init__(self) -> None:
        for label, value in (("speed", self.speed_mm_s), ("acceleration", self.acceleration_mm_s2)):
            counts = value * self.counts_per_mm
            if not 0 < counts < 2**32:
                raise ValueError(
                    f"axis {self.name}: {label} {value:g} x {self.counts_per_mm:g} counts/mm = {counts:.3g} counts"
                    " does not fit the drive's unsigned 32-bit object; lower it"
                )


class Cia402Stage(StageBase):
    """``bus`` is a python-can bus or the keyword arguments for one (e.g.
    ``{"interface": "socketcan", "channel": "can0"}``); ``eds`` the drives' EDS file, the
    generic one shipped here when None."""

    def __init__(
        self,
        bus: can.BusABC | dict,
        axes: Sequence[Cia402Axis],
        eds: str | Path | None = None,
        heartbeat_ms: int = 50,
        settle_s: float = 0.05,
        tolerance_mm: float = 0.002,
        sdo_timeout_s: float = 0.3,
        poll_interval_s: float = 0.0,
    ) -> None:
        self.device = "CiA 402"
        self.cia_axes = list(axes)
        self.axes = tuple(a.name for a in self.cia_axes)
        self.limits = [AxisLimits(a.name, a.minimum_mm, a.maximum_mm) for a in self.cia_axes]
        self.settle_s, self.tolerance_mm, self.poll_interval_s = settle_s, tolerance_mm, poll_interval_s
        self.heartbeat_ms = heartbeat_ms
        self.network = canopen.Network()
        # The notifier thread wakes this often; closing waits for it (canopen's 1 s default
        # made every disconnect take a second).
        self.network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
        try:
            if isinstance(bus, dict):
                self.network.connect(**bus)
            else:
                self.network.bus = bus
                self.network.notifier = can.Notifier(bus, self.network.listeners, NOTIFIER_CYCLE_S)
        except (can.CanError, OSError, ValueError) as error:
            raise Disconnected(f"CiA 402: cannot open the CAN bus {bus} ({error})") from error
        self._lock = threading.Lock()
        self._emcy: dict[int, canopen.emcy.EmcyError] = {}
        self._heartbeat: dict[int, float] = {}
        # The last controlword written per node (None: unknown, e.g. after canopen's homing).
        self._controlword: dict[int, int | None] = {}
        self._last_read_back: np.ndarray | None = None
        self.nodes: dict[str, BaseNode402] = {}
        with contextlib.ExitStack() as files:
            eds_path = str(eds) if eds is not None else str(files.enter_context(generic_eds()))
            for axis in self.cia_axes:
                node = BaseNode402(axis.node_id, eds_path)
                node.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
                self.network.add_node(node)
                node.emcy.add_callback(functools.partial(self._on_emcy, axis.node_id))
                node.nmt.add_heartbeat_callback(functools.partial(self._on_heartbeat, axis.node_id))
                self.nodes[axis.name] = node
        # A drive found moving (a killed command's last move) is halted before anything of
        # its motion profile is rewritten.
        self.found_moving = self._sdo(self._halt_if_moving)
        self.warnings = [self.found_moving] if self.found_moving else []
        self._sdo(self._configure)
        self.homed = False

    # -- plumbing ---------------------------------------------------------------------

    def _on_emcy(self, node_id: int, error: canopen.emcy.EmcyError) -> None:
        if error.code:
            with self._lock:
                self._emcy[node_id] = error

    def _on_heartbeat(self, node_id: int, state: int) -> None:
        with self._lock:
            self._heartbeat[node_id] = time.monotonic()

    def _check_bus(self) -> None:
        """DeviceAlarm for a pending EMCY, Disconnected for a node whose heartbeat stopped."""
        with self._lock:
            emcy = dict(self._emcy)
            beats = dict(self._heartbeat)
        for node_id, error in emcy.items():
            raise fault_alarm(node_id, error.code)
        if self.heartbeat_ms:
            limit = 4 * self.heartbeat_ms / 1000.0 + 0.05
            for axis in self.cia_axes:
                seen = beats.get(axis.node_id)
                if seen is not None and time.monotonic() - seen > limit:
                    raise Disconnected(
                        f"CiA 402 node {axis.node_id}: heartbeat lost ({time.monotonic() - seen:.2f} s since the last);"
                        " check the CAN cable, termination and the drive's power"
                    )

    def _sdo(self, action: Callable[..., T], *args: Any) -> T:
        """Run an SDO-based action, mapping canopen's failures to stage errors."""
        try:
            return action(*args)
        except canopen.SdoCommunicationError as error:
            self._check_bus()
            raise ReplyTimeout(
                f"CiA 402: a drive did not answer an SDO request ({error}); check that every drive is powered and on the bus"
            ) from error
        except canopen.SdoAbortedError as error:
            raise StageError(f"CiA 402: the drive refused an object access ({error})") from error

    def _halt_if_moving(self) -> str | None:
        """Halt every drive that is moving as this connection opens; what was found, or None."""
        moving = []
        for axis in self.cia_axes:
            node = self.nodes[axis.name]
            word = node.sdo[0x6041].raw
            enabled = word & SW_STATE_MASK == SW_OPERATION_ENABLED
            if enabled and not word & SW_TARGET_REACHED and node.sdo[0x6061].raw in (PROFILE_POSITION_MODE, HOMING_MODE):
                moving.append(axis)
        if not moving:
            return None
        where = [round(self.nodes[a.name].sdo[0x6064].raw / a.counts_per_mm, 4) for a in moving]
        for axis in moving:
            self.nodes[axis.name].sdo[0x6040].raw = CW_ENABLE | CW_HALT
            self._controlword[axis.node_id] = CW_ENABLE | CW_HALT
        self._wait_halted()
        nodes = ", ".join(str(a.node_id) for a in moving)
        return f"CiA 402: node {nodes} was moving (at {where} mm) when this command connected; it was halted"

    def _configure(self) -> None:
        for axis in self.cia_axes:
            node = self.nodes[axis.name]
            node.sdo[0x1017].raw = self.heartbeat_ms
            node.sdo[0x6081].raw = int(axis.speed_mm_s * axis.counts_per_mm)
            node.sdo[0x6083].raw = int(axis.acceleration_mm_s2 * axis.counts_per_mm)
            node.sdo[0x6084].raw = int(axis.acceleration_mm_s2 * axis.counts_per_mm)
            node.sdo[0x6098].raw = axis.homing_method
            node.nmt.state = "OPERATIONAL"
            self._enable(node)

    def _enable(self, node: BaseNode402) -> None:
        if node.state == "FAULT":
            raise DeviceAlarm(f"0x{node.sdo[0x603F].raw:04X}", "the drive is in FAULT; reset it explicitly", f"CiA 402 node {node.id}")
        try:
            node.state = "OPERATION ENABLED"
        except RuntimeError as error:
            raise StageError(f"CiA 402 node {node.id}: could not enable operation ({error})") from error

    def _set_mode(self, node: BaseNode402, mode: int) -> None:
        node.sdo[0x6060].raw = mode
        deadline = time.monotonic() + node.TIMEOUT_SWITCH_OP_MODE
        while node.sdo[0x6061].raw != mode:
            if time.monotonic() > deadline:
                raise StageError(f"CiA 402 node {node.id}: the drive did not switch to operation mode {mode}")

    # -- the Stage interface ----------------------------------------------------------

    def status(self) -> StageStatus:
        def read() -> tuple[list[int], list[int]]:
            words = [self.nodes[a.name].sdo[0x6041].raw for a in self.cia_axes]
            counts = [self.nodes[a.name].sdo[0x6064].raw for a in self.cia_axes]
            return words, counts

        self._check_bus()
        words, counts = self._sdo(read)
        faults = [f"node {a.node_id}" for a, w in zip(self.cia_axes, words, strict=True) if w & SW_FAULT]
        return StageStatus(
            state="FAULT" if faults else ("IDLE" if all(w & SW_TARGET_REACHED for w in words) else "MOVING"),
            position_mm=np.array([c / a.counts_per_mm for c, a in zip(counts, self.cia_axes, strict=True)]),
            idle=not faults and all(w & SW_TARGET_REACHED for w in words),
            homed=self.homed,
            alarm="fault on " + ", ".join(faults) if faults else None,
        )

    def identity(self) -> str:
        """Vendor and serial number of every drive (identity object 0x1018)."""

        def read() -> str:
            drives = []
            for axis in self.cia_axes:
                identity = self.nodes[axis.name].sdo[0x1018]
                drives.append(f"node {axis.node_id} vendor 0x{identity[1].raw:08X} serial {identity[4].raw}")
            return ", ".join(drives)

        return f"CiA 402 {self._sdo(read)}"

    def position(self) -> np.ndarray:
        self._check_bus()
        return self._sdo(lambda: np.array([self.nodes[a.name].sdo[0x6064].raw / a.counts_per_mm for a in self.cia_axes]))

    def home(self) -> None:
        """Each drive's configured homing method, through canopen's homing routine."""
        travel = max(a.maximum_mm - a.minimum_mm for a in self.cia_axes)
        timeout = move_timeout_s(
            trapezoid_time_s(travel, min(a.speed_mm_s for a in self.cia_axes), min(a.acceleration_mm_s2 for a in self.cia_axes))
        )
        for axis in self.cia_axes:
            node = self.nodes[axis.name]
            if not self._sdo(node.homing, timeout):
                self._check_bus()
                raise DeviceAlarm("homing", "the homing cycle failed or timed out; check the home switch", f"CiA 402 node {axis.node_id}")
            self._sdo(self._set_mode, node, PROFILE_POSITION_MODE)
            self._controlword[axis.node_id] = None
        self.homed = True

    def clear_alarm(self) -> None:
        """Fault reset on every faulted drive: the explicit acknowledgement of an EMCY."""
        for axis in self.cia_axes:
            node = self.nodes[axis.name]
            if self._sdo(lambda n=node: n.state) == "FAULT":
                self._sdo(node.reset_from_fault)
        with self._lock:
            self._emcy.clear()

    def _move_reference(self) -> tuple[bool, np.ndarray | None]:
        if not self.homed:
            return False, None
        self._check_bus()
        # The last verified read-back serves to estimate the move's duration; only the first
        # move after homing or a stop reads the position.
        start = self._last_read_back if self._last_read_back is not None else self.position()
        self._last_read_back = None  # unknown again until this move is verified
        return True, start

    def _move_time_s(self, start_mm: np.ndarray, target_mm: np.ndarray) -> float:
        return max(
            trapezoid_time_s(t - s, a.speed_mm_s, a.acceleration_mm_s2) for t, s, a in zip(target_mm, start_mm, self.cia_axes, strict=True)
        )

    def _send_target(self, target_mm: np.ndarray) -> None:
        self._sdo(
            self._start_moves,
            [units_inside(t, 1.0 / a.counts_per_mm, limits) for t, a, limits in zip(target_mm, self.cia_axes, self.limits, strict=True)],
        )

    def _complete_move(self, target_mm: np.ndarray, timeout_s: float, settle: bool = True, expected_s: float = 0.0) -> np.ndarray:
        self._last_read_back = super()._complete_move(target_mm, timeout_s, settle, expected_s)
        return self._last_read_back

    def _start_moves(self, counts: list[int]) -> None:
        """Profile position: target, new set-point, wait for its acknowledge, release."""
        for axis, count in zip(self.cia_axes, counts, strict=True):
            node = self.nodes[axis.name]
            node.sdo[0x607A].raw = count
            # The drive acts on the rising edge of bit 4: make sure it starts low (homing or
            # a halt may have left it high) and lift the halt bit with it.
            if self._controlword.get(axis.node_id) != CW_ENABLE:
                node.sdo[0x6040].raw = CW_ENABLE
            node.sdo[0x6040].raw = CW_ENABLE | CW_NEW_SETPOINT | CW_CHANGE_IMMEDIATELY
            deadline = time.monotonic() + node.TIMEOUT_SWITCH_STATE_SINGLE
            while not node.sdo[0x6041].raw & SW_SETPOINT_ACK:
                if time.monotonic() > deadline:
                    self._check_bus()
                    raise ReplyTimeout(f"CiA 402 node {axis.node_id}: set-point not acknowledged")
            node.sdo[0x6040].raw = CW_ENABLE
            self._controlword[axis.node_id] = CW_ENABLE

    def _at_rest(self) -> bool:
        self._check_bus()
        words = self._sdo(lambda: [self.nodes[a.name].sdo[0x6041].raw for a in self.cia_axes])
        for axis, word in zip(self.cia_axes, words, strict=True):
            if word & SW_FAULT:
                code = self._sdo(lambda n=self.nodes[axis.name]: n.sdo[0x603F].raw)
                raise fault_alarm(axis.node_id, code)
        return all(word & SW_TARGET_REACHED for word in words)

    def stop(self) -> None:
        """Halt (bit 8): every drive decelerates on its profile and holds position. A drive in
        FAULT has already stopped by its fault reaction, so a fault elsewhere (the usual reason
        to stop) does not keep the healthy drives from being halted and waited for."""

        def halt() -> None:
            for axis in self.cia_axes:
                self.nodes[axis.name].sdo[0x6040].raw = CW_ENABLE | CW_HALT
                self._controlword[axis.node_id] = CW_ENABLE | CW_HALT

        self._last_read_back = None
        self._sdo(halt)
        self._wait_halted()

    def _wait_halted(self) -> None:
        slowest = max(a.speed_mm_s / a.acceleration_mm_s2 for a in self.cia_axes)
        timeout_s = move_timeout_s(slowest, margin_s=0.5)
        deadline = time.monotonic() + timeout_s
        while not self._sdo(self._halted):
            if time.monotonic() > deadline:
                raise ReplyTimeout(f"{self.device}: still moving {timeout_s:.1f} s after the halt")
            if self.poll_interval_s:
                time.sleep(self.poll_interval_s)

    def _halted(self) -> bool:
        """Every drive faulted, at its (halted) target, or in no moving mode (before homing)."""
        for axis in self.cia_axes:
            node = self.nodes[axis.name]
            word = node.sdo[0x6041].raw
            if word & (SW_FAULT | SW_TARGET_REACHED):
                continue
            if node.sdo[0x6061].raw not in (PROFILE_POSITION_MODE, HOMING_MODE):
                continue
            return False
        return True

    def close(self) -> None:
        self.network.disconnect()
