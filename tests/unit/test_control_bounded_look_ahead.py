"""§6.6: the bounded MPC's DS evaluated at the robot centre (default) or at the point P ε ahead
(``bounded_mpc.modulate_at = "look_ahead"``, V_P = ξ̇(P), Eq. 6.70-6.71)."""

import numpy as np
import pytest

from pipeline.control import BoundedMpcConfig, ControlConfig
from pipeline.control.references import planning_state, point_p
from pipeline.planning import DSPlanner, PlannerConfig
from pipeline.stack import Stack, StackConfig
from pipeline.types import RobotState, Scan

ANG = -np.pi + 2 * np.pi * np.arange(360) / 360
STATE = RobotState(t_s=0.0, pose=[1.0, 2.0, 0.5 * np.pi], twist=(0.2, 0.0))


def _bounded(modulate_at, eps=0.1):
    return ControlConfig(controller="bounded_mpc", deadline_ms=1e4,
                         bounded_mpc=BoundedMpcConfig(epsilon_m=eps, modulate_at=modulate_at))


def test_planning_state_is_the_robot_centre_unless_the_bounded_mpc_looks_ahead():
    assert planning_state(STATE, ControlConfig()) is STATE
    assert planning_state(STATE, _bounded("centre")) is STATE
    nmpc = ControlConfig(bounded_mpc=BoundedMpcConfig(modulate_at="look_ahead"))
    assert planning_state(STATE, nmpc) is STATE  # the key is read only with the bounded MPC
    at_p = planning_state(STATE, _bounded("look_ahead", 0.1))
    np.testing.assert_allclose(at_p.pose, [1.0, 2.1, 0.5 * np.pi], atol=1e-12)
    np.testing.assert_allclose(at_p.position, point_p(STATE.pose, 0.1))
    np.testing.assert_array_equal(at_p.twist, STATE.twist)


def test_unknown_modulation_point_is_rejected():
    with pytest.raises(ValueError, match="modulate_at"):
        ControlConfig(bounded_mpc=BoundedMpcConfig(modulate_at="front"))


def test_stack_with_look_ahead_plans_the_ds_at_p():
    scans = tuple(Scan(t_s=0.0, sensor=s, mount_pose=m, angles_rad=ANG, ranges_m=np.full(360, np.inf))
                  for s, m in (("front", (0.035, 0, 0)), ("rear", (-0.516, 0, np.pi))))
    planning = PlannerConfig(attractor="goal")
    goal = np.array([1.4, 2.0])  # close enough that ξ̇ is not saturated: f(P) ≠ f(centre)
    plans = {}
    for where in ("centre", "look_ahead"):
        stack = Stack(StackConfig(control=_bounded(where), planning=planning), goal_xy=goal)
        _, info = stack.step(scans, STATE, None, 0.0)
        plans[where] = info.plan.xi_dot
    expected = DSPlanner(planning).step(planning_state(STATE, _bounded("look_ahead")), None, None,
                                        goal, 0.0).xi_dot
    np.testing.assert_allclose(plans["look_ahead"], expected)
    np.testing.assert_allclose(plans["look_ahead"], [0.4, -0.1])  # −(P − goal), P = (1, 2.1)
    np.testing.assert_allclose(plans["centre"], [0.4, 0.0])
