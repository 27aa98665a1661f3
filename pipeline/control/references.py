"""References derived from the DS output (thesis §6.4–6.6): heading methods, reference poses and
the point the DS is evaluated at."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np

from pipeline.control.config import ControlConfig
from pipeline.types import RobotState, wrap_angle

__all__ = [
    "heading_from_velocity",
    "heading_from_target",
    "sigmoid_heading",
    "heading_reference",
    "unwrap_near",
    "implied_direction",
    "DirectionState",
    "travel_direction",
    "reference_positions",
    "point_p",
    "planning_state",
]


def heading_from_velocity(xi_dot, fallback_rad: float, min_speed: float = 1e-3) -> float:
    """Eq. 6.49 (and 6.32): θ_ref = atan2(ẏ, ẋ); ``fallback_rad`` when the DS velocity is ~0."""
    xi_dot = np.asarray(xi_dot, dtype=float)
    if not np.all(np.isfinite(xi_dot)) or np.hypot(*xi_dot) < min_speed:
        return float(fallback_rad)
    return float(np.arctan2(xi_dot[1], xi_dot[0]))


def heading_from_target(target_velocity, fallback_rad: float, min_speed: float = 1e-3) -> float:
    """Eq. 6.50: θ_ref = atan2 of the target's velocity (fallback when the target is still)."""
    return heading_from_velocity(target_velocity, fallback_rad, min_speed)


def sigmoid_heading(
    theta_mod: float,
    theta_target: float,
    position,
    attractor,
    s: float = 20.0,
    n: float = 0.5,
    reverse_flip: bool = True,
) -> float:
    """Eq. 6.51–6.53: a sigmoid blend of the modulation angle and the target heading.

    d = ‖p − p_attr‖ − n (Eq. 6.53); far from the attractor (d > 0) θ_mod dominates, near it
    θ_target.  When |θ_mod − θ_target| > π/2 the thesis "changes the sign" of θ_mod to avoid
    spinning; with ``reverse_flip`` we take θ_mod + π (drive backwards along the DS), see
    :class:`~pipeline.control.config.NmpcVelocityConfig`.  The blend is done on the wrapped angle
    difference (θ_target + σ·wrap(θ_mod − θ_target)) so that it never jumps across ±π.
    """
    diff = float(wrap_angle(theta_mod - theta_target))
    if abs(diff) > np.pi / 2.0:
        if reverse_flip:
            theta_mod = float(wrap_angle(theta_mod + np.pi))
        else:
            theta_mod = -theta_mod
        diff = float(wrap_angle(theta_mod - theta_target))
    d = float(np.linalg.norm(np.asarray(position, float) - np.asarray(attractor, float))) - n
    z = float(np.clip(s * d, -60.0, 60.0))
    w_mod = 1.0 / (1.0 + np.exp(-z))  # Eq. 6.52 with +: weight of θ_mod
    return float(wrap_angle(theta_target + w_mod * diff))


def heading_reference(
    method: str,
    pose,
    xi_dot,
    target_velocity,
    attractor,
    s,
    n,
    reverse_flip,
    min_speed: float = 1e-3,
) -> float:
    """Dispatch over the three methods of §6.5 ("velocity" | "target" | "sigmoid")."""
    theta = float(pose[2])
    theta_mod = heading_from_velocity(xi_dot, theta, min_speed)
    if method == "velocity":
        return theta_mod
    theta_target = heading_from_target(target_velocity, theta_mod, min_speed)
    if method == "target":
        return theta_target
    if method == "sigmoid":
        return sigmoid_heading(theta_mod, theta_target, pose[:2], attractor, s, n, reverse_flip)
    raise ValueError(f"unknown heading method {method!r}")


def unwrap_near(angle_rad: float, reference_rad: float) -> float:
    """``angle`` + 2πk within π of ``reference`` (makes (θ − θ_ref)² meaningful)."""
    return float(reference_rad + wrap_angle(angle_rad - reference_rad))


def implied_direction(
    xi_dot, theta_ref: float, margin_rad: float = 0.2, min_speed: float = 1e-3
) -> int:
    """The direction of travel a heading reference implies for a DS velocity: +1 forward when ξ̇
    points within π/2 − ``margin_rad`` of ``theta_ref``, −1 beyond π/2 + ``margin_rad`` (the rule
    of the sigmoid heading's flip, Eq. 6.51–6.53), 0 in between or when ‖ξ̇‖ < ``min_speed``."""
    xi_dot = np.asarray(xi_dot, dtype=float)
    if not np.all(np.isfinite(xi_dot)) or np.hypot(*xi_dot) < min_speed:
        return 0
    band = float(np.sin(margin_rad))
    c = float(np.cos(np.arctan2(xi_dot[1], xi_dot[0]) - theta_ref))
    return 1 if c > band else (-1 if c < -band else 0)


@dataclass(frozen=True)
class DirectionState:
    """What :func:`travel_direction` carries from one control step to the next: whether the robot
    is turning round (forward travel held) and for how long it has reversed facing away."""

    turning_round: bool = False
    reversed_s: float = 0.0


def travel_direction(
    implied: int,
    theta_ref: float,
    heading_rad: float,
    v_prev: float,
    cold_start: bool,
    state: DirectionState,
    dt_s: float,
    trigger_rad: float = 0.75 * np.pi,
    reversing_mps: float = 0.05,
    reversing_s: float = 3.0,
) -> Tuple[int, DirectionState]:
    """(direction imposed on this solve: +1 forward or 0 free, the state for the next step).

    The velocity cost of Eq. 6.48 is the same for (v, θ) and (−v, θ + π), and with the thesis
    gains the heading term (q_θ = 1 against q_V = 10) cannot pay for a turn round within the
    horizon: the nMPC keeps the branch its warm start is on.  When the DS implies forward travel
    (``implied`` > 0, :func:`implied_direction`) forward is imposed

    * on a cold start (no previous solution to warm-start from: the first solve, or the one after
      a failure) unless the robot faces more than ``trigger_rad`` away from ``theta_ref``, for
      that step: otherwise that solve picks a branch from the DS alone and the warm start
      carries it on;
    * when the robot has reversed (v_prev < −``reversing_mps``) facing more than ``trigger_rad``
      away from ``theta_ref`` for ``reversing_s``: it turns round, and forward travel is held
      until it faces within π/2 of ``theta_ref`` or the DS stops implying it.

    A shorter reversal (a three-point turn) is left to the nMPC, and so is a reversal the DS
    implies (pushed out of an obstacle backwards, ``implied`` ≤ 0).  Forcing forward travel at
    every stop instead makes the robot turn on the spot, and a robot limited to the target's
    speed never makes up the distance that costs.
    """
    if implied <= 0:
        return 0, DirectionState()
    facing = abs(float(wrap_angle(heading_rad - theta_ref)))
    if state.turning_round and facing > 0.5 * np.pi:
        return 1, state
    away = facing > trigger_rad and v_prev < -reversing_mps
    reversed_s = state.reversed_s + dt_s if away else 0.0
    if reversed_s >= reversing_s - 1e-9:
        return 1, DirectionState(turning_round=True)
    start = cold_start and facing <= trigger_rad
    return (1 if start else 0), DirectionState(reversed_s=reversed_s)


def reference_positions(
    position, xi_dot, dt_s: float, n_stages: int, mode: str = "ramp", lookahead_steps: int = 1
) -> np.ndarray:
    """Reference positions for stages 0..n_stages-1 (Eq. 6.31).

    "next_pose": every stage gets p + dt·ξ̇ (thesis);
    "ramp": stage k gets p + (k + lookahead)·dt·ξ̇.
    """
    p = np.asarray(position, dtype=float)[:2]
    v = np.asarray(xi_dot, dtype=float)
    if mode == "next_pose":
        steps = np.ones(n_stages)
    elif mode == "ramp":
        steps = np.arange(n_stages, dtype=float) + float(lookahead_steps)
    else:
        raise ValueError(f"unknown reference mode {mode!r}")
    return p[None, :] + steps[:, None] * dt_s * v[None, :]


def point_p(pose, epsilon_m: float) -> np.ndarray:
    """The point P at distance ε ahead of the robot centre (Eq. 6.70)."""
    x, y, th = (float(c) for c in pose)
    return np.array([x + epsilon_m * np.cos(th), y + epsilon_m * np.sin(th)])


def planning_state(state: RobotState, config: ControlConfig) -> RobotState:
    """The state the DS is evaluated at: the robot's own, or with the bounded MPC and
    ``modulate_at = "look_ahead"`` the same state moved to P (Eq. 6.70, V_P = ξ̇(P), Eq. 6.71)."""
    if config.controller != "bounded_mpc" or config.bounded_mpc.modulate_at != "look_ahead":
        return state
    p = point_p(state.pose, config.bounded_mpc.epsilon_m)
    return RobotState(t_s=state.t_s, pose=np.array([p[0], p[1], state.pose[2]]), twist=state.twist)
