import json

import numpy as np
import pytest
from typer.testing import CliRunner

from calib import observability
from rig.cli import app
from rig.config import AxisConfig, PlanDefaults, RigConfig
from rig.plan import Plan, PlanError, check_plan, plan_selfcal

runner = CliRunner()


def test_config_check_prints_every_problem_with_its_field_path(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(
        '[stage]\ndriver = "grbl"\nspeed = 3\n\n[[stage.axes]]\nname = "X"\nminimum_mm = 5\nmaximum_mm = 1\n\n[camera]\ndriver = "usb"\n'
    )
    result = runner.invoke(app, ["config", "check", str(path)])
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    # pydantic's own paths: a stage section is the model of its driver, named in the path.
    assert f"{path}: stage.grbl.axes.0: minimum_mm (5.0) must be below maximum_mm (1.0)" in lines
    assert any(line.startswith(f"{path}: stage.grbl.speed: Extra inputs are not permitted (remove it") for line in lines)
    assert f"{path}: stage.grbl.port: Field required (add it)" in lines
    assert any(line.startswith(f"{path}: camera: Input tag 'usb' found using 'driver'") and "'fake', 'opencv'" in line for line in lines)


@pytest.mark.parametrize(
    "text, message",
    [
        ('[stage]\ndriver = "grbl"\n', "stage.grbl.port: Field required (add it)"),
        ("[stage\n", "syntax:"),
        ('[stage]\ndriver = "cia402"\ncan_channel = "can0"\n', "stage.cia402.axes: Field required (add it)"),
        (
            '[stage]\ndriver = "cia402"\ncan_channel = "can0"\n[[stage.axes]]\nname = "X"\nminimum_mm = 0\nmaximum_mm = 1\n'
            "units_per_mm = 100\n",
            "stage.cia402.axes.0.node_id: Field required (add it)",
        ),
        (
            '[stage]\ndriver = "zaber"\nport = "/dev/null"\n[[stage.axes]]\nname = "X"\nminimum_mm = 0\nmaximum_mm = 1\ndevice = 1\n',
            "stage.zaber.axes.0.units_per_mm: Field required (add it)",
        ),
        (
            '[stage]\ndriver = "grbl"\nport = "/dev/null"\n[[stage.axes]]\nname = "X"\nminimum_mm = 0\nmaximum_mm = 1\nnode_id = 3\n',
            "stage.grbl.axes.0.node_id: Extra inputs are not permitted",
        ),
    ],
)
def test_config_check_names_semantic_and_syntax_problems(tmp_path, text, message):
    path = tmp_path / "rig.toml"
    path.write_text(text)
    result = runner.invoke(app, ["config", "check", str(path)])
    assert result.exit_code == 1 and message in result.output


def test_a_good_config_passes_and_a_missing_one_is_one_line(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text('[stage]\ndriver = "fake-grbl"\nsettle_s = 0.1\n')
    assert runner.invoke(app, ["config", "check", str(path)]).exit_code == 0
    result = runner.invoke(app, ["plan", "selfcal", "--out", str(tmp_path / "p.json"), "--config", str(tmp_path / "none.toml")])
    assert result.exit_code == 1 and "none.toml: file: not found" in result.output


def test_the_planner_fits_the_limits_and_is_observable():
    config = RigConfig()
    plan = plan_selfcal(config.stage.axes, config.plan, groups=8, seed=4)
    assert len(plan.groups) == 8 and plan.observability > 0.3
    for group in plan.groups:
        for position in group.positions():
            assert np.all(position >= -300 + 5 - 1e-6) and np.all(position <= -5 + 1e-6)
        a, b = (np.asarray(m) for m in group.moves_mm)
        assert abs(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b)) < 1e-4
        assert min(np.linalg.norm(a), np.linalg.norm(b)) >= config.plan.min_move_mm
    assert observability([np.asarray(g.moves_mm) for g in plan.groups]).figure == pytest.approx(plan.observability, abs=1e-3)


def test_the_planner_refuses_a_stage_that_moves_in_one_plane():
    axes = [
        AxisConfig(name="X", minimum_mm=0, maximum_mm=300),
        AxisConfig(name="Y", minimum_mm=0, maximum_mm=300),
        AxisConfig(name="Z", minimum_mm=0, maximum_mm=20),
    ]
    with pytest.raises(PlanError, match=r"only axes \['X', 'Y'\] have 80 mm of travel.*confined to a plane"):
        plan_selfcal(axes, PlanDefaults())


def test_a_hand_written_plan_is_checked_like_a_planned_one(tmp_path):
    axes = RigConfig().stage.axes
    good = plan_selfcal(axes, PlanDefaults(), seed=1)
    data = json.loads(good.model_dump_json())
    data["groups"][2]["moves_mm"][1] = [v + 5.0 for v in data["groups"][2]["moves_mm"][1]]
    with pytest.raises(PlanError, match=r"group 3 are .* degrees from orthogonal"):
        check_plan(Plan.model_validate(data), axes)
    data = json.loads(good.model_dump_json())
    data["groups"][0]["base_mm"][0] = 10.0
    with pytest.raises(PlanError, match=r"group 1: X=10.000 mm is outside the soft limits \[-300, 0\] mm"):
        check_plan(Plan.model_validate(data), axes)
    axis_only = {
        "axes": ["X", "Y", "Z"],
        "groups": [
            {"base_mm": [-150, -150, -150], "moves_mm": m}
            for m in ([[50, 0, 0], [0, 50, 0]], [[0, 50, 0], [0, 0, 50]], [[0, 0, 50], [50, 0, 0]])
        ]
        * 2,
    }
    with pytest.raises(PlanError, match="constrain only 3 of the 5"):
        check_plan(Plan.model_validate(axis_only), axes)
    path = tmp_path / "plan.json"
    path.write_text(json.dumps({"axes": ["X", "Y", "Z"], "groups": [], "schema_version": 1}))
    result = runner.invoke(app, ["acquire", str(path), "--out", str(tmp_path / "s"), "--dry-run"])
    assert result.exit_code == 1 and "groups" in result.output and "Traceback" not in result.output


def test_manual_stage_and_camera_commands_on_the_fake_rig(tmp_path):
    result = runner.invoke(app, ["stage", "position"])
    assert result.exit_code == 0 and "not homed" in result.output
    result = runner.invoke(app, ["stage", "move", "--", "-10", "-10", "-10"])
    assert result.exit_code == 1 and "not homed; run 'rig stage home' first" in result.output
    assert runner.invoke(app, ["stage", "home"]).exit_code == 0
    result = runner.invoke(app, ["camera", "snap", "--out", str(tmp_path / "frame.png")])
    assert result.exit_code == 0 and "1024x1024 8-bit frame" in result.output
    assert (tmp_path / "frame.png").stat().st_size > 10000


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        (
            "[[stage.axes]]\nname = 'X'\nminimum_mm = nan\nmaximum_mm = 0.0\n",
            "stage.fake-grbl.axes.0.minimum_mm: Input should be a finite number",
        ),
        ("[[stage.axes]]\nname = 'X'\nminimum_mm = -inf\nmaximum_mm = 0.0\n", "minimum_mm: Input should be a finite number"),
        ("[fake]\nstage_speed_mm_s = 1e308\n", "fake.stage_speed_mm_s: Input should be less than or equal to 100000"),
        ("[fake]\nseed = -1\n", "fake.seed: Input should be greater than or equal to 0"),
        ("[fake]\nworld = 'no/such/world.json'\n", "no/such/world.json does not exist"),
        ("[stage]\nsettle_s = inf\n", "settle_s: Input should be a finite number"),
        ("[[stage.axes]]\nname = 'Q'\nminimum_mm = -10\nmaximum_mm = 0\n", "GRBL's axes are X in that order, got ['Q']"),
        ("[[stage.axes]]\nname = 'Ä'\nminimum_mm = -10\nmaximum_mm = 0\n", "name: String should match pattern"),
    ],
)
def test_config_check_refuses_every_value_that_would_fail_later(tmp_path, text, problem):
    path = tmp_path / "rig.toml"
    path.write_text(text, encoding="utf-8")
    result = runner.invoke(app, ["config", "check", str(path)])
    assert result.exit_code == 1 and problem in result.output, result.output
    assert "Traceback" not in result.output


def test_planning_and_output_paths_are_checked_before_any_work(tmp_path):
    result = runner.invoke(app, ["plan", "selfcal", "--out", str(tmp_path / "p.json"), "--groups", "0"])
    assert result.exit_code == 1 and "0 groups requested; at least 5 are needed" in result.output
    result = runner.invoke(app, ["plan", "selfcal", "--out", str(tmp_path / "p.json"), "--groups", "2000"])
    assert result.exit_code == 1 and "at most 200 are planned" in result.output
    result = runner.invoke(app, ["plan", "selfcal", "--out", str(tmp_path / "p.json"), "--seed", "-1"])
    assert result.exit_code == 2 and "--seed" in result.output
    result = runner.invoke(app, ["calibrate", str(tmp_path), "--out", str(tmp_path / "no" / "such" / "camera.yaml")])
    assert result.exit_code == 1 and "the folder" in result.output and "does not exist" in result.output
    result = runner.invoke(app, ["plan", "selfcal", "--out", str(tmp_path)])
    assert result.exit_code == 1 and "is a folder; give the name of a file in it" in result.output
    assert not (tmp_path / "p.json").exists() and not list(tmp_path.parent.glob(".*.tmp"))


def test_a_config_that_is_not_a_text_file_is_one_line(tmp_path):
    binary = tmp_path / "bad.toml"
    binary.write_bytes(b"\xff\xfe[stage]\n")
    for path, problem in ((binary, "is not UTF-8 text (byte 0); save it as UTF-8"), (tmp_path, "is a folder; give the rig.toml in it")):
        result = runner.invoke(app, ["config", "check", str(path)])
        assert result.exit_code == 1 and problem in result.output and "Traceback" not in result.output, result.output
        result = runner.invoke(app, ["plan", "selfcal", "--out", str(tmp_path / "p.json"), "--config", str(path)])
        assert result.exit_code == 1 and problem in result.output, result.output


def test_a_full_disk_is_said_in_words():
    import errno

    from rig.app.errors import explain

    error = OSError(errno.ENOSPC, "No space left on device", "/data/s1/session.json")
    assert explain(error) == (
        "the disk is full writing /data/s1/session.json; free some space, then run the command again (an acquisition resumes with --resume)"
    )
    assert explain(ValueError("plain")) == "plain"


def test_a_user_s_mistake_is_one_line_and_a_bug_keeps_its_traceback():
    """The one translation site: the CLI's top-level group, for every command under it."""
    import errno

    import typer

    from calib.errors import CalibrationError
    from drivers.stage.errors import LimitViolation
    from rig.app.errors import Failure, is_user_error
    from rig.cli import _Commands
    from rig.plan import PlanError

    assert all(is_user_error(e) for e in (PlanError("p"), LimitViolation("l"), CalibrationError("c"), OSError(errno.ENOENT, "gone")))
    assert not any(is_user_error(e) for e in (ValueError("v"), KeyError("k"), OSError("no errno: raised by code, not the system")))

    raised: list[Exception] = []
    probe = typer.Typer(cls=_Commands)
    sub = typer.Typer()
    probe.add_typer(sub, name="sub")

    @sub.command("go")
    def go() -> None:
        raise raised[0]

    @probe.command("other")
    def other() -> None:
        raise raised[0]

    for error, code in ((PlanError("the plan is bad; fix it"), 1), (Failure("stopped by SIGINT", exit_code=130), 130)):
        raised[:] = [error]
        result = CliRunner().invoke(probe, ["sub", "go"])
        assert result.exit_code == code and result.output.strip() == f"error: {error}", result.output
    raised[:] = [ValueError("a bug")]
    result = CliRunner().invoke(probe, ["other"])
    assert isinstance(result.exception, ValueError) and "error: a bug" not in result.output


def test_files_a_config_names_are_found_from_its_folder_and_must_exist(tmp_path, monkeypatch):
    from fakes.world import default_world
    from rig.config import ConfigError, load_config
    from rig.storage import write_model_atomic

    rig_folder = tmp_path / "rig"
    rig_folder.mkdir()
    write_model_atomic(rig_folder / "world.json", default_world(2))
    (rig_folder / "rig.toml").write_text('[fake]\nworld = "world.json"\n')
    monkeypatch.chdir(tmp_path)  # run from elsewhere
    assert load_config(rig_folder / "rig.toml").fake.world == str(rig_folder / "world.json")
    (rig_folder / "drives.toml").write_text(
        '[stage]\ndriver = "cia402"\ncan_channel = "can0"\neds = "drives.eds"\n'
        '[[stage.axes]]\nname = "x"\nnode_id = 1\nunits_per_mm = 1000.0\nminimum_mm = 0.0\nmaximum_mm = 100.0\n'
    )
    with pytest.raises(ConfigError, match=r"the EDS file .*drives.eds does not exist"):
        load_config(rig_folder / "drives.toml")


def test_an_edited_world_file_is_a_different_rig_to_resume_on(tmp_path, small_rig_config):
    import json

    from rig.config import load_config
    from rig.session import hardware_digest

    before = hardware_digest(load_config(small_rig_config))
    world = tmp_path / "world.json"
    data = json.loads(world.read_text())
    data["camera"]["fu"] += 1.0
    world.write_text(json.dumps(data))
    assert hardware_digest(load_config(small_rig_config)) != before
