"""The robot's impact on the crowd: the same seed re-simulated without the robot, compared.

With ``metrics.counterfactual = true`` the episode's world is rebuilt from the same seed (same
spawn, same goals, same pedestrian random streams: ``sim.crowd.goal_seeking``) and its pedestrians
alone are stepped for as many control steps as the episode ran (``World.advance_crowd``: the robot
is invisible to every crowd model and blocks nobody).  Then, per pedestrian other than the target,
with-robot positions p_k and without-robot positions p'_k at the same control instants t_k:

- ``pedestrian_delay_s``: mean over the goal-seeking crowd pedestrians of the extra time to their
  first goal, T_with − T_without.  T is the arrival time (first logged instant within the goal
  tolerance) when the pedestrian arrived within the episode; otherwise the episode's last instant
  plus the remaining straight-line distance to the goal at the preferred speed (a lower bound of
  the time still needed, so a pedestrian held up until the end counts by how far behind it is).
  Signed: a pedestrian the robot made arrive earlier counts negatively.  Scripted and replayed
  people have no goal and are not in this mean (null when there are none).
- ``pedestrian_path_deviation_m``: mean over pedestrians of the mean over instants of
  ‖p_k − p'_k‖ (the instants at which the person is present in both runs): how far, on average,
  the robot displaced people from where they would have been.
- ``path_changed_share``: share of those pedestrians whose largest ‖p_k − p'_k‖ exceeds
  ``metrics.path_changed_m`` (0.1 m).
- ``reactive``: whether the crowd model reacts to the robot (social force and ORCA with
  ``crowd.robot_visible``).  Replayed ETH/UCY crowds (and scripted people) do not: their
  counterfactual is zero except where the robot's body held someone up (a kinematic pedestrian
  cannot walk through the footprint), which is what it then measures.

Neither CrowdNav nor SocNavBench reports a counterfactual; these definitions are ours.
"""

from __future__ import annotations

from typing import Any, Dict, Optional, Tuple

import numpy as np

from experiments.config import ScenarioConfig
from experiments.wiring import build_world
from sim.crowd import REACTIVE_MODELS
from sim.world import PedestrianGoals, World

__all__ = ["counterfactual_positions", "counterfactual_summary", "compare_crowds"]


def counterfactual_positions(
    scenario: ScenarioConfig, seed: int, steps: int
) -> Tuple[np.ndarray, World]:
    """(steps, P, 2) pedestrian positions of ``scenario``'s seed ``seed`` without the robot, at the
    control instants k·dt (NaN = absent), and the world that produced them."""
    world = build_world(scenario, seed)
    out = np.full((steps, world.n_peds, 2), np.nan)
    for k in range(steps):
        out[k] = world.pedestrians().positions
        world.advance_crowd()
    return out, world


def _arrival_estimate(pos: np.ndarray, goals: PedestrianGoals, dt_s: float) -> np.ndarray:
    """Per pedestrian (P,): first instant within tolerance of the goal, else last instant plus the
    remaining distance at the preferred speed (NaN without a goal)."""
    d = np.linalg.norm(pos - goals.positions[None], axis=2)  # (T, P), NaN when absent / no goal
    with np.errstate(invalid="ignore"):
        inside = d < goals.tolerance_m[None]
    arrived = inside.any(axis=0)
    first = np.argmax(inside, axis=0) * dt_s
    last = pos.shape[0] - 1
    with np.errstate(invalid="ignore", divide="ignore"):
        rest = last * dt_s + d[last] / goals.preferred_speed_mps
    return np.where(arrived, first, rest)


def compare_crowds(
    with_robot: np.ndarray,
    without: np.ndarray,
    goals: PedestrianGoals,
    dt_s: float,
    target_index: int,
    changed_m: float,
) -> Dict[str, Any]:
    """Delay, deviation and share of changed paths of (T, P, 2) runs (see the module docstring)."""
    a = np.asarray(with_robot, float)
    b = np.asarray(without, float)
    t = min(a.shape[0], b.shape[0])
    a, b = a[:t], b[:t]
    keep = np.ones(a.shape[1], bool)
    if 0 <= target_index < keep.size:
        keep[target_index] = False
    dev = np.linalg.norm(a - b, axis=2)  # (T, P), NaN where absent in either
    both = np.isfinite(dev)
    seen = keep & both.any(axis=0)
    mean_dev = np.where(
        seen, np.nansum(np.where(both, dev, 0.0), axis=0) / np.maximum(both.sum(axis=0), 1), np.nan
    )
    max_dev = np.where(seen, np.max(np.where(both, dev, 0.0), axis=0), np.nan)
    delay: Optional[float] = None
    if t:
        with_goal = (
            seen & np.isfinite(goals.positions).all(axis=1) & (goals.preferred_speed_mps > 0)
        )
        d = _arrival_estimate(a, goals, dt_s) - _arrival_estimate(b, goals, dt_s)
        d = d[with_goal & np.isfinite(d)]
        delay = float(d.mean()) if d.size else None
    n = int(seen.sum())
    return {
        "pedestrians": n,
        "pedestrian_delay_s": delay,
        "pedestrian_path_deviation_m": float(mean_dev[seen].mean()) if n else None,
        "path_changed_share": float((max_dev[seen] > changed_m).mean()) if n else None,
    }


def counterfactual_summary(
    scenario: ScenarioConfig, seed: int, with_robot: np.ndarray
) -> Dict[str, Any]:
    """metrics.json's ``counterfactual`` section for an episode whose pedestrians were at
    ``with_robot`` (T, P, 2) at its control instants."""
    steps = len(with_robot)
    without, world = counterfactual_positions(scenario, seed, steps)
    with_robot = np.asarray(with_robot, float).reshape(steps, world.n_peds, 2)
    crowd = scenario.crowd
    out = compare_crowds(
        with_robot,
        without,
        world.pedestrian_goals(),
        float(scenario.sim.physics.control_dt_s),
        world.target_index,
        scenario.metrics.path_changed_m,
    )
    out["reactive"] = bool(
        crowd is not None and crowd.model in REACTIVE_MODELS and crowd.robot_visible
    )
    return out
