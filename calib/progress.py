"""How long calibrations report where they are, without the core knowing who listens.

A progress callback takes (stage, done, total): a short description of the current stage,
and how much of it is done out of how much. The CLI turns it into a bar on stderr.
"""

from __future__ import annotations

from collections.abc import Callable

ProgressCallback = Callable[[str, int, int], None]


def no_progress(stage: str, done: int, total: int) -> None:
    """The default listener: nobody."""
