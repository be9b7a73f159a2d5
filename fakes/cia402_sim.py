"""CiA 402 drives simulated on python-can's virtual bus, one canopen LocalNode per axis.

Written from the CiA 402 profile (device control state machine, profile position and
homing modes), not from the driver: the driver talks to these nodes through canopen's
BaseNode402 over SDO, exactly as it would to a real drive. The object dictionary is the
generic EDS shipped with the drivers (``drivers/stage/data/cia402_axis.eds``), as a vendor's
EDS describes a real drive. Motion is trapezoidal in counts, at the profile velocity
(0x6081) and acceleration (0x6083). Faults send an EMCY and enter FAULT.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence

import canopen
import numpy as np

from drivers.stage.cia402 import generic_eds
from fakes.motion_profile import StraightMove

# Statusword state bits (CiA 402 table "state coding"), bit 4 (voltage enabled) added where on.
_STATE_BITS = {
    "NOT READY TO SWITCH ON": 0x0000,
    "SWITCH ON DISABLED": 0x0040,
    "READY TO SWITCH ON": 0x0031,
    "SWITCHED ON": 0x0033,
    "OPERATION ENABLED": 0x0037,
    "QUICK STOP ACTIVE": 0x0017,
    "FAULT REACTION ACTIVE": 0x001F,
    "FAULT": 0x0018,
}
REMOTE, TARGET_REACHED, INTERNAL_LIMIT, BIT12, BIT13 = 0x0200, 0x0400, 0x0800, 0x1000, 0x2000
PROFILE_POSITION, HOMING = 1, 6


class _Axis:
    """The drive logic of one node."""

    def __init__(self, simulator: Cia402Simulator, node: canopen.LocalNode, travel_counts: tuple[int, int]) -> None:
        self.simulator, self.node = simulator, node
        self.travel = travel_counts
        self.state = "SWITCH ON DISABLED"
        self.controlword = 0
        self.mode = 0
        self.position = 0.0
        self.target = 0
        self.velocity, self.acceleration = 100_000.0, 1_000_000.0
        self.move: StraightMove | None = None
        self.homing = False
        self.homed = False
        self.homing_error = False
        self.setpoint_ack = False
        self.fault_code = 0
        self.faults: dict[str, dict] = {}
        self.delay_s = 0.0
        self.writes: list[tuple[int, int]] = []
        node.add_read_callback(self.on_read)
        node.add_write_callback(self.on_write)

    # -- object access --------------------------------------------------------------

    def on_read(self, index: int, subindex: int, od: canopen.objectdictionary.ODVariable) -> int | None:
        with self.simulator.lock:
            self.advance(time.monotonic())
            self.simulator.notify()
            if self.delay_s:
                time.sleep(self.delay_s)
            if index == 0x6041:
                return self.statusword()
            if index == 0x6064:
                return round(self.current(time.monotonic()))
            if index == 0x6061:
                return self.mode
            if index == 0x603F:
                return self.fault_code
            if index == 0x1001:
                return 0x01 if self.state == "FAULT" else 0x00
        return None

    def on_write(self, index: int, subindex: int, od: canopen.objectdictionary.ODVariable, data: bytes) -> None:
        value = od.decode_raw(data)
        with self.simulator.lock:
            self.writes.append((index, int(value)))
            if self.delay_s:
                time.sleep(self.delay_s)
            now = time.monotonic()
            self.advance(now)
            self.simulator.notify()
            if index == 0x6040:
                self.on_controlword(int(value), now)
            elif index == 0x6060:
                self.mode = int(value)
            elif index == 0x607A:
                self.target = int(value)
            elif index == 0x6081:
                self.velocity = float(value)
            elif index == 0x6083:
                self.acceleration = float(value)

    def statusword(self) -> int:
        word = _STATE_BITS[self.state] | REMOTE
        moving = self.move is not None
        if self.state == "OPERATION ENABLED":
            if self.mode == PROFILE_POSITION:
                if not moving:
                    word |= TARGET_REACHED
                if self.setpoint_ack:
                    word |= BIT12
            elif self.mode == HOMING:
                if self.homing_error:
                    word |= BIT13 | TARGET_REACHED
                elif not self.homing and self.homed:
                    word |= BIT12 | TARGET_REACHED
        return word

    # -- the state machine ------------------------------------------------------------

    def on_controlword(self, word: int, now: float) -> None:
        previous, self.controlword = self.controlword, word
        rising = word & ~previous
        state = self.state
        if state == "FAULT":
            if rising & 0x80:
                self.state, self.fault_code = "SWITCH ON DISABLED", 0
            return
        if not word & 0x02:  # disable voltage
            self.state = "SWITCH ON DISABLED"
            self.halt(now, abrupt=True)
        elif not word & 0x04:  # quick stop
            self.state = "QUICK STOP ACTIVE" if state == "OPERATION ENABLED" else "SWITCH ON DISABLED"
            self.halt(now)
        elif word & 0x8F == 0x06:  # shutdown
            if state in ("SWITCH ON DISABLED", "SWITCHED ON", "OPERATION ENABLED"):
                self.state = "READY TO SWITCH ON"
                self.halt(now, abrupt=True)
        elif word & 0x8F == 0x07:  # switch on / disable operation
            if state in ("READY TO SWITCH ON", "OPERATION ENABLED"):
                self.state = "SWITCHED ON"
                self.halt(now)
        elif word & 0x8F == 0x0F and state in ("READY TO SWITCH ON", "SWITCHED ON", "QUICK STOP ACTIVE"):  # enable operation
            self.state = "OPERATION ENABLED"
        if self.state != "OPERATION ENABLED":
            return
        if word & 0x100:
            self.halt(now)
            return
        if rising & 0x10:
            if self.mode == PROFILE_POSITION:
                target = self.target if not word & 0x40 else self.current(now) + self.target
                self.setpoint_ack = True
                self.start(float(target), now)
            elif self.mode == HOMING:
                if "homing_fail" in self.faults:
                    self.faults.pop("homing_fail")
                    self.homing_error, self.homed = True, False
                    return
                self.homing, self.homing_error, self.homed = True, False, False
                self.start(0.0, now)
        if previous & 0x10 and not word & 0x10:
            self.setpoint_ack = False

    def start(self, target: float, now: float) -> None:
        self.position = self.current(now)
        if self.simulator.instant:
            self.position, self.move = target, None
            self.finish()
            return
        self.move = StraightMove(np.array([self.position]), np.array([target]), self.velocity, self.acceleration, now)

    def halt(self, now: float, abrupt: bool = False) -> None:
        if self.move is None:
            return
        if abrupt:
            self.position, self.move = self.current(now), None
        elif self.move.hold_at is None:
            self.move.hold_at = now
        self.homing = False

    def current(self, now: float) -> float:
        return float(self.move.position(now)[0]) if self.move is not None else self.position

    def finish(self) -> None:
        if self.homing:
            self.homing, self.homed, self.position = False, True, 0.0

    def fault(self, code: int, now: float) -> None:
        self.position, self.move = self.current(now), None
        self.homing = False
        self.state, self.fault_code = "FAULT", code
        self.node.emcy.send(code, register=0x01)

    def advance(self, now: float) -> None:
        move = self.move
        if move is None:
            return
        progress = move.travelled(now)[0] / move.length if move.length else 1.0
        for fault in ("fault_mid_move", "limit_hit"):
            if fault in self.faults and move.length and progress >= self.faults[fault].get("at", 0.5):
                options = self.faults.pop(fault)
                self.fault(options.get("code", 0x8611 if fault == "fault_mid_move" else 0x8612), now)
                return
        if move.finished(now):
            self.position, self.move = float(move.position(now)[0]), None
            self.finish()


class Cia402Simulator:
    """Drives with ``node_ids`` on the virtual CAN ``channel``; ``instant`` makes motion take
    no time; ``heartbeat_ms`` starts each node's heartbeat producer; ``listener`` is called
    every 2 ms and on every object access with the positions (counts, in node order), e.g. a
    ``WorldLink``."""

    def __init__(
        self,
        channel: str,
        node_ids: Sequence[int] = (1, 2, 3),
        heartbeat_ms: int = 50,
        instant: bool = False,
        travel_counts: tuple[int, int] = (-10_000_000, 10_000_000),
        listener: Callable[[np.ndarray], None] | None = None,
    ) -> None:
        self.listener = listener
        self.channel, self.instant, self.heartbeat_ms = channel, instant, heartbeat_ms
        self.lock = threading.RLock()
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = 0.1  # closing waits for one cycle of the notifier thread
        self.network.connect(interface="virtual", channel=channel, receive_own_messages=False)
        self.axes: dict[int, _Axis] = {}
        with generic_eds() as eds:
            for node_id in node_ids:
                node = canopen.LocalNode(node_id, str(eds))
                node.set_data(0x1018, 4, (70000 + node_id).to_bytes(4, "little"), check_writable=False)  # its serial number
                self.network.add_node(node)
                self.axes[node_id] = _Axis(self, node, travel_counts)
                node.nmt.state = "PRE-OPERATIONAL"
                if heartbeat_ms:
                    node.nmt.start_heartbeat(heartbeat_ms)
        self._ticker_stop = threading.Event()
        self._ticker = threading.Thread(target=self._tick, daemon=True, name="cia402-sim")
        self._ticker.start()

    def _tick(self) -> None:
        # Faults that strike mid-move must fire even when nobody reads the node.
        while not self._ticker_stop.wait(0.002):
            with self.lock:
                now = time.monotonic()
                for axis in self.axes.values():
                    axis.advance(now)
                self.notify()

    def notify(self) -> None:
        """Tell the listener where the axes are now. Called on every object access too, not
        only by the 2 ms ticker: a driver that read "target reached" must find the world
        there (the world lagged the read-back by up to a tick, 5.5 um once in CI)."""
        if self.listener is not None:
            now = time.monotonic()
            self.listener(np.array([axis.current(now) for axis in self.axes.values()]))

    def inject(self, fault: str, node_id: int | None = None, **options: float) -> None:
        """'fault_mid_move' (code, at), 'limit_hit' (at), 'homing_fail', 'slow_replies'
        (delay_s), 'no_reply' (SDO server silent, heartbeat still on), 'heartbeat_loss'
        (the node falls off the bus), struck at drive ``node_id`` (the first when omitted)."""
        axis = self.axes[next(iter(self.axes)) if node_id is None else node_id]
        if fault in ("fault_mid_move", "limit_hit", "homing_fail"):
            axis.faults[fault] = options
        elif fault == "slow_replies":
            axis.delay_s = options.get("delay_s", 0.2)
        elif fault == "no_reply":
            self.network.unsubscribe(axis.node.sdo.rx_cobid, axis.node.sdo.on_request)
        elif fault == "heartbeat_loss":
            axis.node.nmt.stop_heartbeat()
            self.network.unsubscribe(axis.node.sdo.rx_cobid, axis.node.sdo.on_request)
        else:
            raise ValueError(f"unknown CiA 402 fault {fault!r}")

    def at_rest(self) -> bool:
        now = time.monotonic()
        return all(axis.move is None or axis.move.finished(now) for axis in self.axes.values())

    def close(self) -> None:
        self._ticker_stop.set()
        self._ticker.join(timeout=1.0)
        for axis in self.axes.values():
            axis.node.nmt.stop_heartbeat()
        self.network.disconnect()

    def __enter__(self) -> Cia402Simulator:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
