"""dm_env adapter of the Qolo environment: ``QoloEnv(dm_env.Environment)``.

Specs: ``observation_spec()`` is a dict of float32 ``BoundedArray`` s (keys and bounds in
``experiments.envs.core``); ``action_spec()`` a float32 ``BoundedArray`` (2,): (v m/s, ω rad/s)
within the robot's Table 6.1 limits, or a residual (Δv, Δω) in ``residual`` mode, or [-1, 1]²
with ``normalize_actions``.  Reward: float64 scalar (``experiments.envs.rewards``); discount 0 on
termination (goal, lost target, optional collision, physics failure), 1 otherwise, including the
LAST step of a time-limit truncation.

Seeding: ``QoloEnv(seed=s)`` makes a ``numpy.random.Generator`` from which each episode's world
seed is drawn; ``reset(seed=k)`` (an extension of the dm_env API) starts an episode with world
seed ``k`` exactly.  ``step()`` on a fresh environment, or after a LAST step, starts a new
episode and ignores the action, as the dm_env contract requires.
"""

from __future__ import annotations

from typing import Any, Dict, Optional

import dm_env
import numpy as np
from dm_env import specs

from experiments.envs.core import ArraySpec, EnvConfig, QoloCore, make_config

__all__ = ["QoloEnv"]


def _bounded(name: str, s: ArraySpec) -> specs.BoundedArray:
    return specs.BoundedArray(shape=s.shape, dtype=np.float32, minimum=s.low, maximum=s.high,
                              name=name)


class QoloEnv(dm_env.Environment):
    """Qolo following a target through a crowd (or reaching a goal), as a ``dm_env.Environment``."""

    def __init__(self, config: Optional[EnvConfig] = None, seed: Optional[int] = None,
                 **overrides: Any) -> None:
        self.config = make_config(config, **overrides)
        self.core = QoloCore(self.config)
        self._rng = np.random.default_rng(seed)
        self._obs_spec = {k: _bounded(k, s) for k, s in self.core.observation_specs().items()}
        self._act_spec = _bounded("action", self.core.action_spec())
        self._reset_next = True
        self.last_info: Dict[str, Any] = {}

    def reset(self, seed: Optional[int] = None) -> dm_env.TimeStep:
        episode_seed = int(seed) if seed is not None else int(self._rng.integers(0, 2**31 - 1))
        obs = self.core.reset(episode_seed)
        self._reset_next = False
        self.last_info = self.core.step_info(None)
        return dm_env.restart(obs)

    def step(self, action) -> dm_env.TimeStep:
        if self._reset_next:
            return self.reset()
        obs, reward, terminated, truncated, info = self.core.step(action)
        self.last_info = info
        if terminated:
            self._reset_next = True
            return dm_env.termination(reward=float(reward), observation=obs)
        if truncated:
            self._reset_next = True
            return dm_env.truncation(reward=float(reward), observation=obs)
        return dm_env.transition(reward=float(reward), observation=obs)

    def observation_spec(self) -> Dict[str, specs.BoundedArray]:
        return dict(self._obs_spec)

    def action_spec(self) -> specs.BoundedArray:
        return self._act_spec

    def reward_spec(self) -> specs.Array:
        return specs.Array(shape=(), dtype=np.float64, name="reward")

    def render(self) -> np.ndarray:
        """An RGB frame (H, W, 3) uint8 through the EGL renderer (``sim.render``)."""
        return self.core.render()

    def close(self) -> None:
        self.core.close()
