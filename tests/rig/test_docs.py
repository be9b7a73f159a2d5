"""Docs that cannot rot: every `rig ...` command the README and docs/ print names a command
that exists and only options that command has, and every Python snippet runs (the other
blocks: test_doc_blocks.py)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import typer.main

from rig.cli import app
from tests.rig.test_doc_blocks import WRITTEN_SECTION

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
COMMAND = typer.main.get_command(app)


def commands_in(text: str) -> list[str]:
    """`rig ...` in inline code, and lines of code blocks that start with rig."""
    found = re.findall(r"`(rig [^`]+)`", text)
    for block in re.findall(r"```[a-z]*\n(.*?)```", text, flags=re.S):
        found += [line.strip() for line in block.splitlines() if line.strip().startswith("rig ")]
    return found


def resolve(words: list[str]):
    """The command a line names, and the words after its name."""
    command, rest = COMMAND, words[1:]
    while rest and hasattr(command, "commands"):
        names = rest[0].split("|")  # "home|move|position" in a synopsis
        if not all(name in command.commands for name in names):
            break
        command, rest = command.commands[names[0]], rest[1:]
    return command, rest


def test_every_documented_command_and_option_exists():
    checked = 0
    problems = []
    for page in PAGES:
        # What the benchmarks printed into their sections is output, not commands to check.
        for line in commands_in(WRITTEN_SECTION.sub("", page.read_text())):
            try:
                words = shlex.split(line.replace("[", " ").replace("]", " ").replace("|", "|"))
            except ValueError:
                words = line.split()
            command, rest = resolve(words)
            if command is COMMAND and rest and not rest[0].startswith("-"):
                problems.append(f"{page.name}: {line!r}: no command {rest[0]!r}")
                continue
            options = {o for p in command.params for o in [*p.opts, *getattr(p, "secondary_opts", [])]} | {"--help"}
            for word in rest:
                option = word.split("=")[0]
                if option.startswith("--") and option not in options:
                    problems.append(f"{page.name}: {line!r}: {command.name} has no {option}")
            checked += 1
    assert checked > 40  # the scan sees the docs' commands
    assert problems == []


def test_every_python_snippet_in_the_docs_runs(tmp_path):
    import os
    import subprocess
    import sys

    snippets = [block for page in PAGES for block in re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)]
    assert snippets  # the user guide's Session example at least
    for number, code in enumerate(snippets):
        folder = tmp_path / f"snippet-{number}"
        folder.mkdir()
        environment = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "XDG_STATE_HOME": str(tmp_path / "state")}
        result = subprocess.run([sys.executable, "-c", code], cwd=folder, capture_output=True, text=True, timeout=120, env=environment)
        assert result.returncode == 0, f"snippet {number}:\n{code}\n{result.stderr[-2000:]}"
