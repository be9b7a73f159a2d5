"""Orchestration of the calibration rig: config, devices, plans, sessions, records, calibration and the `rig` CLI."""

from rig.version import __version__

__all__ = ["Session", "__version__"]


def __getattr__(name: str) -> object:
    # ``rig.Session`` without importing the hardware stack for every ``import rig``.
    if name == "Session":
        from rig.scripting import Session

        return Session
    raise AttributeError(name)
