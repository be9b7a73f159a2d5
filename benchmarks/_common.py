"""Shared by the benchmarks: single-threaded BLAS in every process, versions, statistics, and
the section of docs/benchmarks.md each run can write."""

from __future__ import annotations

import os

# Oversubscribed BLAS threads made a Monte Carlo run 6x slower here: one thread per process.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import io  # noqa: E402
import platform  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402


def versions() -> str:
    return (
        f"python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__},"
        f" opencv {cv2.__version__}, {platform.machine()}"
    )


def rms(values) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    if len(values) == 0:
        return np.full(5, np.nan)
    return np.sqrt(np.mean(values**2, axis=0))


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def report_targets(targets: list[tuple[str, bool]], heading: str = "Targets") -> int:
    """Print each target with PASS/FAIL; the exit code: 0 when all hold, else 1."""
    print(f"\n{heading}")
    for label, ok in targets:
        print(f"  {verdict(ok)}  {label}")
    return 0 if all(ok for _, ok in targets) else 1


DOCS_PAGE = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"


def add_docs_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--write-docs",
        nargs="?",
        const=DOCS_PAGE,
        type=Path,
        metavar="PAGE",
        help="also write this run (date, command, versions, targets, everything printed) into its section of"
        " docs/benchmarks.md, or of PAGE",
    )


def start(parser: argparse.ArgumentParser, title: str | None = None) -> tuple[argparse.Namespace, DocsSection]:
    """Every benchmark's opening: its command line (with --write-docs) parsed, the docs
    section of the run started, and its title (the parser's description) printed."""
    add_docs_option(parser)
    arguments = parser.parse_args()
    docs = DocsSection(arguments)
    print(title or parser.description)
    return arguments, docs


def _command_line() -> str:
    """How the run was asked for, less --write-docs and its page."""
    words, skip = [], False
    for word in sys.argv[1:]:
        if skip and not word.startswith("-"):
            skip = False
            continue
        skip = word == "--write-docs"
        if not skip and not word.startswith("--write-docs="):
            words.append(word)
    return shlex.join(["python", f"benchmarks/{Path(sys.argv[0]).name}", *words])


class _Tee(io.TextIOBase):
    def __init__(self, *streams) -> None:
        self.streams = streams

    def write(self, text: str) -> int:
        for stream in self.streams:
            stream.write(text)
        return len(text)

    def flush(self) -> None:
        for stream in self.streams:
            stream.flush()


class DocsSection:
    """A run's record in docs/benchmarks.md, between two markers naming its script, so that the
    page's numbers are those of the last run and never typed in by hand. Built as the benchmark
    runs (its tables, its targets, everything it prints); written only with --write-docs."""

    def __init__(self, arguments: argparse.Namespace) -> None:
        self.script = f"benchmarks/{Path(sys.argv[0]).name}"
        self.page: Path | None = arguments.write_docs
        self.command = _command_line()
        self.started = time.perf_counter()
        self.tables: list[str] = []
        self.printed = io.StringIO()
        if self.page is not None:
            check_section(self.page, self.script)  # before the run, not after minutes of it
            sys.stdout = _Tee(sys.stdout, self.printed)  # type: ignore[assignment]

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
        self.tables.append("\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows]))

    def note(self, text: str) -> None:
        self.tables.append(text)

    def report_targets(self, targets: list[tuple[str, bool]], heading: str = "Targets") -> int:
        """Print the targets with PASS/FAIL, write the section when asked; the exit code."""
        code = report_targets(targets, heading)
        if self.page is not None:
            self._write(targets, code)
        return code

    def _write(self, targets: list[tuple[str, bool]], code: int) -> None:
        elapsed = time.perf_counter() - self.started
        sys.stdout.flush()
        body = [
            f"Measured on {datetime.date.today().isoformat()} by `{self.command}` ({versions()}): exit code {code}, {elapsed:.0f} s.",
            *self.tables,
            "\n".join(f"- {verdict(ok)}: {label}" for label, ok in targets),
            "<details><summary>Everything the run printed</summary>\n\n```text\n"
            + self.printed.getvalue().rstrip()
            + "\n```\n\n</details>",
        ]
        replace_section(self.page, self.script, "\n\n".join(body))
        print(f"wrote {self.script}'s section of {self.page}", file=sys.__stdout__)


def section_markers(script: str) -> tuple[str, str]:
    return f"<!-- written by {script} --write-docs: edit the script, not this -->", f"<!-- end of {script} -->"


def check_section(page: Path, script: str) -> str:
    """The page's text, once it is known to hold one section for the script."""
    begin, end = section_markers(script)
    try:
        text = page.read_text()
    except OSError as error:
        raise SystemExit(f"cannot read {page} ({error.strerror}): give --write-docs a page that exists") from None
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise SystemExit(f"{page} has no section for {script}: put the two lines {begin!r} and {end!r} where it goes")
    return text


def replace_section(page: Path, script: str, body: str) -> None:
    begin, end = section_markers(script)
    text = check_section(page, script)
    head, rest = text.split(begin, 1)
    tail = rest.split(end, 1)[1]
    temporary = page.with_name(f".{page.name}.tmp")
    temporary.write_text(f"{head}{begin}\n{body}\n{end}{tail}")
    os.replace(temporary, page)
