#!/usr/bin/env python
"""The GenICam driver's own time per software-triggered frame, beyond exposure and transfer.

The driver (drivers/genicam.py) grabs from a simulated GigE Vision camera on 127.0.0.1
(fakes/genicam_sim.py: Aravis's fake camera, GVCP and GVSP over UDP, frames rendered from the
default world) at 1024x1024, Mono8 and Mono16. Each grab is timed whole and split into the
wait for the frame (from the trigger until the stream hands the completed buffer over: the
camera's exposure, here its render, and the transfer) and the host's own share: dropping
frames already held, sending the trigger, converting the buffer and building the frame.

Target (exit code 1 when missed): the host's own share, median, under 5 ms a frame.
Run: python benchmarks/camera_overhead.py [--frames 100]
"""

from __future__ import annotations

import argparse
import sys
import time

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import numpy as np

from drivers.genicam import GenicamCamera
from fakes.genicam_sim import GenicamSimulator
from fakes.world import default_world

TARGET_MS = 5.0


class TimedStream:
    """The driver's stream, its waits for a frame timed."""

    def __init__(self, stream) -> None:
        self._stream = stream
        self.waited_s = 0.0

    def timeout_pop_buffer(self, timeout_us: int):
        start = time.perf_counter()
        try:
            return self._stream.timeout_pop_buffer(timeout_us)
        finally:
            self.waited_s += time.perf_counter() - start

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def measure(pixel_format: str, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """(whole grab, host's own share) per frame, ms."""
    world = default_world(0)
    whole, own = [], []
    with GenicamSimulator(world, serial="BENCH1"), GenicamCamera(serial="BENCH1", pixel_format=pixel_format) as camera:
        timed = TimedStream(camera._stream)
        camera._stream = timed
        camera.grab()  # the first frame pays for the stream's set-up
        for _ in range(frames):
            timed.waited_s = 0.0
            start = time.perf_counter()
            frame = camera.grab()
            elapsed = time.perf_counter() - start
            whole.append(1000 * elapsed)
            own.append(1000 * (elapsed - timed.waited_s))
        assert frame.image.shape == (1024, 1024)
    return np.array(whole), np.array(own)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=100)
    arguments, docs = _common.start(parser)
    print(
        f"versions: {_common.versions()}; simulated GigE Vision camera on 127.0.0.1 (Aravis's fake camera), 1024x1024,"
        f" software trigger, {arguments.frames} frames per format after one warm-up frame"
    )
    rows, targets = [], []
    print(f"\n{'format':<8}{'grab median ms':>16}{'grab p90 ms':>13}{'host median ms':>16}{'host p90 ms':>13}")
    for pixel_format in ("Mono8", "Mono16"):
        whole, own = measure(pixel_format, arguments.frames)
        cells = [np.median(whole), np.percentile(whole, 90), np.median(own), np.percentile(own, 90)]
        print(f"{pixel_format:<8}" + "".join(f"{v:>{w}.2f}" for v, w in zip(cells, (16, 13, 16, 13), strict=True)))
        rows.append([pixel_format, *(f"{v:.2f}" for v in cells)])
        targets.append(
            (f"{pixel_format}: the host's own time a frame, median {np.median(own):.2f} ms < {TARGET_MS:g} ms", np.median(own) < TARGET_MS)
        )
    docs.table(["1024x1024", "grab median, ms", "grab p90, ms", "host's own median, ms", "host's own p90, ms"], rows)
    return docs.report_targets(targets)


if __name__ == "__main__":
    sys.exit(main())
