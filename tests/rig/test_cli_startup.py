"""`rig --help` and a mistyped command answer at once: importing the CLI loads none of the
heavy stack (numpy, scipy, OpenCV, pydantic, the drivers); each command imports its own.
(How long it takes is measured by a benchmark, not here.)"""

from __future__ import annotations

import subprocess
import sys

import typer.main

from calib import SelfcalMethod, WandMethod

HEAVY = ("numpy", "scipy", "cv2", "pydantic", "canopen", "can", "serial", "matplotlib", "calib", "drivers", "fakes")


def loaded_after(code: str) -> list[str]:
    probe = f"import sys\n{code}\nprint(' '.join(m for m in {HEAVY!r} if m in sys.modules), file=sys.stderr)"
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    return result.stderr.split()


def test_importing_the_cli_and_showing_help_loads_nothing_heavy():
    assert loaded_after("import rig.cli") == []
    shown = "from rig.cli import app\ntry:\n    app(['--help'])\nexcept SystemExit:\n    pass"
    assert loaded_after(shown) == []


def test_the_method_defaults_the_help_shows_are_the_methods():
    from rig.cli import app

    command = typer.main.get_command(app)
    defaults = {
        name: next(p.default for p in group.params if p.name == "method")
        for name, group in (("calibrate", command.commands["calibrate"]), ("wand", command.commands["wand"].commands["calibrate"]))
    }
    assert defaults == {"calibrate": SelfcalMethod.REFINED.value, "wand": WandMethod.BA.value}
