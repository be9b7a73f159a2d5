"""Orchestration of the calibration rig: plans, sessions, reports and the `rig` CLI."""

__version__ = "0.1.0"


def __getattr__(name):
    # ``rig.Session`` without importing the hardware stack for every ``import rig``.
    if name == "Session":
        from rig.scripting import Session

        return Session
    raise AttributeError(name)
