"""Shared state of goal-seeking crowd models (social force, ORCA): starts, goals, preferred speeds,
and what a pedestrian does on reaching its goal (``on_goal``: stop, swap, new_goal).

Randomness during the episode never reads the generator it is given directly: ``reset(rng)``
spawns independent child streams from it (``numpy.random.Generator.spawn``, which leaves the
parent's stream untouched), one per pedestrian for ``new_goal`` draws.  So the crowd's draws do not
depend on how much randomness the robot's sensors consumed, nor on the order in which pedestrians
arrive: the same seed gives the same crowd with and without the robot until the robot changes a
pedestrian's own motion (the counterfactual metrics rely on it).
"""

from __future__ import annotations

import logging
import os
from typing import Optional, Sequence, Tuple

import numpy as np

__all__ = ["GoalSeekingCrowd", "KERNEL_CHOICES", "kernel_choice", "use_compiled_kernels"]

_LOG = logging.getLogger(__name__)

#: Values of the ``QOLO_KERNELS`` environment variable: the compiled kernels or the numpy reference.
KERNEL_CHOICES = ("numba", "numpy")


def kernel_choice() -> str:
    """``QOLO_KERNELS`` (read now), lower-case: "" (unset), "numba" or "numpy"; else ValueError."""
    choice = os.environ.get("QOLO_KERNELS", "").strip().lower()
    if choice not in ("",) + KERNEL_CHOICES:
        raise ValueError(f"QOLO_KERNELS: {choice!r}; expected one of {KERNEL_CHOICES}")
    return choice


def use_compiled_kernels() -> bool:
    """Whether ``QOLO_KERNELS`` (read now) selects :mod:`sim.crowd.kernels` over numpy.

    Unset or empty: the compiled kernels when numba imports, else the numpy path.  ``numba``
    requires them; ``numpy`` is the reference path.  Imported here, on first use, so that code
    that never builds a crowd does not pay numba's import.
    """
    choice = kernel_choice()
    if choice == "numpy":
        return False
    try:
        import sim.crowd.kernels  # noqa: F401
    except (ImportError, RuntimeError) as exc:  # no numba, or no cache location it can use
        if choice == "numba":
            raise ImportError(
                f"QOLO_KERNELS=numba but the crowd kernels do not load: {exc}"
            ) from exc
        _LOG.warning("crowd kernels unavailable (%s): using the numpy path", exc)
        return False
    return True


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
        # Chosen once per model (QOLO_KERNELS at construction); False runs the numpy reference.
        self.compiled = use_compiled_kernels()
        self.reset(self._rng)

    # -- MotionModel -----------------------------------------------------------------------
    def initial_positions(self) -> np.ndarray:
        return self._start0.copy()

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._goal_rngs = rng.spawn(self.indices.shape[0])  # one new_goal stream per pedestrian
        self._pos = self._start0.copy()
        self._vel = np.zeros_like(self._pos)
        self._start = self._start0.copy()
        self._goal = self._goal0.copy()
        self._arrived = np.zeros(self._pos.shape[0], dtype=bool)
        self.goals_reached = np.zeros(self._pos.shape[0], dtype=np.int64)

    @property
    def preferred_speeds_mps(self) -> np.ndarray:
        """Desired walking speed of every pedestrian (N,)."""
        return self._v0.copy()

    @property
    def initial_goals(self) -> np.ndarray:
        """The goals at t = 0 (N, 2): the first goal every pedestrian walks to."""
        return self._goal0.copy()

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
            self._start[reached] = self._goal[reached]
            for i in np.flatnonzero(reached):  # each from its own stream: order-independent
                self._goal[i] = self._goal_rngs[i].uniform((xmin, ymin), (xmax, ymax))
