"""Shared by the benchmarks: single-threaded BLAS in every process, versions, statistics."""

from __future__ import annotations

import os

# Oversubscribed BLAS threads made a Monte Carlo run 6x slower here: one thread per process.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import platform  # noqa: E402
import sys  # noqa: E402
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
