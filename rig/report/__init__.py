"""The calibration report: one self-contained HTML page per calibrated session (figures
embedded, also saved as PNG in ``report/``), rebuilt by ``rig report SESSION`` from what the
calibration stored, without calibrating again."""

from __future__ import annotations

from pathlib import Path

from rig.records import SessionDirectory
from rig.report.page import REPORT_FILE
from rig.report.selfcal import RESIDUALS_FILE, build_selfcal_report, save_residuals, weak_region

__all__ = ["REPORT_FILE", "RESIDUALS_FILE", "build_report", "save_residuals", "weak_region"]


def build_report(root: str | Path) -> Path:
    """Write ``report.html`` and ``report/*.png`` into a calibrated session; returns the page."""
    session = SessionDirectory(root)
    record = session.read()
    if record.kind == "wand":
        # Imported here: the wand's calibration module is a tenth of a second that a
        # self-calibration's report does not need.
        from rig.report.wand import build_wand_report

        return build_wand_report(session)
    return build_selfcal_report(session, record)
