"""``rig session repair``: the way forward for a session whose last write was cut short (a
power loss, a kill), never a silent fix: what is dropped is said first.

A frame's image is made durable before its record is appended, so a cut can leave a torn
final record, or an image no record names yet; both are the frame that was being stored
when the rig stopped, and dropping them leaves the session as it was one frame earlier.
"""

from __future__ import annotations

import json
from pathlib import Path

from rig.records import NOT_JSON, SessionDirectory
from rig.storage import leftover_temporaries, write_text_atomic


def repair_plan(session: SessionDirectory) -> list[str]:
    """What ``repair`` would drop, in words (empty when the session needs nothing)."""
    actions = []
    torn = session.torn_tail()
    if torn is not None:
        actions.append(f"drop the torn last record of frames.jsonl ({len(torn)} bytes: {torn[:40]!r}...)")
    for path in _unrecorded_images(session, torn is not None):
        actions.append(f"remove {path.relative_to(session.root)}, an image no record names (the frame being stored)")
    for path in leftover_temporaries(session.root):
        actions.append(f"remove {path.relative_to(session.root)}, a temporary file of an unfinished write")
    return actions


def repair(session: SessionDirectory) -> list[str]:
    """Drop what ``repair_plan`` names; returns the same list."""
    actions = repair_plan(session)
    torn = session.torn_tail()
    if torn is not None:
        text = session.frames_jsonl.read_text(errors="replace")
        write_text_atomic(session.frames_jsonl, text[: len(text) - len(torn)])
    for path in _unrecorded_images(session, False):
        path.unlink()
    for path in leftover_temporaries(session.root):
        path.unlink()
    return actions


IMAGE_KEYS = ("image", "left_image", "right_image")  # a frame's, and a version-1 wand pair's


def named_images(record: dict) -> set[str]:
    """The images a frames.jsonl line names (a wand frame's views' too)."""
    named = {str(record[key]) for key in IMAGE_KEYS if key in record}
    views = record.get("views")
    if isinstance(views, list):
        named.update(str(view["image"]) for view in views if isinstance(view, dict) and "image" in view)
    return named


def _unrecorded_images(session: SessionDirectory, ignore_torn_tail: bool) -> list[Path]:
    """The images under images/ that no (whole) record names."""
    lines = session.frames_jsonl.read_text(errors="replace").splitlines() if session.frames_jsonl.exists() else []
    if ignore_torn_tail and lines:
        lines = lines[:-1]
    named: set[str] = set()
    for line in lines:
        try:
            record = json.loads(line)
        except NOT_JSON:
            continue
        if isinstance(record, dict):
            named.update(named_images(record))
    return sorted(path for path in session.images.glob("*.png") if f"images/{path.name}" not in named)
