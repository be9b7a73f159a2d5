"""Deadline-bounded line reading over a serial port (pyserial), shared by serial drivers."""

from __future__ import annotations

import termios
import time

import serial

from drivers.stage.errors import Disconnected, PortInUse, ReplyTimeout

MAX_LINE_BYTES = 512


def open_line_link(url: str, baudrate: int, write_timeout_s: float, device: str) -> LineLink:
    """The serial port at ``url`` (a device path or any ``serial_for_url`` URL), held
    exclusively (flock) so that two programs, two rig commands say, can never interleave
    commands to one controller."""
    try:
        port = serial.serial_for_url(url, baudrate=baudrate, timeout=0.05, write_timeout=write_timeout_s, exclusive=True)
    except (serial.SerialException, OSError, ValueError) as error:
        if "exclusively lock" in str(error):
            raise PortInUse(
                f"{device}: {url} is in use by another program (another rig command?); only one may talk to the controller at a time"
            ) from error
        raise Disconnected(f"{device}: cannot open {url} ({error}); check the port name and that nothing else holds it") from error
    return LineLink(port, f"{device} on {url}")


# What a vanished port raises: pyserial's own error, the OS's, and termios.error (not an
# OSError) from tcdrain when a USB adapter is unplugged mid-write.
LINK_ERRORS = (serial.SerialException, OSError, termios.error)


class LineLink:
    """Writes bytes and reads newline-terminated replies, each read bounded by a deadline,
    so a silent device or one that streams garbage without a newline still times out."""

    def __init__(self, port: serial.SerialBase, device: str) -> None:
        self._port = port
        self.device = device
        self._buffer = bytearray()
        self.discarded_bytes = 0

    def write(self, data: bytes) -> None:
        try:
            self._port.write(data)
            self._port.flush()
        except LINK_ERRORS as error:
            raise Disconnected(f"{self.device}: connection lost (writing: {error}); check the cable and power") from error

    def readline(self, deadline: float) -> str:
        """The next line (without its terminator), or ReplyTimeout at ``deadline``
        (time.monotonic)."""
        while True:
            newline = self._buffer.find(b"\n")
            if newline >= 0:
                line = bytes(self._buffer[:newline])
                del self._buffer[: newline + 1]
                return line.decode("ascii", errors="replace").strip("\r")
            if len(self._buffer) > MAX_LINE_BYTES:
                self.discarded_bytes += len(self._buffer)
                self._buffer.clear()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                garbage = (
                    f" ({self.discarded_bytes + len(self._buffer)} bytes without a line end)"
                    if self._buffer or self.discarded_bytes
                    else ""
                )
                raise ReplyTimeout(f"{self.device}: no reply in time{garbage}")
            try:
                self._port.timeout = min(remaining, 0.05)
                chunk = self._port.read(max(1, self._port.in_waiting))
            except LINK_ERRORS as error:
                raise Disconnected(f"{self.device}: connection lost (reading: {error}); check the cable and power") from error
            self._buffer += chunk

    @property
    def pending(self) -> bytes:
        """What arrived without a line end yet."""
        return bytes(self._buffer)

    @property
    def baudrate(self) -> int:
        return int(self._port.baudrate)

    def close(self) -> None:
        self._port.close()
