"""Stabilized feedback control (Khoukhi & Shahab [27]; thesis §6.2, Eq. 6.14–6.21).

Law (pose → goal pose ξ_f):

    ẽ = ξ − ξ_f (Eq. 6.15),  e = R(θ_f)·ẽ (Eq. 6.16–6.17),
    ρ = ‖(e_x, e_y)‖,  γ = atan2(e_y, e_x) − e_θ + π,  δ = γ + e_θ       (Eq. 6.14 on e)
    v = k1 ρ cos γ,  ω = k2 γ + (sin γ cos γ / γ)(γ + k3 δ)             (Eq. 6.18)
    v = k1 ρ,        ω = k3 δ                      when γ ≈ 0            (Eq. 6.19)

``bound_gamma`` wraps e_θ and γ to [−π, π): without it γ can end at 2π instead of 0 (thesis
§6.2.1 Test 2, Fig. 6.7) and the robot oscillates.  δ is left unwrapped: wrapping it too makes
Test 1 take ≈124 s instead of the thesis's 40–50 s (with γ bounded only: ≈40 s, measured).

Also here: :func:`simulate_to_pose` (Test 1: [0, −5, 0] → [0, 5, −π/2], k = (0.1, 0.3, 1.5)),
the DS-fed closed loop :func:`run_ds_scenario` and the 8³ = 512 gain grid search
:func:`grid_search` with the distance and derivative costs of Eq. 6.20–6.21.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Callable, Dict, Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np

from pipeline.control.guard import GuardedController, RawSolution
from pipeline.control.references import heading_from_velocity
from pipeline.control.unicycle import UnicycleSim
from pipeline.types import RobotLimits, wrap_angle

__all__ = [
    "stabilized_feedback_law",
    "StabilizedFeedbackController",
    "simulate_to_pose",
    "TEST1_START",
    "TEST1_GOAL",
    "TEST1_GAINS",
    "GRID_VALUES",
    "GridScenario",
    "linear_ds",
    "run_ds_scenario",
    "distance_cost",
    "derivative_cost",
    "grid_cells",
    "grid_search",
]

TEST1_START = (0.0, -5.0, 0.0)
TEST1_GOAL = (0.0, 5.0, -np.pi / 2.0)
TEST1_GAINS = (0.1, 0.3, 1.5)
#: Eight equally spaced values in [0.1, 30] (§6.2.1 Test 4): 0.1, 4.37, …, 30.
GRID_VALUES = tuple(float(v) for v in np.linspace(0.1, 30.0, 8))


def stabilized_feedback_law(
    pose, goal, k: Sequence[float], bound_gamma: bool = True, gamma_eps: float = 1e-6
) -> Tuple[float, float]:
    """(v, ω) of Eq. 6.14–6.19 driving ``pose`` (x, y, θ) to ``goal`` (x_f, y_f, θ_f)."""
    x, y, th = (float(c) for c in pose)
    xf, yf, thf = (float(c) for c in goal)
    k1, k2, k3 = (float(c) for c in k)
    c, s = np.cos(thf), np.sin(thf)
    dx, dy = x - xf, y - yf
    ex, ey = c * dx + s * dy, -s * dx + c * dy
    eth = th - thf
    if bound_gamma:
        eth = float(wrap_angle(eth))
    rho = float(np.hypot(ex, ey))
    gamma = float(np.arctan2(ey, ex)) - eth + np.pi
    if bound_gamma:
        gamma = float(wrap_angle(gamma))
    delta = gamma + eth  # not wrapped: bounding γ alone is the thesis fix (Test 2, Fig. 6.9)
    if abs(gamma) < gamma_eps:
        return k1 * rho, k3 * delta  # Eq. 6.19, feedback law for γ ≈ 0
    v = k1 * rho * np.cos(gamma)
    w = k2 * gamma + np.sin(gamma) * np.cos(gamma) / gamma * (gamma + k3 * delta)
    return float(v), float(w)


class StabilizedFeedbackController(GuardedController):
    """Eq. 6.18 fed by the DS: goal pose = ξ + lookahead·ξ̇, heading atan2(ξ̇) (Eq. 6.31–6.32)."""

    name = "stabilized_feedback"

    def _solve(self, state, plan, t_s, prev) -> RawSolution:
        c = self.config.stabilized_feedback
        goal = _goal_from_ds(state.pose, plan.xi_dot, c.lookahead_s)
        v, w = stabilized_feedback_law(
            state.pose, goal, (c.k1, c.k2, c.k3), c.bound_gamma, c.gamma_eps
        )
        return RawSolution(
            ok=True, v_mps=v, omega_radps=w, horizon_states=np.stack([state.pose, goal])
        )


def _goal_from_ds(pose, xi_dot, lookahead_s: float) -> np.ndarray:
    pose = np.asarray(pose, dtype=float)
    xi_dot = np.asarray(xi_dot, dtype=float)
    th = heading_from_velocity(xi_dot, pose[2])
    p = pose[:2] + lookahead_s * xi_dot
    return np.array([p[0], p[1], th])


def _saturate(v: float, w: float, limits: Optional[RobotLimits]) -> Tuple[float, float]:
    return limits.clip(v, w) if limits is not None else (v, w)


def simulate_to_pose(
    start=TEST1_START,
    goal=TEST1_GOAL,
    gains: Sequence[float] = TEST1_GAINS,
    duration_s: float = 150.0,
    dt_s: float = 0.05,
    bound_gamma: bool = True,
    limits: Optional[RobotLimits] = RobotLimits(),
    integrator: str = "rk4",
) -> Dict[str, np.ndarray]:
    """Pose stabilisation on the ideal unicycle (Test 1/2 of §6.2.1); returns a log of arrays.

    Keys: t_s, pose (T × 3), v, omega, error (T × 3, ẽ of Eq. 6.15 with θ wrapped).
    The inputs are saturated to the speed limits (``limits=None``: not at all), not rate-limited,
    as in the thesis.
    """
    sim = UnicycleSim(pose=start, dt_s=dt_s, integrator=integrator)
    n = int(round(duration_s / dt_s))
    t = np.arange(n) * dt_s
    poses = np.empty((n, 3))
    u = np.empty((n, 2))
    goal = np.asarray(goal, dtype=float)
    for i in range(n):
        poses[i] = sim.pose
        v, w = stabilized_feedback_law(sim.pose, goal, gains, bound_gamma)
        v, w = _saturate(v, w, limits)
        u[i] = v, w
        sim.apply(v, w)
    err = poses - goal[None, :]
    err[:, 2] = wrap_angle(err[:, 2])
    return {"t_s": t, "pose": poses, "v": u[:, 0], "omega": u[:, 1], "error": err}


# --------------------------------------------------------------------------- grid search
@dataclass(frozen=True)
class GridScenario:
    """The DS-fed scenario of §6.2.1 Test 4 (start, goal, duration, noise)."""

    start: Tuple[float, float, float] = (0.0, -0.5, 0.0)
    goal: Tuple[float, float] = (10.0, 0.0)
    duration_s: float = 25.0
    dt_s: float = 0.05
    lookahead_s: float = 0.05  # thesis: the DS integrated one step (Eq. 6.31)
    max_speed_mps: float = 0.5
    input_noise_fraction: float = 0.0  # thesis Test 4: 0.05
    state_noise_sigma: Optional[Tuple[float, float, float]] = None  # thesis: (0.03, 0.03, 0.04)
    seed: int = 0


def linear_ds(goal, max_speed_mps: float = 0.5, gain: float = 1.0) -> Callable:
    """Linear DS −A(ξ − ξ_a) (Eq. 5.25), A = gain·I, saturated: the obstacle-free stand-in DS."""
    goal = np.asarray(goal, dtype=float)

    def ds(position: np.ndarray) -> np.ndarray:
        v = -gain * (np.asarray(position, dtype=float) - goal)
        n = float(np.hypot(*v))
        return v * (max_speed_mps / n) if n > max_speed_mps else v

    return ds


def distance_cost(positions: np.ndarray, goal) -> float:
    """Σ_t ‖p_t − p_goal‖ (thesis §6.2.1, "Distance Cost")."""
    return float(
        np.sum(np.linalg.norm(np.asarray(positions)[:, :2] - np.asarray(goal)[None, :2], axis=1))
    )


def derivative_cost(v: np.ndarray, omega: np.ndarray, dt_s: float) -> float:
    """Σ|Δv/dt| + Σ|Δω/dt| (Eq. 6.20–6.21)."""
    return float(np.sum(np.abs(np.diff(v) / dt_s)) + np.sum(np.abs(np.diff(omega) / dt_s)))


def run_ds_scenario(
    gains: Sequence[float],
    scenario: GridScenario = GridScenario(),
    ds: Optional[Callable[[np.ndarray], np.ndarray]] = None,
    limits: Optional[RobotLimits] = RobotLimits(),
) -> Dict[str, np.ndarray]:
    """Closed loop ideal unicycle + DS + stabilized feedback (saturated, not rate-limited)."""
    ds = ds if ds is not None else linear_ds(scenario.goal, scenario.max_speed_mps)
    rng = np.random.default_rng(scenario.seed)
    sim = UnicycleSim(
        pose=scenario.start,
        dt_s=scenario.dt_s,
        rng=rng,
        input_noise_fraction=scenario.input_noise_fraction,
        state_noise_sigma=scenario.state_noise_sigma,
    )
    n = int(round(scenario.duration_s / scenario.dt_s))
    poses, u = np.empty((n, 3)), np.empty((n, 2))
    for i in range(n):
        poses[i] = sim.pose
        meas = sim.measured_pose()
        goal = _goal_from_ds(meas, ds(meas[:2]), scenario.lookahead_s)
        v, w = stabilized_feedback_law(meas, goal, gains, True)
        v, w = _saturate(v, w, limits)
        u[i] = v, w
        sim.apply(v, w)
    return {"t_s": np.arange(n) * scenario.dt_s, "pose": poses, "v": u[:, 0], "omega": u[:, 1]}


def grid_cells(values: Sequence[float] = GRID_VALUES) -> List[Tuple[int, float, float, float]]:
    """All (index, k1, k2, k3) of the 8³ grid; index = i1·64 + i2·8 + i3 (for 8 values)."""
    m = len(values)
    return [
        (i1 * m * m + i2 * m + i3, values[i1], values[i2], values[i3])
        for i1, i2, i3 in itertools.product(range(m), repeat=3)
    ]


def grid_search(
    cells: Optional[Iterable[Union[int, Tuple[float, float, float]]]] = None,
    values: Sequence[float] = GRID_VALUES,
    scenario: GridScenario = GridScenario(),
    ds: Optional[Callable[[np.ndarray], np.ndarray]] = None,
) -> List[Dict[str, float]]:
    """The 8³ = 512 gain grid search of §6.2.1 (Fig. 6.16), optionally on a subset of cells.

    ``cells``: grid indices (see :func:`grid_cells`) or explicit (k1, k2, k3) triples; None = all.
    ``ds``: the velocity field position → ξ̇ (default: the obstacle-free linear DS; pass the
    modulated DS of the three-ellipse scenario to reproduce the thesis).  Each row holds
    index, k1, k2, k3, distance_cost, derivative_cost (Eq. 6.20–6.21) and final_distance_m.
    Cells are independent, so a sweep engine can farm subsets out to processes.
    """
    table = {c[0]: c[1:] for c in grid_cells(values)}
    if cells is None:
        todo = [(i, table[i]) for i in sorted(table)]
    else:
        todo = []
        for c in cells:
            if isinstance(c, (int, np.integer)):
                todo.append((int(c), table[int(c)]))
            else:
                todo.append((-1, (float(c[0]), float(c[1]), float(c[2]))))  # (k1, k2, k3)
    rows = []
    for index, gains in todo:
        log = run_ds_scenario(gains, scenario, ds)
        rows.append(
            {
                "index": index,
                "k1": gains[0],
                "k2": gains[1],
                "k3": gains[2],
                "distance_cost": distance_cost(log["pose"], scenario.goal),
                "derivative_cost": derivative_cost(log["v"], log["omega"], scenario.dt_s),
                "final_distance_m": float(
                    np.hypot(*(log["pose"][-1, :2] - np.asarray(scenario.goal)))
                ),
            }
        )
    return rows
