"""Non-linear MPC controllers of the unicycle: position control (§6.4) and velocity control (§6.5).

The controllers turn the planner's output into references (heading Eq. 6.49–6.53, positions,
the direction of travel) and solve :class:`~pipeline.control.nmpc_problem.NmpcProblem` (the
transcription, costs and constraints are documented there) inside the real-time guard.
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from pipeline.control.config import GAIN_SETS, ControlConfig
from pipeline.control.guard import GuardedController, RawSolution
from pipeline.control.nmpc_problem import NmpcProblem
from pipeline.control.references import (
    DirectionState,
    heading_reference,
    implied_direction,
    reference_positions,
    travel_direction,
    unwrap_near,
)
from pipeline.types import PlannerOutput, RobotState

__all__ = ["NmpcProblem", "NmpcVelocityController", "NmpcPositionController"]


class _NmpcController(GuardedController):
    kind = ""
    #: (index of the heading weight, index of the weight it is raised to while turning round)
    _turn_weights = (0, 1)

    def __init__(self, config: ControlConfig, problem: Optional[NmpcProblem] = None) -> None:
        sub = config.nmpc_velocity if self.kind == "velocity" else config.nmpc_position
        self.problem = problem or NmpcProblem(
            self.kind,
            config.horizon,
            config.dt_s,
            config.integrator,
            config.solver,
            config.limits,
            config.max_iter,
            config.tol,
            config.jit,
            sub.accel_weight,
            sub.jerk_limits,
            config.deadline_ms / 1000.0 if config.deadline_clock == "wall" else None,
            sub.jerk_scope,
            config.rti_qpsol,
            config.rti_iterations,
            config.codegen,
        )
        self._w_prev: Optional[np.ndarray] = None
        self._prev_prev: Optional[np.ndarray] = None
        self._direction_state = DirectionState()
        super().__init__(config)

    def _reset_impl(self) -> None:
        self._w_prev = None
        self._prev_prev = None
        self._direction_state = DirectionState()

    def _on_failure(self) -> None:
        self._w_prev = None

    def _weights(self) -> np.ndarray:
        raise NotImplementedError

    def _references(self, state: RobotState, plan: PlannerOutput) -> Tuple[float, np.ndarray]:
        raise NotImplementedError

    def _direction(
        self, theta_ref: float, state0: np.ndarray, plan: PlannerOutput
    ) -> Tuple[int, bool]:
        """Sign restriction of v for this solve (0: free) and whether the robot is turning round
        (:func:`~pipeline.control.references.travel_direction`, the same rule for both forms)."""
        c = self.config.nmpc_velocity if self.kind == "velocity" else self.config.nmpc_position
        if not c.travel_direction:
            return 0, False
        implied = implied_direction(
            plan.xi_dot,
            theta_ref,
            c.direction_margin_rad,
            self.config.nmpc_velocity.min_speed_for_heading_mps,
        )
        direction, self._direction_state = travel_direction(
            implied,
            theta_ref,
            float(state0[2]),
            float(state0[3]),
            self._w_prev is None,
            self._direction_state,
            self.dt_s,
            c.direction_trigger_rad,
            c.direction_reversing_mps,
            c.direction_reversing_s,
        )
        return direction, self._direction_state.turning_round

    def _solve(self, state, plan, t_s, prev) -> RawSolution:
        prev = np.asarray(prev, dtype=float)
        state0 = np.concatenate([state.pose, prev])
        if self.problem.jerk:  # previous acceleration from the last two issued commands
            lim = self.config.limits
            a_prev = (
                np.zeros(2) if self._prev_prev is None else (prev - self._prev_prev) / self.dt_s
            )
            a_max = np.array([lim.accel_max_mps2, lim.ang_accel_max_radps2])
            state0 = np.concatenate([state0, np.clip(a_prev, -a_max, a_max)])
        self._prev_prev = prev
        theta_ref, ref = self._references(state, plan)
        theta_ref = unwrap_near(theta_ref, state.pose[2])
        warm = self._w_prev if self.config.warm_start else None
        direction, turning_round = self._direction(theta_ref, state0, plan)
        weights = self._weights()
        if turning_round:  # the heading weighs like the tracked quantity until it faces θ_ref
            weights = weights.copy()
            th, like = self._turn_weights
            weights[th] = max(weights[th], weights[like])
        res = self.problem.solve(state0, theta_ref, ref, weights, None, direction, warm)
        if res["success"]:
            self._w_prev = res["w"]
        return RawSolution(
            ok=res["success"],
            v_mps=float(res["inputs"][0, 0]),
            omega_radps=float(res["inputs"][0, 1]),
            horizon_states=res["states"][:, :3],
            horizon_inputs=res["inputs"],
            message="" if res["success"] else res["status"],
        )


class NmpcVelocityController(_NmpcController):
    """nMPC velocity control (§6.5): tracks ``plan.xi_dot`` and a heading (Eq. 6.48–6.53)."""

    kind = "velocity"
    name = "nmpc_velocity"

    def _weights(self) -> np.ndarray:
        g = GAIN_SETS[self.config.nmpc_velocity.gain_set]
        return np.array([g.q_theta**2, g.q_vx**2, g.q_vy**2, g.r_v**2, g.r_omega**2])

    def _references(self, state, plan):
        c = self.config.nmpc_velocity
        theta_ref = heading_reference(
            c.heading,
            state.pose,
            plan.xi_dot,
            plan.attractor_velocity,
            plan.attractor,
            c.sigmoid_s,
            c.sigmoid_n,
            c.reverse_flip,
            c.min_speed_for_heading_mps,
        )
        return theta_ref, np.asarray(plan.xi_dot, dtype=float)


class NmpcPositionController(_NmpcController):
    """nMPC position control (§6.4, Algorithm 6): tracks the DS integrated along the horizon."""

    kind = "position"
    name = "nmpc_position"
    _turn_weights = (2, 0)  # weights (q_x², q_y², q_θ², r_v², r_ω²): q_θ² raised to q_x²

    def _weights(self) -> np.ndarray:
        c = self.config.nmpc_position
        return np.array([c.q_x**2, c.q_y**2, c.q_theta**2, c.r_v**2, c.r_omega**2])

    def _references(self, state, plan):
        c = self.config.nmpc_position
        theta_ref = heading_reference(
            "velocity",
            state.pose,
            plan.xi_dot,
            None,
            None,
            0,
            0,
            False,
            self.config.nmpc_velocity.min_speed_for_heading_mps,
        )
        p_ref = reference_positions(
            state.pose,
            plan.xi_dot,
            self.config.dt_s,
            self.config.horizon + 1,
            c.reference,
            c.lookahead_steps,
        )
        return theta_ref, p_ref
