"""Pages opened as a user opens them: in headless Chromium (Debian's chromium package)."""

import contextlib
import html
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest


def chromium() -> str:
    executable = shutil.which("chromium") or shutil.which("chromium-browser")
    if executable is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed; .ci/run installs Debian's chromium package")
        pytest.skip("headless Chromium is not installed here (apt-get install chromium); CI runs this test")
    return executable


def headless(*arguments: str) -> subprocess.CompletedProcess:
    command = [chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", *arguments]
    return subprocess.run(command, capture_output=True, text=True, timeout=120)


def open_in_browser(page: Path) -> tuple[int, int, str]:
    """(figures on the page, figures the browser decoded, the verdict line) as Chromium shows them."""
    dom = headless("--dump-dom", page.as_uri()).stdout
    body = re.search(r'<body data-figures="(\d+)" data-loaded="(\d+)">', dom)
    assert body is not None, dom[:500]
    verdict = re.search(r'<p id="verdict">(.*?)</p>', dom)
    assert verdict is not None, dom[:500]
    return int(body.group(1)), int(body.group(2)), html.unescape(verdict.group(1))


class BrowserPage:
    """A page in headless Chromium driven as a user's clicks would drive it, over the DevTools
    protocol on a pipe (``--remote-debugging-pipe``: JSON messages, each ended by a NUL,
    read by Chromium on its fd 3 and written on its fd 4). ``evaluate`` runs a script in the
    page and returns its value; every wait is bounded."""

    TIMEOUT_S = 60.0

    def __init__(self, url: str, *arguments: str) -> None:
        import fcntl
        import json
        import shlex

        self._json = json

        def above_four(fd: int) -> int:
            # The shell's "3<&N 4>&M" must not overwrite one end with the other.
            moved = fcntl.fcntl(fd, fcntl.F_DUPFD, 10)
            os.close(fd)
            return moved

        to_browser_read, self._to_browser = (above_four(fd) for fd in os.pipe())
        self._from_browser, from_browser_write = (above_four(fd) for fd in os.pipe())
        command = " ".join(
            shlex.quote(part)
            for part in [
                chromium(),
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--remote-debugging-pipe",
                "--window-size=1280,900",
                *arguments,
            ]
        )
        self._process = subprocess.Popen(
            ["bash", "-c", f"exec {command} about:blank 3<&{to_browser_read} 4>&{from_browser_write}"],  # dash takes fds 0-9 only
            pass_fds=(to_browser_read, from_browser_write),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_browser_read)
        os.close(from_browser_write)
        self._buffer = b""
        self._next_id = 0
        target = self._call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self._session = self._call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        self._call("Page.enable", session=True)
        self._call("Page.navigate", {"url": url}, session=True)

    def _call(self, method: str, params: dict | None = None, session: bool = False) -> dict:
        import select
        import time

        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = self._session
        os.write(self._to_browser, self._json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + self.TIMEOUT_S
        while True:
            while b"\0" in self._buffer:
                raw, self._buffer = self._buffer.split(b"\0", 1)
                reply = self._json.loads(raw)
                if reply.get("id") == self._next_id:
                    if "error" in reply:
                        raise RuntimeError(f"{method}: {reply['error']}")
                    return reply.get("result", {})
            remaining = deadline - time.monotonic()
            assert remaining > 0, f"Chromium did not answer {method} within {self.TIMEOUT_S:g} s"
            readable, _, _ = select.select([self._from_browser], [], [], remaining)
            if readable:
                chunk = os.read(self._from_browser, 1 << 16)
                assert chunk, "Chromium closed its DevTools pipe"
                self._buffer += chunk

    def evaluate(self, script: str):
        """The value of ``script`` (an expression; a promise is awaited) in the page."""
        result = self._call("Runtime.evaluate", {"expression": script, "awaitPromise": True, "returnByValue": True}, session=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{script}: {result['exceptionDetails'].get('exception', {}).get('description')}")
        return result["result"].get("value")

    def wait_for(self, script: str, timeout_s: float = 30.0):
        """The first truthy value of ``script``, polled every 50 ms up to ``timeout_s`` (a
        script that throws, on a page still loading, counts as false)."""
        import time

        deadline = time.monotonic() + timeout_s
        failure = ""
        while True:
            try:
                value = self.evaluate(script)
            except RuntimeError as error:
                value, failure = None, f" (last: {error})"
            if value:
                return value
            assert time.monotonic() < deadline, f"{script} stayed false for {timeout_s:g} s{failure}"
            time.sleep(0.05)

    def screenshot(self, path: Path) -> None:
        import base64

        data = self._call("Page.captureScreenshot", {"format": "png"}, session=True)["data"]
        path.write_bytes(base64.b64decode(data))

    def close(self) -> None:
        with contextlib.suppress(AssertionError, RuntimeError, OSError):  # it may have gone already
            self._call("Browser.close")
        try:
            self._process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait(timeout=10)
        os.close(self._to_browser)
        os.close(self._from_browser)

    def __enter__(self) -> "BrowserPage":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
