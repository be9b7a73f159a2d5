"""`rig camera live` as a user sees it: the page in headless Chromium refreshes the frame, the
sharpness figure and the histogram; the sharpness figure peaks at focus."""

from __future__ import annotations

import os
import re
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from fakes.camera import FakeCamera
from fakes.world import WorldCamera, default_world
from rig.live import LiveView, frame_statistics
from tests.rig.browser import headless

DOCS = Path(__file__).resolve().parents[2] / "docs"


def small_world(defocus_px: float = 0.0):
    world = default_world(4)
    world.camera = WorldCamera(width_px=320, height_px=256, fu=320.0, fv=320.0, skew=0.0, u0=159.5, v0=127.5)
    world.photometry = world.photometry.model_copy(update={"defocus_px": defocus_px})
    return world


def test_the_sharpness_figure_peaks_at_focus_and_the_histogram_counts_every_pixel():
    figures = []
    for blur in (0.0, 1.5, 4.0):
        image = FakeCamera(small_world(blur)).grab().image
        statistics = frame_statistics(image)
        assert sum(statistics["histogram"]) == image.size
        figures.append(statistics["sharpness"])
    assert figures[0] > figures[1] > figures[2]


def test_the_live_page_refreshes_in_a_browser_and_serves_only_this_machine():
    view = LiveView(FakeCamera(small_world()), port=0).start()
    try:
        assert view.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(view.url + "frame.png", timeout=10) as reply:
            assert reply.read(8) == b"\x89PNG\r\n\x1a\n"
        dom = headless("--virtual-time-budget=3000", "--dump-dom", view.url).stdout
        updates = re.search(r'<body data-updates="(\d+)"', dom)
        assert updates is not None and int(updates.group(1)) >= 2, dom[:400]  # refreshed, more than once
        sharpness = re.search(r'<span class="figure" id="sharpness">([0-9.]+)</span>', dom)
        assert sharpness is not None and float(sharpness.group(1)) > 0, dom[:400]
        assert "320 x 256 px, live" in dom
    finally:
        view.close()
    assert np.isfinite(view.statistics()["sharpness"])


def request(view, path: str, method: str = "GET", host: str | None = None, headers: dict | None = None, body: bytes | None = None):
    """(status, body) of one request to the live view, with the Host header given."""
    import http.client

    address = view.url.split("//")[1].rstrip("/")
    connection = http.client.HTTPConnection(address, timeout=10)
    try:
        connection.putrequest(method, path, skip_host=True)
        connection.putheader("Host", host or address)
        for name, value in (headers or {}).items():
            connection.putheader(name, value)
        connection.putheader("Content-Length", str(len(body or b"")))
        connection.endheaders(body)
        reply = connection.getresponse()
        return reply.status, reply.read()
    finally:
        connection.close()


def test_the_live_page_refuses_another_host_name_and_a_change_without_its_token():
    import json

    view = LiveView(FakeCamera(small_world()), port=0).start()
    try:
        status, said = request(view, "/frame.png", host="attacker.example:80")  # a name rebound to 127.0.0.1
        assert status == 403 and b"answers to http://127.0.0.1:" in said
        assert request(view, "/frame.png", host="localhost:" + view.url.rsplit(":", 1)[1].rstrip("/"))[0] == 200
        change = json.dumps({"exposure_us": 5000}).encode()
        status, said = request(view, "/settings", "POST", headers={"Content-Type": "application/json"}, body=change)
        assert status == 403 and b"needs this page's token" in said
        status, said = request(view, "/settings", "POST", headers={"Content-Type": "text/plain", "X-Rig-Token": view.token}, body=change)
        assert status == 415
        status, said = request(
            view, "/settings", "POST", headers={"Content-Type": "application/json", "X-Rig-Token": view.token}, body=change
        )
        assert status == 409 and b"not changed from here" in said  # the fake camera has no controls
        page = request(view, "/")[1].decode()
        assert f'<meta name="rig-token" content="{view.token}">' in page
    finally:
        view.close()


def test_a_browser_that_goes_away_mid_answer_leaves_no_traceback(capfd):
    import socket
    import struct

    view = LiveView(FakeCamera(small_world()), port=0).start()
    try:
        host, port = view.url.split("//")[1].rstrip("/").split(":")
        for _ in range(5):
            client = socket.create_connection((host, int(port)), timeout=10)
            client.sendall(f"GET /frame.png HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n".encode())
            client.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # a reset, as a closed tab sends
            client.close()
        assert request(view, "/stats.json")[0] == 200  # still serving
    finally:
        view.close()
    assert "Traceback" not in capfd.readouterr().err


@pytest.mark.genicam
def test_the_live_page_sets_a_genicam_camera_and_no_other_site_can(tmp_path):
    import http.server
    import json
    import threading

    from drivers.genicam import GenicamCamera
    from fakes.genicam_sim import GenicamSimulator
    from tests.rig.browser import BrowserPage

    class OtherSite(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body = b"<html><body>another site</body></html>"
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *arguments) -> None:
            pass

    other = http.server.ThreadingHTTPServer(("127.0.0.1", 0), OtherSite)
    threading.Thread(target=other.serve_forever, daemon=True).start()
    with GenicamSimulator(small_world(), serial="LIVE1"), GenicamCamera(serial="LIVE1") as camera:
        view = LiveView(camera, port=0).start()
        port = view.url.rsplit(":", 1)[1].rstrip("/")
        try:
            # evil.example resolves to this machine, as a DNS rebinding attack makes it.
            with BrowserPage(view.url, "--host-resolver-rules=MAP evil.example 127.0.0.1") as browser:
                browser.wait_for("document.body.dataset.updates >= 2 && !document.getElementById('controls').hidden")
                assert "Aravis Fake, serial LIVE1" in browser.evaluate("document.getElementById('identity').textContent")
                browser.evaluate("document.getElementById('exposure_us').value = 5000; document.getElementById('apply').click(); 1")
                browser.wait_for("document.body.dataset.settingsApplied === '1'")
                assert camera.grab().metadata["exposure_us"] == 5000.0  # the next frame was exposed so
                browser.evaluate("document.getElementById('exposure_us').value = 5; document.getElementById('apply').click(); 1")
                refused = browser.wait_for(
                    "document.getElementById('message').className === 'refused' && document.getElementById('message').textContent"
                )
                assert "exposure time 5 us is outside what it offers, 10 to 1e+07 us" in refused
                assert camera.settings()["exposure_us"] == 5000.0  # refused: nothing changed
                if os.environ.get("ACTIVECAL_UPDATE_DOCS"):
                    browser.wait_for("document.body.dataset.updates >= 6")
                    browser.screenshot(DOCS / "images" / "camera-live-genicam.png")
                # Another site's page: a form or fetch to the camera's page carries no token.
                browser.evaluate(f"location.href = 'http://127.0.0.1:{other.server_address[1]}/'; 1")
                browser.wait_for(
                    "location.port !== '{port}' && document.body && document.body.textContent === 'another site'".replace("{port}", port)
                )
                attack = json.dumps(json.dumps({"exposure_us": 100}))
                outcome = browser.evaluate(
                    f"fetch('{view.url}settings', {{method: 'POST', mode: 'no-cors', headers: {{'Content-Type': 'text/plain'}}, body: {attack}}})"
                    ".then(() => 'sent', e => 'blocked: ' + e)"
                )
                preflighted = browser.evaluate(
                    f"fetch('{view.url}settings', {{method: 'POST', headers: {{'Content-Type': 'application/json', 'X-Rig-Token': 'guess'}}, body: {attack}}})"
                    ".then(r => 'answered ' + r.status, e => 'blocked')"
                )
                assert outcome in ("sent", "blocked: TypeError: Failed to fetch") and preflighted == "blocked"
                # The rebound name reaches this machine, and is refused by its Host.
                browser.evaluate(f"location.href = 'http://evil.example:{port}/'; 1")
                shown = browser.wait_for("location.host.startsWith('evil.example') && document.body && document.body.textContent")
                assert "this page answers to http://127.0.0.1:" in shown
            assert camera.settings()["exposure_us"] == 5000.0  # neither attack changed it
        finally:
            view.close()
            other.shutdown()
            other.server_close()
