"""Pages opened as a user opens them: in headless Chromium (Debian's chromium package)."""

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
