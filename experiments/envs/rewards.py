"""Rewards and terminations of the Qolo learning environments, built on the episode metrics.

Every quantity below is read from the step's ``experiments.metrics.StepMeasures``, the per-step
computation metrics.json is made of (same follow point, same surface distances, same discomfort,
same contact events), evaluated on the ground truth *after* the physics has advanced one control
period (Δt = 0.05 s) under the agent's command.

Reward of one step (weights from :class:`RewardConfig`, all ≥ 0)::

    r = w_band     · tol(e; [0, band_m], band_margin_m)   following band (target scenarios)
      − w_error    · min(e, error_clip_m) / error_clip_m  following error, normalised to [0, 1]
      + w_progress · (d_prev − d)                         progress towards the goal (goal scenarios)
      + w_goal     · 1[goal reached]                      once, the step the goal is reached
      − w_collision· n_new                                new contact events (pedestrians + obstacles)
      − w_discomfort · 1[c_ped < discomfort_m]            pedestrian closer than the discomfort distance
      − w_smooth   · ((Δv / span_v)² + (Δω / span_ω)²) / 2     command smoothness, in [0, w_smooth]
      − w_lost     · 1[terminated because the target was lost or the physics failed]

with ``tol`` dm_control's ``utils.rewards.tolerance`` (1 inside the bounds; outside, 0 with the
default ``band_margin_m = 0`` — the band indicator 1[e ≤ band_m] — or a Gaussian falloff reaching
0.1 at ``band_margin_m`` beyond the band, a shaped alternative), ``e = ‖p_robot − p_follow‖`` the
following error (``metrics.follow_point``: the target's
true position offset by ``follow_offset_m`` to its ``follow_side``), ``band_m`` and
``discomfort_m`` from the scenario's ``[metrics]``, ``d`` the distance of the robot centre to the
goal, ``c_ped`` the smallest footprint-capsule-to-pedestrian surface distance over the pedestrians
other than the target (as ``discomfort_frequency`` in metrics.json: following keeps the robot
close to the target on purpose), ``n_new`` the
contacts that were not present at the previous step (``metrics.collisions`` counts the same
events), and Δv, Δω the change of the executed (clipped) command between two steps, scaled by
the span of the command box (span_v = v_max − v_min = 3 m/s, span_ω = 2 ω_max = 6 rad/s with the
Table 6.1 limits).  The drive itself rate-limits commands at 1.5 m/s² and 3.5 rad/s², as the
real robot does; the term only discourages chattering commands.

Terminations (``terminated``, discount 0):

- ``goal``: the robot centre is within the goal tolerance (goal scenarios);
- ``target_lost``: the following error stayed above ``lost_error_m`` for ``lost_patience_s``;
- ``collision``: any new contact, only when ``terminate_on_collision`` (off by default: in the
  testbed a collision is a metric, not a crash);
- ``physics``: the MuJoCo state became non-finite.

Truncation (``truncated``, discount 1): the episode reached its time limit (the scenario's
``duration_s`` unless the environment config overrides it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Tuple

import numpy as np
from dm_control.utils.rewards import tolerance

from experiments.metrics import StepMeasures

__all__ = ["RewardConfig", "RewardTracker", "StepOutcome", "WEIGHT_RANGE"]


#: Bounds of a reward weight: finite, and small enough that no term can swamp the others into
#: a float overflow over an episode (the default weights are 0.1 to 10).
WEIGHT_RANGE = "[0, 1000]"


def _weight(default: float) -> Any:
    return field(default=default, metadata={"range": WEIGHT_RANGE})


@dataclass(frozen=True)
class RewardConfig:
    """Weights and thresholds of the reward (see the module docstring for the formula).

    The ranges in the field metadata are checked when an environment is built
    (``experiments.envs.options.make_config``): weights finite in [0, 1000], distances finite.
    """

    w_band: float = _weight(1.0)
    band_margin_m: float = field(default=0.0, metadata={"range": "[0, 100]"})
    w_error: float = _weight(0.5)
    error_clip_m: float = field(default=5.0, metadata={"range": "(0, 100]"})
    w_progress: float = _weight(1.0)
    w_goal: float = _weight(10.0)
    w_collision: float = _weight(5.0)
    w_discomfort: float = _weight(0.1)
    w_smooth: float = _weight(0.1)
    w_lost: float = _weight(5.0)
    lost_error_m: float = field(default=5.0, metadata={"range": "(0, 100]"})
    lost_patience_s: float = field(default=2.0, metadata={"range": "[0, 86400]"})
    terminate_on_collision: bool = False


@dataclass(frozen=True)
class StepOutcome:
    """Reward of one step, its named terms, and whether (and why) the episode terminated."""

    reward: float
    terms: Dict[str, float]
    terminated: bool
    reason: str  # "" | "goal" | "target_lost" | "collision" | "physics"
    follow_error_m: float  # NaN when the scenario has no (active) target
    new_collisions: int
    min_clearance_m: float  # pedestrians other than the target (as metrics.json)
    goal_reached: bool


class RewardTracker:
    """Per-episode state of the reward (goal distance, previous command, lost timer)."""

    def __init__(self, config: RewardConfig, dt_s: float, goal_tolerance_m: float,
                 command_span: Tuple[float, float], band_m: float) -> None:
        self.config = config
        self.dt_s = float(dt_s)
        self.goal_tolerance_m = float(goal_tolerance_m)
        self.band_m = float(band_m)
        self.command_span = np.array([float(command_span[0]), float(command_span[1])])
        if not np.all(self.command_span > 0):
            raise ValueError("command_span: two values > 0")
        self.reset(None)

    def reset(self, goal_distance_m: Optional[float]) -> None:
        """A new episode; ``goal_distance_m``: the robot's initial distance to the goal (or None)."""
        self._prev_cmd = np.zeros(2)
        self._lost_s = 0.0
        self._goal_done = False
        self._prev_goal_d = 0.0 if goal_distance_m is None else float(goal_distance_m)

    def step(self, m: StepMeasures, command: Tuple[float, float],
             physics_failed: bool = False) -> StepOutcome:
        """The reward of one step from its measures ``m`` and the executed ``command``."""
        c = self.config
        terms: Dict[str, float] = {}
        # following
        e = m.follow_error_m
        if np.isfinite(e):
            terms["band"] = c.w_band * float(tolerance(e, bounds=(0.0, self.band_m),
                                                       margin=c.band_margin_m))
            terms["error"] = -c.w_error * min(e, c.error_clip_m) / c.error_clip_m
            self._lost_s = self._lost_s + self.dt_s if e > c.lost_error_m else 0.0
        # goal
        reached = False
        if m.goal_distance_m is not None:
            d = m.goal_distance_m
            terms["progress"] = c.w_progress * (self._prev_goal_d - d)
            self._prev_goal_d = d
            if not self._goal_done and d <= self.goal_tolerance_m:
                reached = self._goal_done = True
                terms["goal"] = c.w_goal
        # collisions (events, as metrics.collisions)
        n_new = m.new_contacts
        terms["collision"] = -c.w_collision * n_new
        # discomfort (as metrics.discomfort_frequency: pedestrians other than the target)
        terms["discomfort"] = -c.w_discomfort * float(m.discomfort)
        # smoothness of the executed command
        cmd = np.asarray(command, float)
        dv, dw = (cmd - self._prev_cmd) / self.command_span
        self._prev_cmd = cmd
        terms["smooth"] = -c.w_smooth * 0.5 * float(dv * dv + dw * dw)
        # terminations
        reason = ""
        if physics_failed:
            reason = "physics"
        elif reached:
            reason = "goal"
        elif c.lost_patience_s >= 0 and np.isfinite(e) and self._lost_s >= c.lost_patience_s - 1e-9 \
                and e > c.lost_error_m:
            reason = "target_lost"
        elif c.terminate_on_collision and n_new > 0:
            reason = "collision"
        if reason in ("target_lost", "physics"):
            terms["lost"] = -c.w_lost
        reward = float(sum(terms.values()))
        return StepOutcome(reward=reward, terms=terms, terminated=bool(reason), reason=reason,
                           follow_error_m=e, new_collisions=n_new,
                           min_clearance_m=m.clearance_pedestrians_m, goal_reached=reached)
