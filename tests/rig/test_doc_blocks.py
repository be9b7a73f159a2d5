"""Docs that cannot rot: every fenced block in README.md and docs/ says what it is, and is
exercised as what it is. `sh` blocks of rig commands run line by line, as printed, in a fresh
folder holding a rig.toml of the fake rig; the set-up commands are what .ci/run runs; the
benchmark commands are the benchmarks' own (tests/test_benchmark_docs.py). `toml` blocks pass
`rig config check` (and `rig plan selfcal` when they define the stage's axes), `json` blocks
validate as the record their page describes, `python` blocks run (test_docs.py). `text`
blocks are synopses and printed output; their commands and options are checked by
test_docs.py."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from fakes import World
from rig.plan import Plan
from rig.records import FrameRecord

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
KINDS = {"sh", "text", "toml", "json", "python"}
# The benchmarks write their own sections of docs/benchmarks.md (tests/test_benchmark_docs.py).
WRITTEN_SECTION = re.compile(r"<!-- written by benchmarks/\S+ --write-docs.*?<!-- end of benchmarks/\S+ -->", re.S)
JSON_MODELS = {"session-format.md": FrameRecord, "world-format.md": World, "user-guide.md": Plan}
# The user guide's rehearsal presses Ctrl-C during its first acquisition: its own test runs it.
REHEARSAL_HEADING = "A rehearsal from start to end"
GENICAM_REHEARSAL_HEADING = "A GenICam rig's rehearsal"  # run by tests/rig/test_user_guide_walkthrough.py


@dataclass(frozen=True)
class Block:
    page: Path
    line: int
    language: str
    body: str
    heading: str

    def __str__(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"

    def lines(self) -> list[str]:
        return [line.strip() for line in self.body.splitlines() if line.strip()]


def blocks() -> list[Block]:
    found = []
    for page in PAGES:
        text = WRITTEN_SECTION.sub(lambda match: "\n" * match.group(0).count("\n"), page.read_text())
        for match in re.finditer(r"^```([a-z]*)\n(.*?)^```", text, flags=re.S | re.M):
            before = text[: match.start()]
            headings = re.findall(r"^#+ (.*)$", before, flags=re.M)
            found.append(Block(page, before.count("\n") + 1, match.group(1), match.group(2), headings[-1] if headings else ""))
    return found


def rig_blocks() -> list[Block]:
    return [b for b in blocks() if b.language == "sh" and all(line.startswith("rig ") for line in b.lines())]


def run_rig(line: str, folder: Path, environment: dict[str, str]) -> subprocess.CompletedProcess:
    command = [sys.executable, "-c", "from rig.cli import app; app()", *shlex.split(line)[1:]]
    return subprocess.run(command, cwd=folder, env=environment, capture_output=True, text=True, timeout=300)


@pytest.fixture
def environment(tmp_path):
    return {**os.environ, "XDG_STATE_HOME": str(tmp_path / "state"), "OPENBLAS_NUM_THREADS": "1", "COLUMNS": "200"}


def test_every_block_says_what_it_is():
    unmarked = [f"{b}: ```{b.language}" for b in blocks() if b.language not in KINDS]
    assert len(blocks()) > 15 and unmarked == [], f"give each block one of {sorted(KINDS)}"


def test_every_sh_block_is_run_by_something():
    unclaimed = []
    for block in (b for b in blocks() if b.language == "sh"):
        lines = block.lines()
        commands = [line.split("#")[0].strip() for line in lines]
        if all(c.startswith("rig ") for c in commands):
            continue  # test_every_rig_block_runs_as_printed, or the rehearsal's own test
        if all(c.startswith("python benchmarks/") for c in commands):
            continue  # tests/test_benchmark_docs.py
        if block.page.name == "README.md" and all(c.startswith("pip install") for c in commands):
            continue  # test_the_set_up_commands_are_what_ci_runs
        if block.heading.startswith("GenICam") and all(c.startswith(("apt-get install", "pip install")) for c in commands):
            continue  # test_the_genicam_install_is_what_ci_runs
        unclaimed.append(str(block))
    assert unclaimed == []


def test_the_set_up_commands_are_what_ci_runs():
    (readme,) = [b for b in blocks() if b.page.name == "README.md" and b.language == "sh"]
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert readme.lines() == ["pip install . && rig demo", "pip install -e '.[test]' && pytest"]
    # CI runs the test command first as printed, in an environment of its own without the extras;
    # then installs the same package with the lint tools besides and runs both commands.
    assert "\"$readme/pip\" install --quiet -e '.[test]'" in ci
    assert any(line.startswith('(PATH="$readme:$PATH" run_pytest') for line in ci)
    assert "pip install -e '.[test,lint]'" in ci
    assert any('(cd "$workdir" && rig demo)' in line for line in ci)  # in a scratch folder
    assert "run_pytest" in ci and '    pytest "$@"' in ci


def test_the_genicam_install_is_what_ci_runs():
    (install,) = [b for b in blocks() if b.heading.startswith("GenICam") and b.language == "sh"]
    apt, pip, development = install.lines()
    ci = (ROOT / ".ci" / "run").read_text()
    packages = re.search(r'^packages="([^"]+)"', ci, flags=re.M)
    assert packages and set(apt.split()[2:]) <= set(packages.group(1).split())
    assert pip == "pip install '.[genicam]'" and "pip install --quiet -e '.[genicam]'" in ci
    # A checkout installed editable stays editable: the extra goes in with -e beside the tests'.
    assert development == "pip install -e '.[test,genicam]'"


def test_the_rehearsal_is_the_block_its_own_test_runs():
    from tests.rig.test_user_guide_walkthrough import rehearsal_lines

    (rehearsal,) = [b for b in rig_blocks() if b.heading == REHEARSAL_HEADING]
    assert rehearsal.lines() == rehearsal_lines()
    (genicam,) = [b for b in rig_blocks() if b.heading == GENICAM_REHEARSAL_HEADING]
    assert genicam.lines() == rehearsal_lines(genicam.page, "### " + GENICAM_REHEARSAL_HEADING)


@pytest.mark.parametrize("block", [b for b in rig_blocks() if b.heading not in (REHEARSAL_HEADING, GENICAM_REHEARSAL_HEADING)], ids=str)
def test_every_rig_block_runs_as_printed(block, tmp_path, small_rig_config, environment):
    folder = tmp_path / "rig"
    folder.mkdir()
    (folder / "rig.toml").write_text(small_rig_config.read_text())  # the fake rig, with a small camera
    (folder / "examples").symlink_to(ROOT / "examples")  # a block may use the shipped examples, as from a checkout
    try:
        for line in block.lines():
            result = run_rig(line, folder, environment)
            assert result.returncode == 0, f"{block}: {line}\n{result.stdout}\n{result.stderr}"
    finally:
        if block.lines()[0].startswith("rig sim start"):
            run_rig("rig sim stop", folder, environment)


@pytest.mark.parametrize("block", [b for b in blocks() if b.language == "toml"], ids=str)
def test_every_config_block_passes_check_and_plans_when_it_has_axes(block, tmp_path, environment):
    (tmp_path / "rig.toml").write_text(block.body)
    checked = run_rig("rig config check rig.toml", tmp_path, environment)
    assert checked.returncode == 0, f"{block}\n{checked.stdout}\n{checked.stderr}"
    if "[[stage.axes]]" in block.body:
        planned = run_rig("rig plan selfcal --out plan.json --config rig.toml", tmp_path, environment)
        assert planned.returncode == 0, f"{block}\n{planned.stdout}\n{planned.stderr}"
        assert Plan.model_validate_json((tmp_path / "plan.json").read_text()).axes == ["X", "Y", "Z"]


@pytest.mark.parametrize("block", [b for b in blocks() if b.language == "json"], ids=str)
def test_every_json_block_is_the_record_its_page_describes(block):
    model = JSON_MODELS[block.page.name]
    record = model.model_validate(json.loads(block.body))
    if isinstance(record, Plan):
        assert record.axes == ["X", "Y", "Z"] and len(record.steps()) == 3
