"""Property: every command of every controller respects Table 6.1 speed limits and the
acceleration limits relative to the previous command, and is finite, for random states and DS
references (including zero, huge and backwards references)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.control import ControlConfig, make_controller
from pipeline.types import PlannerOutput, RobotLimits, RobotState

LIM = RobotLimits()
DT = 0.05
KINDS = ("nmpc_velocity", "nmpc_position", "bounded_mpc", "stabilized_feedback", "flatness")


@pytest.fixture(scope="module")
def controllers():
    return {k: make_controller(ControlConfig(controller=k)) for k in KINDS}


coord = st.floats(-20.0, 20.0, allow_nan=False)
angle = st.floats(-10.0, 10.0, allow_nan=False)
speed = st.floats(-3.0, 3.0, allow_nan=False)
twist_v = st.floats(LIM.v_min_mps * 1.2, LIM.v_max_mps * 1.2, allow_nan=False)
twist_w = st.floats(-LIM.omega_max_radps * 1.2, LIM.omega_max_radps * 1.2, allow_nan=False)


def _check(cmd, prev):
    pv, pw = LIM.clip(*prev)
    assert np.isfinite(cmd.v_mps) and np.isfinite(cmd.omega_radps)
    assert LIM.v_min_mps - 1e-9 <= cmd.v_mps <= LIM.v_max_mps + 1e-9
    assert abs(cmd.omega_radps) <= LIM.omega_max_radps + 1e-9
    assert abs(cmd.v_mps - pv) <= LIM.accel_max_mps2 * DT + 1e-9
    assert abs(cmd.omega_radps - pw) <= LIM.ang_accel_max_radps2 * DT + 1e-9


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(x=coord, y=coord, th=angle, v=twist_v, w=twist_w, vx=speed, vy=speed, vx2=speed, vy2=speed,
       ax=coord, ay=coord)
def test_every_command_respects_table_6_1_bounds(controllers, kind, x, y, th, v, w, vx, vy, vx2,
                                                 vy2, ax, ay):
    ctl = controllers[kind]
    ctl.reset()
    state = RobotState(0.0, [x, y, th], [v, w])
    cmd1 = ctl.step(state, PlannerOutput(xi_dot=[vx, vy], attractor=[ax, ay],
                                         attractor_velocity=[vy, vx]), 0.0)
    _check(cmd1, (v, w))
    # second step: bounded relative to the first command (not to the measured twist)
    state2 = RobotState(DT, [x + 0.01, y, th + 0.01], [-v, -w])
    cmd2 = ctl.step(state2, PlannerOutput(xi_dot=[vx2, vy2], attractor=[ax, ay]), DT)
    _check(cmd2, (cmd1.v_mps, cmd1.omega_radps))


@pytest.mark.parametrize("kind", ["nmpc_velocity", "bounded_mpc"])
@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(faults=st.lists(st.sampled_from(["", "failure", "nan", "exception"]), min_size=5,
                       max_size=40),
       vx=speed, vy=speed)
def test_random_fault_sequences_never_break_the_bounds(controllers, kind, faults, vx, vy):
    """Whatever fails when, every command is finite and within the limits w.r.t. the last one."""
    ctl = controllers[kind]
    ctl.reset()
    pose = np.array([0.0, 0.0, 0.0])
    prev = (0.0, 0.0)
    for i, fault in enumerate(faults):
        if fault:
            getattr(ctl, f"inject_{fault}")()
        cmd = ctl.step(RobotState(i * DT, pose, prev), PlannerOutput(xi_dot=[vx, vy],
                                                                      attractor=[5.0, 0.0]), i * DT)
        _check(cmd, prev)
        assert (cmd.status.value == "ok") == (fault == "")
        prev = (cmd.v_mps, cmd.omega_radps)
        pose = pose + DT * np.array([prev[0] * np.cos(pose[2]), prev[0] * np.sin(pose[2]), prev[1]])
