"""Bad input, fuzzed: every file a user or a crash can hand the rig (config TOML, plan JSON,
session script, session.json, frames.jsonl, calibration JSON, world JSON), as a valid file
with random byte edits (deletions, insertions, replacements, truncation) or as random bytes.
Each parses or raises the project's own error naming the file; none raises anything else.
The CLI turns those errors into one line and exit code 1 (``test_the_cli_...``).
(GRBL and Zaber replies are fuzzed in tests/drivers.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from fakes.world import World, WorldFileError
from rig.cli import app
from rig.config import ConfigError, load_config
from rig.export import ExportError, load_camera_model
from rig.plan import PlanError, load_plan
from rig.records import SessionDirectory, SessionError
from rig.scripting import load_script
from tests.rig.crash_sessions import calibration

EXAMPLES_PER_PARSER = 300
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
# Bytes that break parsers: syntax of JSON and TOML, quotes, numbers past float and int
# limits, not-a-numbers, invalid UTF-8, a NUL, newlines.
PALETTE = [
    b"{",
    b"}",
    b"[",
    b"]",
    b'"',
    b",",
    b":",
    b"=",
    b"\n",
    b"\x00",
    b"\xff\xfe",
    b"1e999",
    b"-1e999",
    b"NaN",
    b"nan",
    b"inf",
    b"9" * 5000,
    b"-0",
    b"null",
    b"true",
    b"[[",
    b"\\u0000",
    b"\xc3\xa9",
    b"42",
]


@dataclass(frozen=True)
class Parser:
    name: str
    file_name: str
    parse: Callable[[Path], object]
    errors: tuple[type[Exception], ...]


def parsers(config: Path, reference: Path) -> list[Parser]:
    axes = load_config(config).stage.axes

    def in_session(name: str, read: Callable[[SessionDirectory], object]) -> Callable[[Path], object]:
        return lambda path: read(SessionDirectory(path.parent))

    return [
        Parser("config TOML", "rig.toml", load_config, (ConfigError,)),
        Parser("plan JSON", "plan.json", lambda path: load_plan(path, axes), (PlanError,)),
        Parser("session script", "script.toml", load_script, (SessionError,)),
        Parser("session.json", "session.json", in_session("session.json", SessionDirectory.read), (SessionError,)),
        Parser("frames.jsonl", "frames.jsonl", in_session("frames.jsonl", SessionDirectory.frames), (SessionError,)),
        Parser("calibration JSON", "calibration.json", load_camera_model, (SessionError, ExportError)),
        Parser("world JSON", "world.json", World.load, (WorldFileError,)),
    ]


def valid_samples(config: Path, plan: Path, reference: Path) -> dict[str, bytes]:
    calibration(reference)  # writes reference/calibration.json (once per test session)
    return {
        "rig.toml": (EXAMPLES / "rig-grbl.toml").read_bytes(),
        "plan.json": plan.read_bytes(),
        "script.toml": (EXAMPLES / "selfcal_script.toml").read_bytes(),
        "session.json": (reference / "session.json").read_bytes(),
        "frames.jsonl": b"".join((reference / "frames.jsonl").read_bytes().splitlines(keepends=True)[:3]),
        "calibration.json": (reference / "calibration.json").read_bytes(),
        "world.json": (config.parent / "world.json").read_bytes(),
    }


@st.composite
def damaged(draw, original: bytes) -> bytes:
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=200))
    data = bytearray(original)
    for _ in range(draw(st.integers(1, 6))):
        at = draw(st.integers(0, len(data)))
        kind = draw(st.sampled_from(["delete", "insert", "replace", "truncate"]))
        piece = draw(st.one_of(st.sampled_from(PALETTE), st.binary(min_size=1, max_size=4)))
        if kind == "delete":
            del data[at : at + draw(st.integers(1, 40))]
        elif kind == "insert":
            data[at:at] = piece
        elif kind == "replace":
            data[at : at + len(piece)] = piece
        else:
            del data[at:]
    return bytes(data)


PARSER_NAMES = ["config TOML", "plan JSON", "session script", "session.json", "frames.jsonl", "calibration JSON", "world JSON"]


@pytest.mark.parametrize("name", PARSER_NAMES)
def test_a_damaged_file_parses_or_raises_the_projects_own_error(name, noise_free_session, tmp_path):
    config, plan, reference = noise_free_session
    parser = next(p for p in parsers(config, reference) if p.name == name)
    original = valid_samples(config, plan, reference)[parser.file_name]
    target = tmp_path / parser.file_name
    target.write_bytes(original)
    parser.parse(target)  # the undamaged sample parses
    outcomes = {"parsed": 0, "refused": 0}

    @settings(max_examples=EXAMPLES_PER_PARSER, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(damaged(original))
    def property_(data: bytes) -> None:
        target.write_bytes(data)
        try:
            parser.parse(target)
        except parser.errors as error:
            message = str(error)
            assert "\n" not in message.strip(), message
            outcomes["refused"] += 1
            return
        outcomes["parsed"] += 1

    property_()
    assert outcomes["refused"] > 0  # the damage is seen, not only survived


CLI_CASES = [
    ("config TOML", lambda f, ctx: ["config", "check", str(f)]),
    ("plan JSON", lambda f, ctx: ["acquire", str(f), "--out", str(ctx / "new-session"), "--config", str(ctx / "cfg.toml"), "--dry-run"]),
    ("session script", lambda f, ctx: ["run", str(f), "--out", str(ctx / "new-session"), "--config", str(ctx / "cfg.toml"), "--dry-run"]),
    ("session.json", lambda f, ctx: ["calibrate", str(f.parent)]),
    ("frames.jsonl", lambda f, ctx: ["calibrate", str(f.parent)]),
    ("calibration JSON", lambda f, ctx: ["compare", str(f), str(f)]),
]


@pytest.mark.parametrize("name, command", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_the_cli_answers_a_damaged_file_with_one_line_and_exit_1(name, command, noise_free_session, tmp_path):
    config, plan, reference = noise_free_session
    parser = next(p for p in parsers(config, reference) if p.name == name)
    original = valid_samples(config, plan, reference)[parser.file_name]
    (tmp_path / "cfg.toml").write_bytes(config.read_bytes())
    folder = tmp_path / "case"
    folder.mkdir()
    if parser.file_name in ("session.json", "frames.jsonl"):  # a complete session to damage
        for item in reference.iterdir():
            if item.is_file():
                (folder / item.name).write_bytes(item.read_bytes())
    target = folder / parser.file_name
    runner = CliRunner()
    # A few fixed damages: the cut that tears the file, a NUL, invalid UTF-8, the file emptied.
    for data in (original[: len(original) // 2], original.replace(b":", b"\x00:", 1), b"\xff" + original, b""):
        target.write_bytes(data)
        result = runner.invoke(app, command(target, tmp_path))
        if result.exit_code == 0:
            continue  # the damage left a valid file
        assert result.exit_code == 1, (data[:80], result.output)
        assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
        lines = result.output.strip().splitlines()
        assert "Traceback" not in result.output, result.output
        if name == "config TOML":  # rig config check lists every problem, a line each, by file
            assert all(line.startswith(f"{target}: ") for line in lines), result.output
        else:
            # One line says what is wrong (a progress bar may have drawn its start above it).
            assert lines[-1].startswith("error: ") and sum(line.startswith("error") for line in lines) == 1, result.output
        assert not (tmp_path / "new-session").exists()  # refused before anything was created
