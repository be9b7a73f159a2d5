"""Orchestration of the calibration rig: plans, sessions, reports and the `rig` CLI."""

__version__ = "0.1.0"
