"""Shared state of goal-seeking crowd models (social force, ORCA): starts, goals, preferred speeds,
and what a pedestrian does on reaching its goal (``on_goal``: stop, swap, new_goal)."""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

import numpy as np

__all__ = ["GoalSeekingCrowd"]


class GoalSeekingCrowd:
    """Base of the MotionModels whose pedestrians walk to goals.

    Subclasses implement ``step(ctx)``; ``config`` must have ``preferred_speed_mps``,
    ``goal_tolerance_m`` and ``on_goal``.
    """

    def __init__(
        self,
        indices: Sequence[int],
        starts: np.ndarray,
        goals: np.ndarray,
        config,
        radii: Optional[np.ndarray] = None,
        *,
        preferred_speeds_mps: Optional[np.ndarray] = None,
        goal_region: Optional[Tuple[float, float, float, float]] = None,
        rng: Optional[np.random.Generator] = None,
    ) -> None:
        self.indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        n = self.indices.shape[0]
        self.config = config
        self._start0 = np.asarray(starts, dtype=float).reshape(n, 2).copy()
        self._goal0 = np.asarray(goals, dtype=float).reshape(n, 2).copy()
        self.radii = np.full(n, 0.3) if radii is None else np.asarray(radii, float).reshape(n)
        self._v0 = (
            np.full(n, config.preferred_speed_mps)
            if preferred_speeds_mps is None
            else np.asarray(preferred_speeds_mps, float).reshape(n)
        )
        if goal_region is None:
            pts = np.vstack([self._start0, self._goal0]) if n else np.zeros((1, 2))
            goal_region = (*pts.min(axis=0), *pts.max(axis=0))
        self.goal_region = tuple(float(v) for v in goal_region)
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.reset(self._rng)

    # -- MotionModel -----------------------------------------------------------------------
    def initial_positions(self) -> np.ndarray:
        return self._start0.copy()

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._pos = self._start0.copy()
        self._vel = np.zeros_like(self._pos)
        self._start = self._start0.copy()
        self._goal = self._goal0.copy()
        self._arrived = np.zeros(self._pos.shape[0], dtype=bool)
        self.goals_reached = np.zeros(self._pos.shape[0], dtype=np.int64)

    @property
    def goals(self) -> np.ndarray:
        """Current goals (N, 2) (change with ``new_goal`` / ``swap``)."""
        return self._goal.copy()

    @property
    def arrived(self) -> np.ndarray:
        """True for pedestrians that stopped at their goal (``on_goal = "stop"``)."""
        return self._arrived.copy()

    def _handle_goals(self) -> None:
        reached = np.linalg.norm(self._goal - self._pos, axis=1) < self.config.goal_tolerance_m
        reached &= ~self._arrived
        if not np.any(reached):
            return
        self.goals_reached += reached
        mode = self.config.on_goal
        if mode == "stop":
            self._arrived |= reached
        elif mode == "swap":
            g = self._goal[reached].copy()
            self._goal[reached] = self._start[reached]
            self._start[reached] = g
        else:  # new_goal
            xmin, ymin, xmax, ymax = self.goal_region
            m = int(reached.sum())
            self._start[reached] = self._goal[reached]
            self._goal[reached] = np.column_stack(
                [self._rng.uniform(xmin, xmax, m), self._rng.uniform(ymin, ymax, m)]
            )
