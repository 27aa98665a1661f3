"""Learning-environment interfaces over the testbed's scenarios.

- ``experiments.envs.dmc.load``: a ``dm_control.rl.control.Environment`` (Qolo as a dm_control
  domain, with a named ``Physics`` over the simulator's model); ``experiments.envs.dm.QoloEnv``
  is the same class under its dm_env name;
- ``experiments.envs.gym.QoloGymEnv``: a ``gymnasium.Env``, registered as ``Qolo/Follow-v0``;
- ``experiments.envs.core``: the shared episode logic;
- ``experiments.envs.options``: ``EnvConfig``, the options, and their validation;
- ``experiments.envs.rewards``: the documented reward and terminations.

Importing this package registers ``Qolo/Follow-v0`` with gymnasium when gymnasium is installed
(gymnasium's convention; ``register_envs()`` does it explicitly and is idempotent).  gymnasium is
an optional dependency (extra ``envs``); this package imports neither adapter at import time.

    import gymnasium, experiments.envs
    env = gymnasium.make("Qolo/Follow-v0", scenario="demo_crowd_follow", crowd_count=5)
"""

from __future__ import annotations

from experiments.envs.core import QoloCore
from experiments.envs.options import (
    ACTION_MODES,
    ACTION_SPACES,
    OBSERVATION_KEYS,
    EnvConfig,
    make_config,
)
from experiments.envs.rewards import RewardConfig

__all__ = ["EnvConfig", "RewardConfig", "QoloCore", "register_envs", "make_config", "ENV_ID",
           "OBSERVATION_KEYS", "ACTION_MODES", "ACTION_SPACES"]

ENV_ID = "Qolo/Follow-v0"


def register_envs() -> bool:
    """Register ``Qolo/Follow-v0`` with gymnasium (idempotent); False if gymnasium is missing."""
    try:
        import gymnasium
    except ImportError:
        return False
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="experiments.envs.gym:QoloGymEnv",
                           disable_env_checker=False)
    return True


register_envs()
