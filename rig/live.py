"""``rig camera live``: a focusing aid before the first session. A local page (127.0.0.1 only)
shows the live frame, a sharpness figure and the exposure histogram, refreshed a few times a
second: point the camera, focus until the sharpness peaks, set the exposure until the
histogram stops short of the right edge.
"""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import cv2
import numpy as np

from drivers.camera import Camera

HISTOGRAM_BINS = 64
REFRESH_MS = 300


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


PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>rig camera live</title>
<style>
body { font-family: sans-serif; margin: 1em; background: #fafafa; }
#frame { max-width: 70vw; max-height: 80vh; border: 1px solid #888; image-rendering: pixelated; }
.side { display: inline-block; vertical-align: top; margin-left: 1em; }
.figure { font-size: 2em; font-weight: bold; }
canvas { border: 1px solid #888; background: white; }
</style></head>
<body data-updates="0">
<img id="frame" alt="live frame">
<div class="side">
<p>Sharpness<br><span class="figure" id="sharpness">-</span><br>focus until it peaks</p>
<p>Mean level <span id="mean">-</span>%, saturated <span id="saturated">-</span>%</p>
<canvas id="histogram" width="256" height="120"></canvas>
<p>exposure histogram (dark to bright)</p>
<p id="status">connecting...</p>
</div>
<script>
const body = document.body;
async function refresh() {
  try {
    const picture = await fetch("frame.png?t=" + Date.now());
    document.getElementById("frame").src = URL.createObjectURL(await picture.blob());
    const stats = await (await fetch("stats.json")).json();
    document.getElementById("sharpness").textContent = stats.sharpness.toFixed(2);
    document.getElementById("mean").textContent = stats.mean_percent.toFixed(1);
    document.getElementById("saturated").textContent = stats.saturated_percent.toFixed(2);
    const canvas = document.getElementById("histogram"), pen = canvas.getContext("2d");
    const most = Math.max(...stats.histogram, 1), width = canvas.width / stats.histogram.length;
    pen.clearRect(0, 0, canvas.width, canvas.height);
    pen.fillStyle = "#336";
    stats.histogram.forEach((count, bin) => {
      const height = canvas.height * count / most;
      pen.fillRect(bin * width, canvas.height - height, width - 1, height);
    });
    document.getElementById("status").textContent = stats.size[0] + " x " + stats.size[1] + " px, live";
    body.dataset.updates = String(Number(body.dataset.updates) + 1);
  } catch (error) {
    document.getElementById("status").textContent = "no frame: " + error;
  }
  setTimeout(refresh, REFRESH_MS);
}
refresh();
</script></body></html>
""".replace("REFRESH_MS", str(REFRESH_MS))


class LiveView:
    """Serves ``camera`` on http://127.0.0.1:``port``/ (0: a free port) until ``close()``;
    each page refresh grabs one frame."""

    def __init__(self, camera: Camera, port: int = 0) -> None:
        self.camera = camera
        self._lock = threading.Lock()
        self._statistics: dict[str, Any] | None = None
        self.error: str | None = None
        view = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                path = self.path.split("?")[0]
                if path == "/":
                    self._send(200, "text/html; charset=utf-8", PAGE.encode())
                elif path == "/frame.png":
                    data = view.grab_png()
                    self._send(200 if data else 503, "image/png" if data else "text/plain", data or (view.error or "").encode())
                elif path == "/stats.json":
                    self._send(200, "application/json", json.dumps(view.statistics()).encode())
                else:
                    self._send(404, "text/plain", b"not found")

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
        self.url = f"http://127.0.0.1:{self._server.server_address[1]}/"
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
            self._statistics = frame_statistics(image)
            ok, encoded = cv2.imencode(".png", image)
            return encoded.tobytes() if ok else None

    def statistics(self) -> dict[str, Any]:
        with self._lock:
            return self._statistics or {
                "sharpness": 0.0,
                "histogram": [0] * HISTOGRAM_BINS,
                "saturated_percent": 0.0,
                "mean_percent": 0.0,
                "size": [0, 0],
            }

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
