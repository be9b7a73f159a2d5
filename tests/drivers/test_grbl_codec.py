import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.stage import MalformedReply
from drivers.stage import grbl_codec as codec


def test_status_reports_in_machine_and_work_coordinates():
    report = codec.parse_status("<Idle|MPos:-1.000,2.500,-30.125|FS:0,0>")
    assert report.state == "Idle" and report.substate is None
    np.testing.assert_allclose(report.machine_mm, [-1.0, 2.5, -30.125])
    work = codec.parse_status("<Run|WPos:-20.000,0.000,0.000|Bf:15,128|FS:500,0|WCO:20.000,1.000,0.000>")
    np.testing.assert_allclose(work.machine_mm, [0.0, 1.0, 0.0])
    np.testing.assert_allclose(work.wco_mm, [20.0, 1.0, 0.0])
    # WCO is sent only every 10-30 reports: the last one seen converts the others.
    later = codec.parse_status("<Idle|WPos:-5.000,0.000,0.000|FS:0,0>", last_wco_mm=work.wco_mm)
    np.testing.assert_allclose(later.machine_mm, [15.0, 1.0, 0.0])
    hold = codec.parse_status("<Hold:0|MPos:0.000,0.000,0.000|FS:0,0>")
    assert (hold.state, hold.substate) == ("Hold", 0)


def test_lines_that_are_not_status_reports_are_refused_and_broken_reports_are_malformed():
    for line in ("ok", "<9|Z:<Idle|MPos:0,0,0|FS:0,0>", "<Bogus|MPos:0,0,0>", "Idle|MPos:0,0,0"):
        assert codec.parse_status(line) is None, line
    broken = {
        "<Idle|MPos:0.0,x,0.0>": "not a number",
        "<Run|MPos:-90.873,-98.737|FS:7399,0>": "has 2 coordinates, not 3",  # seen from a real link
        "<Idle|MPos:0,0,0,0|FS:0,0>": "has 4 coordinates",
        "<Idle|MPos:nan,0,0>": "not a number",
        "<Idle|MPos:inf,0,0>": "not a number",
        "<Idle|MPos:١,0,0>": "not a number",  # Arabic-Indic digit: float() would take it
        "<Idle|WPos:0,0,0|WCO:1,2>": "has 2 coordinates",
        "<Idle|MPos:" + "9" * 5000 + ",0,0>": "not a number",
    }
    for line, problem in broken.items():
        with pytest.raises(MalformedReply, match=problem):
            codec.parse_status(line)
    with pytest.raises(MalformedReply, match="setting \\$0 ="):
        codec.parse_setting("$0=e")
    assert codec.parse_code("error:٣", "error") is None and codec.parse_code("error:" + "9" * 5000, "error") is None


@settings(max_examples=3000, deadline=None, derandomize=True)
@given(st.text(alphabet=st.sampled_from(list("<>|:,.-+0123456789eEinfaXYZMPosWCOIdleRunHold$=١ ")), max_size=60))
def test_any_line_is_a_report_nothing_or_malformed_never_another_error(line):
    try:
        report = codec.parse_status(line)
        codec.parse_setting(line)
        codec.parse_code(line, "error")
    except MalformedReply:
        return
    if report is not None and report.machine_mm is not None:
        assert report.machine_mm.shape == (3,) and np.all(np.isfinite(report.machine_mm))


def test_settings_codes_and_move_lines():
    assert codec.parse_setting("$130=200.000") == (130, 200.0)
    assert codec.parse_setting("[MSG:Caution: Unlocked]") is None
    assert codec.parse_code("error:22", "error") == 22 and codec.parse_code("ALARM:3", "ALARM") == 3
    assert codec.parse_code("ok", "error") is None
    assert codec.alarm_text(9).startswith("Homing fail. Could not find limit switch")
    assert codec.error_text(9) == "G-code locked out during alarm or jog state."
    assert codec.move_line([-1.5, 0.0, 12.34567], "XYZ", 3000) == b"G90 G1 X-1.5000 Y0.0000 Z12.3457 F3000.0\n"
    settings = codec.GrblSettings.from_values(
        {100: 250, 101: 250, 102: 400, 110: 500, 111: 500, 112: 300, 120: 10, 121: 10, 122: 5, 130: 200, 131: 150, 132: 80, 20: 1, 22: 1}
    )
    assert settings.max_travel_mm.tolist() == [200, 150, 80] and settings.soft_limits and settings.homing
