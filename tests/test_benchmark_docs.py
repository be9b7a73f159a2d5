"""docs/benchmarks.md's numbers are written by the benchmarks that measure them: each script
has its section, last written by a full run (the default command), its targets met or missed in
plain sight, and a
run with --write-docs replaces its own section and nothing else. The benchmark commands the
docs show name scripts and options that exist."""

from __future__ import annotations

import functools
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "benchmarks.md"
SCRIPTS = sorted(p.name for p in (ROOT / "benchmarks").glob("*.py") if not p.name.startswith("_"))
STAMP = re.compile(r"Measured on \d{4}-\d\d-\d\d by `(?P<command>[^`]+)` \((?P<versions>python [^)]+)\): exit code (?P<code>\d+), \d+ s\.")


def markers(script: str) -> tuple[str, str]:
    return f"<!-- written by benchmarks/{script} --write-docs: edit the script, not this -->", f"<!-- end of benchmarks/{script} -->"


def section(text: str, script: str) -> str:
    begin, end = markers(script)
    assert text.count(begin) == 1 and text.count(end) == 1, f"docs/benchmarks.md needs one section for {script}"
    return text.split(begin, 1)[1].split(end, 1)[0]


def run_benchmark(*arguments: str) -> subprocess.CompletedProcess:
    environment = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, *arguments], cwd=ROOT, capture_output=True, text=True, timeout=120, env=environment)


@functools.cache
def help_text(script: str) -> str:
    result = run_benchmark(f"benchmarks/{script}", "--help")
    assert result.returncode == 0, result.stderr
    return result.stdout


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_benchmark_has_its_section_written_by_a_full_run(script):
    written = section(PAGE.read_text(), script).strip()
    stamp = STAMP.match(written)
    assert stamp, f"{script}'s section does not start with the stamp a run writes: run it with --write-docs"
    assert stamp["command"] == f"python benchmarks/{script}", "the page shows a shortened run: run the default command"
    # A missed target is shown, not hidden: the exit code and the FAIL lines agree.
    assert (stamp["code"] == "0") == ("- FAIL:" not in written) and "- PASS:" in written
    assert "Everything the run printed" in written


def test_every_benchmark_command_the_docs_show_names_a_script_and_its_options():
    lines = [
        line.split("#")[0].strip()
        for page in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]
        for block in re.findall(r"^```sh\n(.*?)^```", page.read_text(), flags=re.S | re.M)
        for line in block.splitlines()
        if line.startswith("python benchmarks/")
    ]
    shown = {shlex.split(line)[1].removeprefix("benchmarks/") for line in lines}
    assert shown == set(SCRIPTS), "docs/benchmarks.md shows how to run each benchmark, and only those that exist"
    for line in lines:
        words = shlex.split(line)
        options = [w.split("=")[0] for w in words[2:] if w.startswith("--")]
        script = words[1].removeprefix("benchmarks/")
        assert all(option in help_text(script) for option in options), line
        assert "--write-docs" in help_text(script)


def test_a_run_rewrites_its_own_section_and_nothing_else(tmp_path):
    page = tmp_path / "benchmarks.md"
    before = PAGE.read_text()
    page.write_text(before)
    result = run_benchmark("benchmarks/stage_overhead.py", "--cycles", "20", "--write-docs", str(page))
    # Its timing targets may be missed on a loaded machine: that is the benchmark's verdict to
    # write down, not this test's to judge.
    assert result.returncode in (0, 1), result.stdout + result.stderr
    after = page.read_text()
    begin, end = markers("stage_overhead.py")
    outside = lambda text: text.split(begin)[0] + text.split(end)[1]  # noqa: E731
    assert outside(after) == outside(before)
    written = section(after, "stage_overhead.py").strip()
    stamp = STAMP.match(written)
    assert stamp and stamp["command"] == "python benchmarks/stage_overhead.py --cycles 20"
    assert stamp["code"] == str(result.returncode)  # the page says what the run said
    assert re.search(r"^- (PASS|FAIL): GRBL \(pty\): move-wait-readback median", written, flags=re.M)
    assert "20 cycles" in written  # the printed output, in full


def test_a_page_without_the_section_is_refused_in_one_line_and_left_alone(tmp_path):
    page = tmp_path / "benchmarks.md"
    page.write_text("# Benchmarks\n\nnothing here\n")
    result = run_benchmark("benchmarks/stage_overhead.py", "--cycles", "5", "--write-docs", str(page))
    assert result.returncode != 0
    assert result.stderr.strip().splitlines()[-1].startswith(f"{page} has no section for benchmarks/stage_overhead.py")
    assert "Traceback" not in result.stderr
    assert page.read_text() == "# Benchmarks\n\nnothing here\n"
