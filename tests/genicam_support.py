"""GenICam tests need Aravis (the optional `genicam` extra and its Debian packages). Where it
is missing they are skipped, so the README's test command passes without it; `.ci/run` installs
it and sets ACTIVECAL_REQUIRE_GENICAM, which turns a missing Aravis into a failure there."""

from __future__ import annotations

import os
import subprocess

import pytest

from drivers.aravis import aravis
from drivers.camera import CameraError


def require_aravis() -> None:
    try:
        aravis()
    except CameraError as error:
        if os.environ.get("ACTIVECAL_REQUIRE_GENICAM"):
            pytest.fail(f"ACTIVECAL_REQUIRE_GENICAM is set but Aravis cannot be loaded: {error}")
        pytest.skip(f"Aravis is not installed: {error}")


SECOND_ADDRESS = "127.0.0.2"


def second_loopback_address() -> str:
    """A second loopback address on ``lo`` for a second simulated GigE Vision camera (GigE
    Vision fixes the control port, so one camera per address). Added when missing and this
    runs as root (as CI does); otherwise the test is skipped, or fails under
    ACTIVECAL_REQUIRE_GENICAM."""
    require_aravis()
    shown = subprocess.run(["ip", "-o", "-4", "addr", "show", "dev", "lo"], capture_output=True, text=True, timeout=10)
    if f"inet {SECOND_ADDRESS}/" in shown.stdout:
        return SECOND_ADDRESS
    added = None
    if os.geteuid() == 0:
        added = subprocess.run(["ip", "addr", "add", f"{SECOND_ADDRESS}/8", "dev", "lo"], capture_output=True, text=True, timeout=10)
        if added.returncode == 0:
            return SECOND_ADDRESS
    why = added.stderr.strip() if added is not None else "not root"
    message = f"a second camera needs {SECOND_ADDRESS} on lo (ip addr add {SECOND_ADDRESS}/8 dev lo, as root): {why}"
    if os.environ.get("ACTIVECAL_REQUIRE_GENICAM"):
        pytest.fail(message)
    pytest.skip(message)
