"""A scripted session from Python: home, six planned groups of orthogonal moves, then
calibrate. Runs on the built-in fake rig unless you pass a config.

    python examples/python_session.py --out my-session [--config rig.toml] [--real]
"""

from __future__ import annotations

import argparse

from rig import Session
from rig.calibration import calibrate_session
from rig.config import load_config
from rig.plan import plan_selfcal


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="a new session directory")
    parser.add_argument("--config", default=None, help="rig.toml (the built-in fake rig when omitted)")
    parser.add_argument("--real", action="store_true", help="use the configured hardware, not its simulators")
    arguments = parser.parse_args()
    config = load_config(arguments.config)
    plan = plan_selfcal(config.stage.axes, config.plan, groups=6, seed=1)
    with Session(arguments.out, config, dry_run=not arguments.real) as session:
        session.home()
        for group in plan.groups:
            session.selfcal_group(group.base_mm, group.moves_mm)
    result, _ = calibrate_session(arguments.out)
    # std_total: the noise and the stage's stated uncertainty together, the 1-sigma to judge
    # the calibration by; std_statistical: the noise's part alone.
    total, statistical = (result.std_total or {}).get("fu", float("nan")), (result.std_statistical or {}).get("fu", float("nan"))
    print(
        f"fu={result.fu:.3f} fv={result.fv:.3f} u0={result.u0:.3f} v0={result.v0:.3f} "
        f"(1-sigma of fu: {total:.4f} total, {statistical:.4f} statistical) from {result.frames_used} frames"
    )


if __name__ == "__main__":
    main()
