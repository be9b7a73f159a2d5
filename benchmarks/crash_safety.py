#!/usr/bin/env python
"""Crash safety at length: dry-run acquisitions SIGKILLed at seeded moments and resumed.

Each chain is one session of a noise-free plan: the acquisition runs under
tests/rig/kill_harness.py, which SIGKILLs it at a seeded moment (start-up, between frames,
during a move, during a grab, with an image half-written, with an image written but not
its record, with a record just appended, during a session.json rewrite), then it is resumed
under the harness again, until the chain's kills are spent and a plain resume finishes it.
After every kill each record must name a complete image whose sha256 matches, with no index
missing or duplicated; at the end the session must match an uninterrupted run of the same
plan record for record and image for image, leave no temporary file, and calibrate to the
same result.

Target (exit code 1 when missed): every kill survived, every chain identical.
Run: python benchmarks/crash_safety.py [--kills 24] [--seed 1]
"""

from __future__ import annotations

import argparse
import collections
import sys
import tempfile
import time
from pathlib import Path

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads

from tests.rig.crash_sessions import differences, kill_and_resume, plan_and_reference
from tests.rig.kill_harness import MOMENTS

KILLS_PER_CHAIN = 12  # 11 during the acquisition, then marking-complete


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kills", type=int, default=24, help="kills in all (at least 20 for the full run)")
    parser.add_argument("--seed", type=int, default=1)
    arguments, docs = _common.start(parser)
    print(
        f"versions: {_common.versions()}; seed {arguments.seed}, {arguments.kills} kills wanted, 12-group plans (36 frames), 320x256 noise-free camera"
    )
    started = time.monotonic()
    struck: collections.Counter[str] = collections.Counter()
    problems: list[str] = []
    chain = 0
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        config, plan, reference = plan_and_reference(root, groups=12)
        while sum(struck.values()) < arguments.kills:
            killed = root / f"killed-{chain}"
            wanted = min(KILLS_PER_CHAIN, arguments.kills - sum(struck.values()))
            try:
                moments = kill_and_resume(plan, config, killed, seed=arguments.seed * 1000 + chain, kills_wanted=wanted)
                found = differences(reference, killed)
            except AssertionError as error:  # a kill that left the session inconsistent
                moments, found = [], [f"inconsistent after a kill: {error}"]
            struck.update(moments)
            problems += [f"chain {chain}: {problem}" for problem in found]
            print(f"chain {chain}: {len(moments)} kills ({', '.join(moments)}); {'identical' if not found else '; '.join(found)}")
            chain += 1
            if not moments:
                problems.append(f"chain {chain}: no kill struck")
                break
    print(f"\n{'moment':<22} kills survived")
    for moment in MOMENTS:
        print(f"{moment:<22} {struck[moment]}")
    print(f"{'all':<22} {sum(struck.values())} in {chain} sessions, {time.monotonic() - started:.0f} s")
    docs.table(["moment of the SIGKILL", "kills survived"], [[moment, str(struck[moment])] for moment in MOMENTS])
    docs.note(f"{sum(struck.values())} kills in {chain} sessions, {time.monotonic() - started:.0f} s.")
    return docs.report_targets(
        [
            (
                f"{sum(struck.values())} kills (at least {arguments.kills}) at {len(+struck)} of {len(MOMENTS)} moments",
                sum(struck.values()) >= arguments.kills,
            ),
            ("every resumed session identical to the uninterrupted one" + (f" ({'; '.join(problems)})" if problems else ""), not problems),
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
