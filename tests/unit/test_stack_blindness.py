"""Free space is not blindness: all-inf scans keep driving, missing or all-NaN scans brake."""

import numpy as np
import pytest

from pipeline.control import ControlConfig
from pipeline.stack import Stack, StackConfig, sensor_blind
from pipeline.types import RobotState, Scan

ANG = -np.pi + 2 * np.pi * np.arange(360) / 360


def _scans(value):
    return tuple(Scan(t_s=0.0, sensor=s, mount_pose=m, angles_rad=ANG, ranges_m=np.full(360, value))
                 for s, m in (("front", (0.035, 0, 0)), ("rear", (-0.516, 0, np.pi))))


@pytest.mark.parametrize("value,scans_present,blind", [
    (np.inf, True, False), (np.nan, True, True), (np.inf, False, True)])
def test_sensor_blind_tells_free_space_from_a_failed_sensor(value, scans_present, blind):
    scans = _scans(value) if scans_present else ()
    assert sensor_blind(scans, "empty_scan") is blind
    assert sensor_blind(_scans(1.0), "ok") is False
    assert sensor_blind(_scans(1.0), "bad_pose") is True


def test_open_space_keeps_driving_to_the_goal():
    from pipeline.planning import PlannerConfig

    cfg = StackConfig(control=ControlConfig(controller="go_to_goal"),
                      planning=PlannerConfig(attractor="goal"))
    stack = Stack(cfg, goal_xy=np.array([20.0, 0.0]))
    pose, v = np.zeros(3), 0.0
    for k in range(40):
        t = 0.05 * k
        cmd, _ = stack.step(_scans(np.inf), RobotState(t_s=t, pose=pose, twist=(v, 0.0)), None, t)
        v = cmd.v_mps
        pose = pose + np.array([v * 0.05, 0.0, 0.0])
    assert v > 0.3 and "blind" not in stack.fault_counts


def test_all_nan_scans_brake_after_the_blind_timeout():
    from pipeline.planning import PlannerConfig

    cfg = StackConfig(control=ControlConfig(controller="go_to_goal"),
                      planning=PlannerConfig(attractor="goal"))
    stack = Stack(cfg, goal_xy=np.array([20.0, 0.0]))
    pose, v = np.zeros(3), 0.0
    for k in range(60):
        t = 0.05 * k
        scans = _scans(np.inf) if k < 20 else _scans(np.nan)
        cmd, _ = stack.step(scans, RobotState(t_s=t, pose=pose, twist=(v, 0.0)), None, t)
        v = cmd.v_mps
        pose = pose + np.array([v * 0.05, 0.0, 0.0])
    assert abs(v) <= 0.05 and stack.fault_counts.get("blind", 0) > 0
