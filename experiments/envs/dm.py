"""The dm_env name of the Qolo environment: ``QoloEnv`` is the dm_control environment.

``QoloEnv(config=None, seed=None, **overrides)`` is ``experiments.envs.dmc.QoloEnvironment``, a
``dm_control.rl.control.Environment`` (and so a ``dm_env.Environment``); there is one dm_env
implementation.  Specs: ``observation_spec()`` is a dict of float32 ``BoundedArray`` s (keys and
bounds in ``experiments.envs.core``); ``action_spec()`` a float32 ``BoundedArray`` (2,) in
[-1, 1]², mapped onto (v m/s, ω rad/s) within the robot's Table 6.1 limits, or onto a residual
(Δv, Δω) in ``residual`` mode; with ``action_space="raw"`` the bounds are those physical ones.
Reward: float64 scalar (``experiments.envs.rewards``); discount 0 on termination (goal, lost
target, optional collision, physics failure), 1 otherwise, including the LAST step of a
time-limit truncation.

Seeding: ``seed`` seeds the task's random state, from which each episode's world seed is drawn;
``reset(seed=k)`` (an extension of the dm_env API) starts an episode with world seed ``k``
exactly.  ``step()`` on a fresh environment, or after a LAST step, starts a new episode and
ignores the action, as the dm_env contract requires.
"""

from __future__ import annotations

from experiments.envs.dmc import QoloEnvironment as QoloEnv

__all__ = ["QoloEnv"]
