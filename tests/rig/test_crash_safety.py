"""Crash safety: ``rig acquire --dry-run`` killed with SIGKILL at seeded moments (start-up,
moves, grabs, half-written images, records, session.json rewrites), resumed after each,
ends as the session an uninterrupted run gives, image for image and digit for digit.

The world is noise-free, so an image is a function of where the stage put the camera and a
resumed frame is byte-identical to the uninterrupted run's (with noise, a re-shot frame
gets fresh noise, as from a real camera). ``benchmarks/crash_safety.py`` runs more kills.
"""

from tests.rig.crash_sessions import differences, kill_and_resume
from tests.rig.kill_harness import MOMENTS


def test_sigkill_at_seeded_moments_then_resume_gives_the_uninterrupted_session(tmp_path, noise_free_session):
    config, plan, reference = noise_free_session
    killed = tmp_path / "killed"
    struck = kill_and_resume(plan, config, killed, seed=12, kills_wanted=len(MOMENTS))
    assert sorted(struck) == sorted(MOMENTS)  # every moment struck once before the plan ran out
    assert differences(reference, killed) == []
