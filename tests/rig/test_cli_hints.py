"""Every hint the CLI prints names an option that exists: globally (every --option in the
rig package's strings is one some command has) and where a command cannot do what another
can (rig demo has no --resume, so its refusal does not offer it; rig run's does)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import typer.main
from typer.testing import CliRunner

from rig.cli import app

RIG = Path(__file__).resolve().parents[2] / "rig"
runner = CliRunner()


def options_of(command) -> set[str]:
    found = {o for p in command.params for o in [*p.opts, *getattr(p, "secondary_opts", [])] if o.startswith("--")}
    for sub in getattr(command, "commands", {}).values():
        found |= options_of(sub)
    return found


def test_every_option_a_message_names_exists():
    existing = options_of(typer.main.get_command(app)) | {"--help"}
    named: dict[str, set[str]] = {}
    for path in RIG.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                for option in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", node.value):
                    named.setdefault(option, set()).add(path.name)
    assert "--resume" in named and "--dry-run" in named  # the scan sees the messages
    assert {option: files for option, files in named.items() if option not in existing} == {}


def test_commands_without_resume_never_offer_it(tmp_path):
    from rig.records import SessionDirectory, SessionRecord

    def session_folder(name: str, status: str | None):
        folder = tmp_path / name
        if status is None:
            folder.mkdir()
        else:
            SessionDirectory(folder).create(SessionRecord(dry_run=True))
            SessionDirectory(folder).update(status=status)
        (folder / "keep.txt").write_text("mine")
        return str(folder)

    taken, complete, other = session_folder("taken", "interrupted"), session_folder("complete", "complete"), session_folder("other", None)
    script = tmp_path / "script.toml"
    script.write_text('[[steps]]\ntype = "home"\n')
    for command, resumable in ((["demo", "--out", taken], False), (["run", str(script), "--out", taken, "--dry-run"], True)):
        result = runner.invoke(app, command)
        assert result.exit_code == 1 and "exists and is not empty" in result.output, result.output
        assert ("--resume" in result.output) == resumable, result.output
    # Neither a complete session nor a folder that holds none is offered a resume it would refuse.
    result = runner.invoke(app, ["run", str(script), "--out", complete, "--dry-run"])
    assert result.exit_code == 1 and f"{complete} holds a complete session; choose a new --out" in result.output
    assert "--resume" not in result.output.replace("choose a new --out", "")
    result = runner.invoke(app, ["run", str(script), "--out", other, "--dry-run"])
    assert result.exit_code == 1 and "exists and is not empty; choose a new --out" in result.output and "--resume" not in result.output
    assert (tmp_path / "taken" / "keep.txt").read_text() == "mine"


def test_help_shows_what_was_written_and_flags_as_flags():
    result = runner.invoke(app, ["wand", "acquire", "--help"], env={"COLUMNS": "100"})
    assert result.exit_code == 0
    assert "the [wand] cameras of the config" in " ".join(result.output.split())  # no markup eats the section name
    assert "--dry-run" in result.output and "<bool>" not in result.output
