#!/usr/bin/env python
"""Speed: the calibration, the acquisition and the CLI against their targets, side by side.

Issues 15's and 25's targets, measured in one run: the calibration against OpenCV's
checkerboard pipeline (in memory), its growth with the number of frames, ``rig calibrate``
until it prints the numbers against its own floor, ``rig export`` against ``rig calibrate
--export``, the peak memory, the dry-run acquisition against the stage's physical bound, and
the CLI's start-up. The project's modules are byte-compiled first, as ``pip install .``
does, so that no process timed here compiles them.

1. The paper's camera (1024x1024, f = 1000, skew 0.2), the default world, 8 groups (24 frames)
   rendered in memory: ``calib.selfcal.sequence.calibrate_sequence`` against OpenCV's
   checkerboard pipeline (findChessboardCorners + cornerSubPix + calibrateCamera) on 24
   rendered views of an 11x8-corner board with the same camera and noise (the
   medians of 5 runs of each, taken in turn); time per frame, ratio.
   Target: within 10x. The moved frames after the first two groups are tracked from coarse
   maps predicted by their stage moves; the camera has no distortion, so those maps are
   exact and a tracking pass is left out. The same camera behind a distorting lens
   (k1 = -0.06), whose predicted maps are pixels off and save only SIFT, is timed beside it,
   without a target.
2. The same calibration of 32 groups (96 frames) against 8 (24). Target: under 4x the time.
3. ``rig acquire --dry-run``'s work (open the rig, acquire an 8-group plan on the fake rig,
   homed beforehand) against the physical bound: the simulated stage's own time for every move
   it made (trapezoidal profiles, approach overshoots included) plus the settle after each
   frame; at 1024^2 (the default world) and 2048^2 (the same world seen by a 2048^2 camera,
   f = 2000). Targets: within 1.1x and 1.3x. The texture pyramid is built once per process
   and is already built when this is timed; what a fresh process adds is printed.
4. Whole processes on the files of that 1024^2 acquisition (the demo's rig: the default world,
   8 groups). ``rig calibrate SESSION`` until it has printed the calibration, against its
   floor: a process that only imports numpy and OpenCV and reads the session's PNGs, plus the
   session's self-calibration in memory (its frames decoded beforehand); like for like, what
   any Python calibration from those files must do. Five rounds, each one rig calibrate
   process and both parts of its floor in turn; the ratio is the median of the rounds' ratios
   (the others are medians of 3 runs). Target: within 1.3x.
   (It prints its numbers before the zero-skew refit, the files and the report, which follow.)
   ``rig export SESSION --format opencv`` (the calibration the session holds, written) against
   ``rig calibrate SESSION --out F --export opencv`` (the same file, calibrated again). Target:
   at least 5x faster. Printed without a target: the whole ``rig calibrate`` against a process
   that reads the 24 board views from PNG files and runs OpenCV's pipeline (issue 15 set 3x for
   that ratio and withdrew it: the floor above, against the same checkerboard process, is
   itself near 3x, so that target measured the self-calibration, not the process).
5. Peak memory (maximum resident set) of ``rig calibrate`` on 96 frames at 2048^2 (32 groups
   acquired on the 2048^2 fake rig). Target: under 300 MiB.
6. ``rig --help`` as a process, median of 5. Target: under 0.3 s.

Run: python benchmarks/speed.py
"""

from __future__ import annotations

import argparse
import compileall
import json
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import _common  # first of the imports: it sets single-threaded BLAS before numpy loads
import cv2
import numpy as np
from image_selfcal import BOARD, PATTERN, PHOTOMETRY, board_pose
from scipy.spatial.transform import Rotation

from calib.selfcal.sequence import CapturedFrame, calibrate_sequence
from fakes.render import Renderer
from fakes.sequences import random_translation_groups, render_sequence
from fakes.texture import noise_pyramid
from fakes.world import Plane, World, WorldCamera, default_world
from rig.acquisition.plan import acquire
from rig.calibration import load_frames
from rig.config import FakeRigConfig, RigConfig
from rig.hardware import open_rig
from rig.plan import plan_selfcal
from rig.records import SessionDirectory
from rig.session import create_session

CAMERA = WorldCamera(width_px=1024, height_px=1024, fu=1000.0, fv=1000.0, skew=0.2, u0=511.5, v0=511.5)
# The same camera behind a distorting lens: the predicted coarse maps of its later frames are
# pixels off where the lens bends the image, so they are searched from a deeper pyramid
# level and only SIFT is saved (calib.selfcal.sequence): what a real lens may cost.
CAMERA_DISTORTING = CAMERA.model_copy(update={"distortion": (-0.06, 0.015, 0.0004, -0.0003, 0.0)})
CAMERA_2048 = WorldCamera(width_px=2048, height_px=2048, fu=2000.0, fv=2000.0, skew=0.4, u0=1023.5, v0=1023.5)
RIG_COMMAND = [sys.executable, "-c", "from rig.cli import app; app()"]
CHECKERBOARD_PROCESS = """
import sys
from pathlib import Path
import cv2
import numpy as np
columns, rows, square_mm = int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
object_points = np.zeros((columns * rows, 3), np.float32)
object_points[:, :2] = np.mgrid[0:columns, 0:rows].T.reshape(-1, 2) * square_mm
found_points = []
for path in sorted(Path(sys.argv[1]).glob("*.png")):
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    found, corners = cv2.findChessboardCorners(image, (columns, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if found:
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
        found_points.append(cv2.cornerSubPix(image, corners, (11, 11), (-1, -1), criteria))
rms, K, *_ = cv2.calibrateCamera([object_points] * len(found_points), found_points, image.shape[::-1], None, None, flags=cv2.CALIB_FIX_K3)
print(len(found_points), K[0, 0])
"""
# The part of that process any Python calibration from PNG files shares: the interpreter,
# numpy and OpenCV imported, the frames decoded.
READ_ONLY_PROCESS = """
import sys
from pathlib import Path
import cv2
import numpy as np
images = [cv2.imread(str(path), cv2.IMREAD_UNCHANGED) for path in sorted(Path(sys.argv[1]).rglob("*.png"))]
print(len(images), int(np.mean([image.mean() for image in images])))
"""
PEAK_RSS_PROCESS = "import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, capture_output=True); print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"


def rendered_frames(groups: int, seed: int = 0, camera: WorldCamera = CAMERA) -> list[CapturedFrame]:
    world = default_world(seed)
    world.camera, world.photometry = camera, PHOTOMETRY
    return render_sequence(world, random_translation_groups(groups, seed=np.random.default_rng(seed)))


def selfcal_seconds(frames: list[CapturedFrame]) -> tuple[float, int]:
    """(the calibration of rendered frames, how many moved frames were tracked from a
    predicted coarse map, not SIFT)."""
    start = time.perf_counter()
    result = calibrate_sequence(frames, with_distortion=True)
    seconds = time.perf_counter() - start
    return seconds, sum(1 for frame in result.frames if frame.role == "move" and frame.used and frame.tentative_matches == 0)


def board_views(views: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(10_000 + seed)
    plane = Plane(name="board", center_mm=(0, 0, 1000), size_mm=((BOARD.columns + 2) * 30.0, (BOARD.rows + 2) * 30.0), texture=BOARD)
    world = World(seed=seed, camera=CAMERA, planes=[plane], photometry=PHOTOMETRY)
    renderer = Renderer(world)
    images = []
    for _ in range(views):
        rotation, centre = board_pose(rng, CAMERA)
        rotvec = tuple(np.degrees(Rotation.from_matrix(rotation).as_rotvec()))
        world.planes = [plane.model_copy(update={"center_mm": tuple(centre), "rotation_deg": rotvec})]
        images.append(renderer.render(world))
    return images


def checkerboard_seconds(images: list[np.ndarray]) -> float:
    """OpenCV's pipeline on rendered board views in memory (rendering not timed)."""
    object_points = np.zeros((PATTERN[0] * PATTERN[1], 3), np.float32)
    object_points[:, :2] = BOARD.inner_corners_mm()
    start = time.perf_counter()
    found_points = []
    for image in images:
        found, corners = cv2.findChessboardCorners(image, PATTERN, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if found:
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
            found_points.append(cv2.cornerSubPix(image, corners, (11, 11), (-1, -1), criteria))
    assert len(found_points) == len(images), "the board was not found in every view"
    cv2.calibrateCamera([object_points] * len(found_points), found_points, (1024, 1024), None, None, flags=cv2.CALIB_FIX_K3)
    return time.perf_counter() - start


def fake_rig(folder: Path, camera: WorldCamera | None, seed: int = 0) -> RigConfig:
    """The built-in fake rig, its world seen by ``camera`` when one is given."""
    if camera is None:
        return RigConfig(fake=FakeRigConfig(seed=seed))
    world = default_world(seed)
    world.camera = camera
    path = folder / f"world-{camera.width_px}.json"
    path.write_text(world.model_dump_json())
    return RigConfig(fake=FakeRigConfig(seed=seed, world=str(path)))


def acquisition(config: RigConfig, folder: Path, groups: int, seed: int = 0) -> tuple[float, float, Path]:
    """(wall s of opening the rig and acquiring, physical bound s, the session)."""
    plan = plan_selfcal(config.stage.axes, config.plan, groups=groups, seed=seed)
    session = create_session(folder / f"session-{groups}-{time.monotonic_ns()}", config, plan, dry_run=True)
    with open_rig(config, dry_run=True):
        pass  # the process's first open builds the texture pyramid: a fresh process's cost, printed apart
    start = time.perf_counter()
    with open_rig(config, dry_run=True) as rig:
        homing_started = time.perf_counter()
        rig.stage.home()
        homing_s = time.perf_counter() - homing_started
        motion_before = rig.simulator.motion_s
        status = acquire(session, plan, rig)
        motion_s = rig.simulator.motion_s - motion_before
    wall = time.perf_counter() - start - homing_s
    assert status == "complete", session.read().reason
    return wall, motion_s + len(plan.steps()) * config.stage.settle_s, session.root


def texture_build_seconds(seed: int = 0) -> float:
    """What a fresh process spends on the default world's texture pyramid."""
    noise_pyramid.cache_clear()
    plane = default_world(seed).planes[0]
    start = time.perf_counter()
    noise_pyramid(plane.texture.model_dump_json(), plane.size_mm)
    return time.perf_counter() - start


def process_seconds(command: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(command, capture_output=True, check=True, timeout=1800)
    return time.perf_counter() - start


# Whole processes are timed as the median of this many runs: on a shared machine one run of
# the 0.4 s checkerboard process was seen to take 0.6 s.
PROCESS_RUNS = 3


def rig_calibrate_seconds(session: Path) -> tuple[float, float]:
    """(until one ``rig calibrate`` process printed the calibration, until it exited)."""
    start = time.perf_counter()
    printed_at = None
    with subprocess.Popen(
        [*RIG_COMMAND, "calibrate", str(session)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    ) as process:
        assert process.stdout is not None
        for line in process.stdout:  # the table's title is its first line
            if printed_at is None and "Calibration of" in line:
                printed_at = time.perf_counter() - start
        assert process.wait(timeout=1800) == 0, "rig calibrate failed"
    assert printed_at is not None, "rig calibrate printed no calibration table"
    return printed_at, time.perf_counter() - start


# "Printed against its floor" is measured in this many rounds, each a rig calibrate process and
# both parts of its floor taken in turn, the ratio the median of the rounds' ratios: on this
# shared machine the same rig calibrate took 2.0 s and 3.4 s within a quarter of an hour, so
# parts timed minutes apart measured the machine, not the command.
FLOOR_ROUNDS = 5


@dataclass(frozen=True)
class AgainstFloor:
    printed_s: float  # medians of the rounds
    exited_s: float
    read_only_s: float
    in_memory_s: float
    ratio: float  # the median of the rounds' printed / (read-only + in memory)


def calibrate_against_floor(folder: Path, session: Path) -> AgainstFloor:
    script = folder / "read-only.py"
    script.write_text(READ_ONLY_PROCESS)
    session_in_memory_seconds(session)  # this process's first calibration of real frames, untimed
    rounds = []
    for _ in range(FLOOR_ROUNDS):
        read_only = process_seconds([sys.executable, str(script), str(session / "images")])
        in_memory = session_in_memory_seconds(session)
        printed, exited = rig_calibrate_seconds(session)
        rounds.append((printed, exited, read_only, in_memory, printed / (read_only + in_memory)))
    assert json.loads((session / "calibration.json").read_text()), "rig calibrate wrote no calibration"
    return AgainstFloor(*(statistics.median(values) for values in zip(*rounds, strict=True)))


def export_process_seconds(session: Path, folder: Path) -> tuple[float, float]:
    """(``rig export`` of the session's calibration, ``rig calibrate --export`` writing the same
    file), medians; the two files must be the same bytes."""
    exported, calibrated = folder / "exported.yaml", folder / "calibrated.yaml"
    export_s = statistics.median(
        process_seconds([*RIG_COMMAND, "export", str(session), "--format", "opencv", "--out", str(exported)]) for _ in range(PROCESS_RUNS)
    )
    calibrate_s = statistics.median(
        process_seconds([*RIG_COMMAND, "calibrate", str(session), "--out", str(calibrated), "--export", "opencv"])
        for _ in range(PROCESS_RUNS)
    )
    assert exported.read_bytes() == calibrated.read_bytes(), "rig export and rig calibrate --export wrote different files"
    return export_s, calibrate_s


def byte_compile_project() -> None:
    """The project's modules compiled as an installed package's are, so that a process timed
    here does not compile them first (PYTHONDONTWRITEBYTECODE, set on some machines, would
    otherwise make every process do it)."""
    root = Path(__file__).resolve().parents[1]
    for package in ("calib", "drivers", "fakes", "rig"):
        compileall.compile_dir(root / package, quiet=1)


def checkerboard_process_seconds(folder: Path, images: list[np.ndarray]) -> float:
    views = folder / "board-views"
    views.mkdir()
    for index, image in enumerate(images):
        cv2.imwrite(str(views / f"{index:03d}.png"), image)
    script = folder / "checkerboard.py"
    script.write_text(CHECKERBOARD_PROCESS)
    command = [sys.executable, str(script), str(views), str(PATTERN[0]), str(PATTERN[1]), str(BOARD.square_mm)]
    return statistics.median(process_seconds(command) for _ in range(PROCESS_RUNS))


def session_in_memory_seconds(session: Path) -> float:
    """The self-calibration of a session's frames decoded beforehand: what ``rig calibrate``
    computes, without its process, imports, decoding, refit, budget, files and report."""
    frames = [
        CapturedFrame(np.array(f.image), f.stage_position_mm, f.group, f.role, f.name) for f in load_frames(SessionDirectory(session))
    ]
    start = time.perf_counter()
    calibrate_sequence(frames, with_distortion=True)
    return time.perf_counter() - start


def calibrate_peak_mib(session: Path) -> float:
    """Maximum resident set of ``rig calibrate`` (ru_maxrss, KiB on Linux)."""
    result = subprocess.run(
        [sys.executable, "-c", PEAK_RSS_PROCESS, *RIG_COMMAND, "calibrate", str(session)],
        capture_output=True,
        text=True,
        check=True,
        timeout=1800,
    )
    return int(result.stdout.split()[-1]) / 1024


def help_seconds(runs: int = 5) -> float:
    return statistics.median(process_seconds([*RIG_COMMAND, "--help"]) for _ in range(runs))


IN_MEMORY_RUNS = 5


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    _, docs = _common.start(parser)
    print(f"versions: {_common.versions()}; one BLAS thread, OpenCV on one thread in this process; seed 0")
    cv2.setNumThreads(1)
    byte_compile_project()
    # Both sides of the in-memory ratio are medians of runs taken in turn, one of each at a
    # time, so that a spell of load on a shared machine (one made OpenCV's pipeline 1.5x
    # slower for a whole block of its runs) falls on both sides alike.
    frames_24, frames_distorting, boards = rendered_frames(8), rendered_frames(8, camera=CAMERA_DISTORTING), board_views(24)
    paired = [(selfcal_seconds(frames_24), checkerboard_seconds(boards)) for _ in range(IN_MEMORY_RUNS)]
    selfcal_24 = statistics.median(seconds for (seconds, _), _ in paired)
    board_24 = statistics.median(board for _, board in paired)
    predicted_24 = paired[0][0][1]
    distorting = [selfcal_seconds(frames_distorting) for _ in range(3)]
    distorting_24, predicted_distorting = statistics.median(seconds for seconds, _ in distorting), distorting[0][1]
    selfcal_96, _ = selfcal_seconds(rendered_frames(32))
    with tempfile.TemporaryDirectory() as temporary:
        folder = Path(temporary)
        acquisition_s, bound_s, session_1024 = acquisition(fake_rig(folder, None), folder, 8)
        config_2048 = fake_rig(folder, CAMERA_2048)
        acquisition_2048_s, bound_2048_s, _ = acquisition(config_2048, folder, 8)
        texture_s = texture_build_seconds()
        floor = calibrate_against_floor(folder, session_1024)
        printed_s, calibrate_process_s, read_only_s, session_memory_s = (
            floor.printed_s,
            floor.exited_s,
            floor.read_only_s,
            floor.in_memory_s,
        )
        board_process_s = checkerboard_process_seconds(folder, boards)
        export_s, calibrate_export_s = export_process_seconds(session_1024, folder)
        _, _, session_96 = acquisition(config_2048, folder, 32)
        peak_mib = calibrate_peak_mib(session_96)
    help_s = help_seconds()
    ratios = {
        "memory": selfcal_24 / board_24,
        "growth": selfcal_96 / selfcal_24,
        "acquisition": acquisition_s / bound_s,
        "acquisition_2048": acquisition_2048_s / bound_2048_s,
        "process": calibrate_process_s / board_process_s,
        "printed": floor.ratio,
        "export": calibrate_export_s / export_s,
    }
    rows = [
        ("self-calibration, 24 x 1024^2, per frame (s)", f"{selfcal_24 / 24:.3f}", ""),
        ("  moved frames tracked from a predicted coarse map, of 16", f"{predicted_24}", ""),
        ("the same behind a distorting lens (k1 = -0.06), per frame (s)", f"{distorting_24 / 24:.3f}", ""),
        ("  moved frames tracked from a predicted coarse map, of 16", f"{predicted_distorting}", ""),
        ("checkerboard pipeline, 24 x 1024^2, per frame (s)", f"{board_24 / 24:.4f}", ""),
        ("self-calibration / checkerboard, in memory", f"{ratios['memory']:.1f}x", "10x"),
        ("self-calibration, 96 frames / 24 frames", f"{ratios['growth']:.2f}x", "4x"),
        (
            "rig calibrate until it has printed the calibration / its floor, 24 x 1024^2",
            f"{ratios['printed']:.2f}x (medians {printed_s:.2f} s / {read_only_s + session_memory_s:.2f} s)",
            "1.3x",
        ),
        ("  floor: a process that imports numpy and OpenCV and reads the session's PNGs (s)", f"{read_only_s:.2f}", ""),
        ("  floor: the session's self-calibration in memory, its frames decoded beforehand (s)", f"{session_memory_s:.2f}", ""),
        ("  rig calibrate until it exits (the zero-skew refit, files and report after the numbers) (s)", f"{calibrate_process_s:.2f}", ""),
        (
            "rig calibrate --export / rig export, the same file from the demo's session",
            f"{ratios['export']:.1f}x ({calibrate_export_s:.2f} s / {export_s:.2f} s)",
            "5x",
        ),
        (
            "rig calibrate / checkerboard, whole processes, 24 x 1024^2 (issue 15's 3x, withdrawn)",
            f"{ratios['process']:.1f}x ({calibrate_process_s:.1f} s / {board_process_s:.1f} s)",
            "",
        ),
        (
            "  the floor / checkerboard process: why that target was withdrawn",
            f"{(read_only_s + session_memory_s) / board_process_s:.1f}x",
            "",
        ),
        ("rig calibrate peak memory, 96 x 2048^2 (MiB)", f"{peak_mib:.0f}", "300"),
        (
            "dry-run acquisition / physical bound, 8 groups 1024^2",
            f"{ratios['acquisition']:.2f}x ({acquisition_s:.1f} s / {bound_s:.1f} s)",
            "1.1x",
        ),
        (
            "dry-run acquisition / physical bound, 8 groups 2048^2",
            f"{ratios['acquisition_2048']:.2f}x ({acquisition_2048_s:.1f} s / {bound_2048_s:.1f} s)",
            "1.3x",
        ),
        ("texture pyramid, built once per process (s)", f"{texture_s:.1f}", ""),
        ("rig --help, median of 5 (s)", f"{help_s:.2f}", "0.3"),
    ]
    print()
    width = max(len(label) for label, _, _ in rows)
    for label, value, target in rows:
        print(f"  {label:<{width}}{value:>24}   {('target ' + target) if target else ''}")
    docs.table(["measure", "this run", "target"], [list(row) for row in rows])
    docs.note(
        f"A fresh `rig acquire --dry-run` process also builds the default world's texture pyramid once ({texture_s:.1f} s"
        " here), which the acquisition ratios leave out: they time a process that has built it."
    )
    return docs.report_targets(
        [
            (f"self-calibration within 10x of OpenCV's checkerboard pipeline in memory ({ratios['memory']:.1f}x)", ratios["memory"] <= 10),
            (f"96 frames calibrate in under 4x the time of 24 ({ratios['growth']:.2f}x)", ratios["growth"] < 4),
            (
                f"rig calibrate prints its numbers within 1.3x of its floor ({ratios['printed']:.2f}x)",
                ratios["printed"] <= 1.3,
            ),
            (f"rig export at least 5x faster than rig calibrate --export ({ratios['export']:.1f}x)", ratios["export"] >= 5),
            (f"rig calibrate under 300 MiB at 96 x 2048^2 ({peak_mib:.0f} MiB)", peak_mib < 300),
            (
                f"dry-run acquisition within 1.1x of the physical bound at 1024^2 ({ratios['acquisition']:.2f}x)",
                ratios["acquisition"] <= 1.1,
            ),
            (
                f"dry-run acquisition within 1.3x of the physical bound at 2048^2 ({ratios['acquisition_2048']:.2f}x)",
                ratios["acquisition_2048"] <= 1.3,
            ),
            (f"rig --help under 0.3 s ({help_s:.2f} s)", help_s < 0.3),
        ]
    )


if __name__ == "__main__":
    sys.exit(main())
