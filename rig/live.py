"""``rig camera live``: a focusing aid before the first session. A local page (127.0.0.1 only)
shows the live frame, the sharpness figure with its history and peak, the exposure histogram
and the frame rate, refreshed a few times a second: point the camera, focus until the
sharpness peaks, set the exposure until the histogram stops short of the saturation mark. A
GenICam camera's exposure, gain, pixel format and region are set from the page (the page is
``rig.live_page``).
"""

from __future__ import annotations

import collections
import hmac
import json
import secrets
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import cv2
import numpy as np

from drivers.camera import Adjustable, Camera, CameraError
from rig.live_page import page

HISTOGRAM_BINS = 64
HISTORY_FRAMES = 200  # the sharpness history the page draws, about a minute at its refresh
FPS_FRAMES = 10
MAX_CHANGE_BYTES = 4096


def frame_statistics(image: np.ndarray) -> dict[str, Any]:
    """Sharpness (variance of the Laplacian of the image scaled to [0, 1], the usual focus
    figure: it peaks at best focus), the histogram of levels, and the saturated fraction."""
    full_scale = 65535.0 if image.dtype == np.uint16 else 255.0
    scaled = image.astype(np.float32) / np.float32(full_scale)
    if scaled.ndim == 3:
        scaled = scaled.mean(axis=2)
    histogram, _ = np.histogram(scaled, bins=HISTOGRAM_BINS, range=(0.0, 1.0))
    return {
        "sharpness": float(cv2.Laplacian(scaled, cv2.CV_32F).var() * 1e4),
        "histogram": histogram.tolist(),
        "saturated_percent": float(100.0 * np.mean(scaled >= 0.999)),
        "mean_percent": float(100.0 * scaled.mean()),
        "size": [int(image.shape[1]), int(image.shape[0])],
    }


class LiveView:
    """Serves ``camera`` on http://127.0.0.1:``port``/ (0: a free port) until ``close()``;
    each page refresh grabs one frame. A camera whose settings can be changed
    (``drivers.camera.Adjustable``) gets the page's controls.

    A page that changes a camera's settings is a door, so: it binds 127.0.0.1 only; every
    request must name this server as its Host (127.0.0.1:PORT or localhost:PORT), so a page of
    another site whose name was made to resolve here (DNS rebinding) is refused; and a change
    is a POST of JSON carrying this run's token in the X-Rig-Token header, which only a page
    this server served can read: a cross-site request (a form, or a fetch from another origin,
    which cannot read the token nor send the header without a preflight this server never
    grants) is refused."""

    def __init__(self, camera: Camera, port: int = 0) -> None:
        self.camera = camera
        self.controls = camera if isinstance(camera, Adjustable) else None
        self.token = secrets.token_urlsafe(24)
        self._lock = threading.Lock()
        self._statistics: dict[str, Any] | None = None
        self._sharpness: collections.deque[float] = collections.deque(maxlen=HISTORY_FRAMES)
        self._grabbed_at: collections.deque[float] = collections.deque(maxlen=FPS_FRAMES)
        self.error: str | None = None
        view = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                if not self._from_this_server():
                    return
                path = self.path.split("?")[0]
                if path == "/":
                    self._send(200, "text/html; charset=utf-8", page(view.token).encode())
                elif path == "/frame.png":
                    data = view.grab_png()
                    self._send(200 if data else 503, "image/png" if data else "text/plain", data or (view.error or "").encode())
                elif path == "/stats.json":
                    self._json(200, view.statistics())
                elif path == "/settings.json":
                    self._json(*view.settings())
                else:
                    self._send(404, "text/plain", b"not found")

            def do_POST(self) -> None:
                if not self._from_this_server():
                    return
                if self.path.split("?")[0] != "/settings":
                    self._send(404, "text/plain", b"not found")
                    return
                if not hmac.compare_digest(self.headers.get("X-Rig-Token", ""), view.token):
                    self._json(403, {"error": "a change needs this page's token: reload the page rig camera live printed"})
                    return
                if self.headers.get_content_type() != "application/json":
                    self._json(415, {"error": "a change is JSON (Content-Type: application/json)"})
                    return
                length = int(self.headers.get("Content-Length") or 0)
                if not 0 < length <= MAX_CHANGE_BYTES:
                    self._json(400, {"error": f"a change is at most {MAX_CHANGE_BYTES} bytes of JSON"})
                    return
                try:
                    change = json.loads(self.rfile.read(length))
                except ValueError as error:
                    self._json(400, {"error": f"not JSON: {error}"})
                    return
                self._json(*view.change(change))

            def _from_this_server(self) -> bool:
                host = self.headers.get("Host", "")
                if host not in view.hosts:
                    self._json(403, {"error": f"this page answers to {view.url} only, not to the host {host!r}"})
                    return False
                return True

            def _json(self, code: int, answer: dict[str, Any]) -> None:
                self._send(code, "application/json", json.dumps(answer).encode())

            def _send(self, code: int, kind: str, data: bytes) -> None:
                try:
                    self.send_response(code)
                    self.send_header("Content-Type", kind)
                    self.send_header("Cache-Control", "no-store")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    # The browser went away mid-answer (a closed tab, a reload): nothing to tell.
                    self.close_connection = True

            def log_message(self, format: str, *args: Any) -> None:  # quiet: the terminal shows the URL only
                pass

        # 127.0.0.1 only: the page shows what the camera sees to this machine, no one else.
        self._server = ThreadingHTTPServer(("127.0.0.1", port), Handler)
        bound = self._server.server_address[1]
        self.url = f"http://127.0.0.1:{bound}/"
        self.hosts = {f"127.0.0.1:{bound}", f"localhost:{bound}"}
        self._thread = threading.Thread(target=self._server.serve_forever, name="camera-live", daemon=True)

    def start(self) -> LiveView:
        self._thread.start()
        return self

    def grab_png(self) -> bytes | None:
        with self._lock:  # one grab at a time: a camera is not re-entrant
            try:
                image = self.camera.grab().image
            except Exception as error:  # shown on the page; the server keeps serving
                self.error = f"the camera gave no frame: {error}"
                return None
            self._grabbed_at.append(time.monotonic())
            self._statistics = frame_statistics(image)
            self._sharpness.append(self._statistics["sharpness"])
            ok, encoded = cv2.imencode(".png", image)
            return encoded.tobytes() if ok else None

    def statistics(self) -> dict[str, Any]:
        """The last frame's figures, the sharpness of the last frames and its peak, and the
        frame rate the page is served at."""
        with self._lock:
            latest = self._statistics or {
                "sharpness": 0.0,
                "histogram": [0] * HISTOGRAM_BINS,
                "saturated_percent": 0.0,
                "mean_percent": 0.0,
                "size": [0, 0],
            }
            history = list(self._sharpness)
            times = list(self._grabbed_at)
        rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) >= 2 and times[-1] > times[0] else 0.0
        return {**latest, "sharpness_history": history, "peak_sharpness": max(history, default=0.0), "frames_per_s": rate}

    def settings(self) -> tuple[int, dict[str, Any]]:
        """(HTTP status, the camera's settings and what it offers, or the error)."""
        if self.controls is None:
            return 200, {"adjustable": False, **FIXED_SETTINGS, "camera": str(getattr(self.camera, "camera_id", "camera"))}
        with self._lock:
            try:
                return 200, {"adjustable": True, **self.controls.settings()}
            except CameraError as error:
                return 503, {"error": str(error)}

    def change(self, change: Any) -> tuple[int, dict[str, Any]]:
        """Apply a change the page posted: (HTTP status, the new settings or what was refused)."""
        if self.controls is None:
            return 409, {"error": "this camera's settings are not changed from here (its config sets them)"}
        try:
            values = _parse_change(change)
        except ValueError as error:
            return 400, {"error": str(error)}
        with self._lock:
            try:
                return 200, {"adjustable": True, **self.controls.change_settings(**values)}
            except CameraError as error:
                return 400, {"error": str(error)}

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()


# What the page shows of a camera it cannot set.
FIXED_SETTINGS: dict[str, Any] = {
    "model": "a camera set by its config",
    "serial": "-",
    "trigger": "-",
    "exposure_us": None,
    "gain_db": None,
    "pixel_format": "-",
    "region_px": [],
}


def _parse_change(change: Any) -> dict[str, Any]:
    """The settings a posted change names, typed; ValueError naming what is malformed."""
    if not isinstance(change, dict):
        raise ValueError("a change is a JSON object of exposure_us, gain_db, pixel_format and region_px")
    unknown = set(change) - {"exposure_us", "gain_db", "pixel_format", "region_px"}
    if unknown:
        raise ValueError(f"unknown settings {sorted(unknown)}: the page sets exposure_us, gain_db, pixel_format and region_px")
    values: dict[str, Any] = {}
    for name in ("exposure_us", "gain_db"):
        if change.get(name) is not None:
            if isinstance(change[name], bool) or not isinstance(change[name], int | float) or not np.isfinite(change[name]):
                raise ValueError(f"{name} is a number, not {change[name]!r}")
            values[name] = float(change[name])
    if change.get("pixel_format") is not None:
        if not isinstance(change["pixel_format"], str):
            raise ValueError(f"pixel_format is a name such as Mono8, not {change['pixel_format']!r}")
        values["pixel_format"] = change["pixel_format"]
    if change.get("region_px") is not None:
        region = change["region_px"]
        if not isinstance(region, list) or len(region) != 4 or not all(isinstance(v, int) and not isinstance(v, bool) for v in region):
            raise ValueError(f"region_px is four whole numbers x, y, width, height, not {region!r}")
        values["region"] = tuple(region)
    return values
