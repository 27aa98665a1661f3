"""Gymnasium adapter of the Qolo environment (``gymnasium.make("Qolo/Follow-v0", ...)``).

Spaces: ``observation_space`` is a ``Dict`` of float32 ``Box`` es (keys and bounds in
``experiments.envs.core``); ``action_space`` a float32 ``Box`` [-1, 1]², mapped linearly onto
(v m/s, ω rad/s) within the robot's Table 6.1 limits, or onto a residual (Δv, Δω) within
± ``residual_scale`` in ``residual`` mode (``action_space="raw"``: the Box is those physical
bounds).  The reward and terminations are documented in ``experiments.envs.rewards``.

``spec.max_episode_steps`` is the number of steps after which the environment truncates the
episode itself (the scenario's duration, or ``max_episode_s``, over the 0.05 s control period),
whether the environment was made by ``gymnasium.make`` or constructed directly; no
``TimeLimit`` wrapper is needed.  ``info`` has the same keys and types every step and never holds
NaN (``follow_error_m`` is ``experiments.envs.core.NO_FOLLOW_ERROR`` when undefined), so
``gymnasium.utils.env_checker.check_env`` passes without a warning.

Seeding follows gymnasium: ``reset(seed=s)`` seeds ``np_random`` and builds the world with seed
``s``; ``reset()`` without a seed draws the next episode seed from ``np_random`` (``options`` is
accepted and ignored).  ``step()`` after a terminal step raises until ``reset()``; the vector
envs' autoreset handles this.  ``render()``
with ``render_mode="rgb_array"`` returns an RGB frame (``render_height`` × ``render_width``,
360 × 640 by default) from the EGL renderer (set ``MUJOCO_GL=egl`` before mujoco is imported).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Dict, Optional, Tuple

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from experiments.envs import ENV_ID
from experiments.envs.core import ArraySpec, EnvConfig, QoloCore, make_config
from experiments.envs.options import OPTIONS_SOURCE

__all__ = ["QoloGymEnv", "make_config"]


def _box(s: ArraySpec) -> spaces.Box:
    return spaces.Box(low=s.low, high=s.high, shape=s.shape, dtype=np.float32)


class QoloGymEnv(gymnasium.Env):
    """Qolo following a target through a crowd (or reaching a goal), as a ``gymnasium.Env``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}
    _spec: Optional[EnvSpec] = None

    def __init__(self, config: Optional[EnvConfig] = None, render_mode: Optional[str] = None,
                 **overrides: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"{OPTIONS_SOURCE}: render_mode: expected None or one of "
                             f"{', '.join(self.metadata['render_modes'])}, got {render_mode!r}")
        self.core = QoloCore(make_config(config, **overrides))
        self.config = self.core.config
        self.render_mode = render_mode
        # Until gymnasium.make replaces it: a spec that re-makes this environment.
        kwargs: Dict[str, Any] = {"config": self.config}
        if render_mode is not None:
            kwargs["render_mode"] = render_mode
        self._spec = EnvSpec(
            id=ENV_ID, entry_point=f"{__name__}:{type(self).__name__}", kwargs=kwargs)
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.core.dt_s))}
        self.observation_space = spaces.Dict(
            {k: _box(s) for k, s in self.core.observation_specs().items()})
        self.action_space = _box(self.core.action_spec())
        self._needs_reset = True

    @property
    def spec(self) -> Optional[EnvSpec]:  # type: ignore[override]
        """The environment's spec, with ``max_episode_steps`` = the steps of one episode."""
        if self._spec is None:
            return None
        return dataclasses.replace(self._spec, max_episode_steps=self.core.max_steps)

    @spec.setter
    def spec(self, value: Optional[EnvSpec]) -> None:
        self._spec = value

    def reset(self, *, seed: Optional[int] = None,
              options: Optional[Dict[str, Any]] = None) -> Tuple[Dict[str, np.ndarray], Dict[str, Any]]:
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        obs = self.core.reset(episode_seed)
        self._needs_reset = False
        return obs, self.core.step_info(None)

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ends)")
        obs, reward, terminated, truncated, info = self.core.step(action)
        if terminated or truncated:
            self._needs_reset = True
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        return self.core.render()

    def close(self) -> None:
        self.core.close()
        super().close()

