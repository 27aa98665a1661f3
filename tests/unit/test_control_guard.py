"""Real-time guard: injected failures, NaN, exceptions and overruns give FALLBACK/BRAKE commands."""

import numpy as np
import pytest

from pipeline.control import ControlConfig, FaultInjection, make_controller
from pipeline.types import CommandStatus, PlannerOutput, RobotLimits, RobotState

LIM = RobotLimits()
DT = 0.05
KINDS = ("nmpc_velocity", "nmpc_position", "bounded_mpc", "stabilized_feedback", "flatness")


@pytest.fixture(scope="module")
def controllers():
    return {k: make_controller(ControlConfig(controller=k, horizon=10)) for k in KINDS}


def _state(t=0.0, twist=(0.0, 0.0)):
    return RobotState(t, [0.0, 0.0, 0.0], twist)


PLAN = PlannerOutput(xi_dot=[0.5, 0.2], attractor=[5.0, 2.0])


def _assert_bounded(cmd, prev):
    assert np.isfinite(cmd.v_mps) and np.isfinite(cmd.omega_radps)
    assert LIM.v_min_mps - 1e-9 <= cmd.v_mps <= LIM.v_max_mps + 1e-9
    assert abs(cmd.omega_radps) <= LIM.omega_max_radps + 1e-9
    assert abs(cmd.v_mps - prev[0]) <= LIM.accel_max_mps2 * DT + 1e-9
    assert abs(cmd.omega_radps - prev[1]) <= LIM.ang_accel_max_radps2 * DT + 1e-9


def _warm_up(ctl, n=5):
    ctl.reset()
    cmd = None
    for i in range(n):
        cmd = ctl.step(_state(i * DT), PLAN, i * DT)
        assert cmd.status == CommandStatus.OK
    return cmd


@pytest.mark.parametrize("kind", KINDS)
def test_injected_solver_failure_falls_back_to_shifted_plan_then_brakes(controllers, kind):
    ctl = controllers[kind]
    last = _warm_up(ctl)
    ctl.inject_failure(count=50)
    prev = (last.v_mps, last.omega_radps)
    statuses = []
    for i in range(50):
        cmd = ctl.step(_state(1.0 + i * DT), PLAN, 1.0 + i * DT)
        _assert_bounded(cmd, prev)
        assert "solver failure" in cmd.message
        statuses.append(cmd.status)
        prev = (cmd.v_mps, cmd.omega_radps)
    assert statuses[-1] == CommandStatus.BRAKE
    if last.horizon_inputs is not None and last.horizon_inputs.shape[0] > 1:
        assert statuses[0] == CommandStatus.FALLBACK
        assert cmd.v_mps == 0.0 and cmd.omega_radps == 0.0  # braked to rest
    # recovers once the fault is gone
    assert ctl.step(_state(5.0), PLAN, 5.0).status == CommandStatus.OK


def test_fallback_uses_the_next_input_of_the_previous_plan(controllers):
    ctl = controllers["nmpc_velocity"]
    last = _warm_up(ctl)
    ctl.inject_failure()
    cmd = ctl.step(_state(1.0), PLAN, 1.0)
    assert cmd.status == CommandStatus.FALLBACK
    assert cmd.v_mps == pytest.approx(last.horizon_inputs[1, 0])
    assert cmd.omega_radps == pytest.approx(last.horizon_inputs[1, 1])
    np.testing.assert_allclose(cmd.horizon_inputs, last.horizon_inputs[1:])


@pytest.mark.parametrize("kind", ["nmpc_velocity", "bounded_mpc"])
def test_injected_overrun_is_discarded(controllers, kind):
    ctl = controllers[kind]
    last = _warm_up(ctl)
    ctl.inject_delay(60.0)  # deadline is 50 ms
    cmd = ctl.step(_state(1.0), PLAN, 1.0)
    assert cmd.status == CommandStatus.FALLBACK and "overrun" in cmd.message
    _assert_bounded(cmd, (last.v_mps, last.omega_radps))


@pytest.mark.parametrize("clock,extra", [("model", {"model_solve_ms": 2.0}), ("wall", {})])
def test_overrun_without_previous_plan_brakes(clock, extra):
    # "model": a modelled 2 ms solve against a 1 ms budget; "wall": no real solve fits in 1 ns
    deadline = 1.0 if clock == "model" else 1e-6
    ctl = make_controller(ControlConfig(controller="stabilized_feedback", deadline_ms=deadline,
                                        deadline_clock=clock, **extra))
    cmd = ctl.step(_state(twist=(1.0, -1.0)), PLAN, 0.0)
    assert cmd.status in (CommandStatus.FALLBACK, CommandStatus.BRAKE)
    assert "overrun" in cmd.message and f"({clock})" in cmd.message
    _assert_bounded(cmd, (1.0, -1.0))


def test_modelled_deadline_ignores_the_real_solve_time():
    # a budget no real solve meets; with the modelled clock (0 ms per solve) nothing overruns
    ctl = make_controller(ControlConfig(controller="stabilized_feedback", deadline_ms=1e-6))
    cmd = ctl.step(_state(twist=(0.5, 0.0)), PLAN, 0.0)
    assert cmd.status == CommandStatus.OK and cmd.judged_ms == 0.0 and cmd.solve_ms > 0.0


@pytest.mark.parametrize("fault", ["nan", "exception"])
def test_injected_nan_or_exception_gives_bounded_fallback(controllers, fault):
    ctl = controllers["nmpc_position"]
    last = _warm_up(ctl)
    getattr(ctl, f"inject_{fault}")()
    cmd = ctl.step(_state(1.0), PLAN, 1.0)
    assert cmd.status == CommandStatus.FALLBACK
    _assert_bounded(cmd, (last.v_mps, last.omega_radps))


def test_non_finite_inputs_brake_from_the_measured_twist(controllers):
    ctl = controllers["nmpc_velocity"]
    ctl.reset()
    bad = PlannerOutput(xi_dot=[np.nan, 0.0], attractor=[1.0, 0.0])
    cmd = ctl.step(_state(twist=(0.8, 0.5)), bad, 0.0)
    assert cmd.status == CommandStatus.BRAKE and "non-finite" in cmd.message
    assert cmd.v_mps == pytest.approx(0.8 - LIM.accel_max_mps2 * DT)
    assert cmd.omega_radps == pytest.approx(0.5 - LIM.ang_accel_max_radps2 * DT)


def test_fault_injection_from_config_steps():
    cfg = ControlConfig(controller="bounded_mpc", faults=FaultInjection(fail_steps=(2,),
                                                                        delay_steps=(4,),
                                                                        delay_ms=80.0))
    ctl = make_controller(cfg)
    statuses = [ctl.step(_state(i * DT), PLAN, i * DT).status for i in range(6)]
    assert statuses == [CommandStatus.OK, CommandStatus.OK, CommandStatus.FALLBACK,
                        CommandStatus.OK, CommandStatus.FALLBACK, CommandStatus.OK]


def test_reset_clears_previous_command(controllers):
    ctl = controllers["bounded_mpc"]
    _warm_up(ctl)
    ctl.reset()
    assert ctl.previous_command is None


def test_make_controller_builds_every_kind_behind_the_protocol(controllers):
    from pipeline.control import Controller

    assert isinstance(make_controller(), Controller)
    assert all(isinstance(c, Controller) for c in controllers.values())
    with pytest.raises(ValueError):
        ControlConfig(controller="pid")
    with pytest.raises(ValueError):
        ControlConfig(solver="snopt")
