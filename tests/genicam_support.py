"""GenICam tests need Aravis (the optional `genicam` extra and its Debian packages). Where it
is missing they are skipped, so the README's test command passes without it; `.ci/run` installs
it and sets ACTIVECAL_REQUIRE_GENICAM, which turns a missing Aravis into a failure there."""

from __future__ import annotations

import os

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
