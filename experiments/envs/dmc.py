"""Qolo as a dm_control domain: ``load(scenario=..., seed=...)`` returns a ``control.Environment``.

The environment is dm_control's own ``control.Environment`` over two Qolo pieces:

- :class:`QoloPhysics`, a ``dm_control.mujoco.Physics`` that wraps the *same* ``MjModel`` /
  ``MjData`` the simulator's ``sim.world.World`` compiled from its MjSpec (no second model, no
  copy), so ``physics.named.data.qpos["root"]``, ``xpos["base_link"]``, ``qvel["left_wheel"]``,
  ``site_xpos["front_lidar"]``, ``xpos["pedestrian_000"]`` … use the element names of
  ``assets/qolo.xml`` and of the world build.  Its ``step`` advances the ``World`` (drive servos,
  physics sub-steps, crowd models, interpolated pedestrian bodies) instead of calling ``mj_step``
  itself, so one control step is simulated exactly once.  Named accessors give what a task author
  reads: :meth:`~QoloPhysics.robot_pose`, :meth:`~QoloPhysics.robot_twist`,
  :meth:`~QoloPhysics.wheel_speeds`, :meth:`~QoloPhysics.lidar_ranges`,
  :meth:`~QoloPhysics.pedestrian_positions`, :meth:`~QoloPhysics.target_position`,
  :meth:`~QoloPhysics.goal_position`.
- :class:`QoloTask`, a ``control.Task`` whose hooks run the phases of the one episode loop,
  ``experiments.envs.core.QoloCore`` (the gymnasium environment runs the same object):
  ``initialize_episode`` builds the seeded world, ``before_step`` turns the action into the drive
  command, ``Physics.step`` advances the world, ``after_step`` computes the reward and
  terminations (``experiments.envs.rewards``, on the episode metrics' definitions) and senses the
  next observation (scans, detections and, when needed, one pipeline step).

What ``control.Environment.step`` does with it, per control step (Δt = 0.05 s, 20 Hz)::

    task.before_step(action, physics)   # QoloCore.apply_action: clip/normalise, set the command
    physics.step(n_sub_steps)           # QoloCore.advance: World.advance, one control period
    task.after_step(physics)            # QoloCore.finish_step: reward, termination, observation
    task.get_reward / get_observation / get_termination   # the values after_step computed

``n_sub_steps`` is the number of MuJoCo steps in a control period (25 at 2 ms), so
``env.control_timestep()`` is 0.05 s.  Terminations are the task's: discount 0 on goal, lost
target, optional collision or physics failure; the scenario's time limit ends the episode with
discount 1 (the task reports it, so one step count decides it for both APIs).

Seeding: ``load(seed=s)`` seeds the task's ``random`` (dm_control's convention), from which each
episode's world seed is drawn; ``env.reset(seed=k)`` (an extension) starts an episode with world
seed ``k``, exactly the crowd of ``qolo run SCENARIO --seed k``.
"""

from __future__ import annotations

from typing import Any, Dict, Optional

import dm_env
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control
from dm_env import specs

from experiments.envs.core import ArraySpec, EnvConfig, QoloCore, make_config
from sim import constants as C
from sim.world import World

__all__ = ["load", "QoloPhysics", "QoloTask", "QoloEnvironment"]


def _bounded(name: str, s: ArraySpec) -> specs.BoundedArray:
    return specs.BoundedArray(shape=s.shape, dtype=np.float32, minimum=s.low, maximum=s.high,
                              name=name)


class QoloPhysics(dm_mujoco.Physics):
    """``dm_control.mujoco.Physics`` over a ``World``'s own model and data, stepped by the World.

    Build it with :meth:`from_world`; :meth:`attach` moves it onto the next episode's world (each
    episode compiles its own world, as ``qolo run`` does).
    """

    _core: QoloCore

    @classmethod
    def from_world(cls, core: QoloCore) -> QoloPhysics:
        """A physics over ``core.world`` (the core must have been reset)."""
        physics = cls(wrapper.MjData(core.world.data))
        physics._core = core
        return physics

    def attach(self, world: World) -> None:
        """Wrap ``world``'s ``MjModel`` / ``MjData`` (no copy) and rebuild the named indexers."""
        if self.data.ptr is not world.data:
            self._reload_from_data(wrapper.MjData(world.data))

    def free_rendering(self) -> None:
        """Free dm_control's rendering contexts (they are made on the first ``render``)."""
        with self._contexts_lock:
            if self._contexts:
                self._free_rendering_contexts()

    def contexts_in_use(self) -> bool:
        """Whether dm_control's rendering contexts exist (after ``render``, until freed)."""
        return bool(self._contexts)

    @property
    def world(self) -> World:
        return self._core.world

    @property
    def steps_per_control(self) -> int:
        """MuJoCo steps in one control period (``n_sub_steps`` of the environment)."""
        return control.compute_n_steps(self._core.dt_s, self.timestep())

    def step(self, nstep: int = 1) -> None:
        """Advance the world by ``nstep`` MuJoCo steps through ``World.advance`` (crowd, drive
        servos and mocap interpolation included); ``nstep`` must be a whole number of crowd
        periods, as the crowd models step at their own rate."""
        n = int(nstep)
        if n == self.steps_per_control:
            self._core.advance()
            return
        ph = self._core.scenario.sim.physics
        per_crowd = ph.physics_steps_per_drive_step * ph.drive_steps_per_crowd_step
        if n < 1 or n % per_crowd:
            raise ValueError(f"QoloPhysics.step: nstep must be a positive multiple of {per_crowd} "
                             f"(one crowd period), got {nstep}")
        self._core.advance(n * self.timestep())

    def reset(self, keyframe_id=None) -> None:
        """Reset the world to its initial state (robot at its start, crowd re-spawned from the
        world's generator): ``World.reset``, so the drive and crowd state stay consistent with
        the MuJoCo state.  The model has no keyframes."""
        if keyframe_id is not None:
            raise ValueError("QoloPhysics.reset: the Qolo world has no keyframes")
        self.world.reset()

    # ------------------------------------------------------------------ named accessors
    def robot_pose(self) -> np.ndarray:
        """Ground-truth (x, y, θ) of ``base_link`` (the free joint ``root``)."""
        return np.asarray(self.world.drive.state(self.data.ptr).pose, float)

    def robot_twist(self) -> np.ndarray:
        """Ground-truth body-frame (v m/s, ω rad/s) of ``base_link``."""
        return np.asarray(self.world.drive.state(self.data.ptr).twist, float)

    def wheel_speeds(self) -> np.ndarray:
        """(ω_L, ω_R) in rad/s of the joints ``left_wheel`` and ``right_wheel``."""
        return self.named.data.qvel[[C.LEFT_WHEEL_JOINT, C.RIGHT_WHEEL_JOINT]].copy()

    def lidar_ranges(self) -> Dict[str, np.ndarray]:
        """The ranges (m) of the scans sensed at the last observation, one array per sensor
        (``front``, ``rear``); ``inf`` = no return within the maximum range."""
        return {s.sensor: np.asarray(s.ranges_m, float).copy() for s in self._core.last_scans}

    def pedestrian_positions(self) -> np.ndarray:
        """(P, 2) world positions of every pedestrian (the target included); NaN when absent."""
        return self.world.pedestrians().positions

    def target_position(self) -> np.ndarray:
        """World (x, y) of the target pedestrian; NaN without a target or while it is absent."""
        i = self.world.target_index
        return self.pedestrian_positions()[i] if i >= 0 else np.full(2, np.nan)

    def goal_position(self) -> np.ndarray:
        """World (x, y) of the scenario's goal; NaN without a goal."""
        g = self._core.goal
        return np.full(2, np.nan) if g is None else np.asarray(g, float).copy()


class QoloTask(control.Task):
    """The observation dict, reward and termination of ``QoloCore`` as a ``control.Task``."""

    def __init__(self, core: QoloCore, random=None) -> None:
        # ``random`` as in dm_control.suite.base.Task (a RandomState or its seed); that module is
        # not imported because importing the suite package loads every suite domain.
        self._random = (random if isinstance(random, np.random.RandomState)
                        else np.random.RandomState(random))
        self.core = core
        self._obs_spec = {k: _bounded(k, s) for k, s in core.observation_specs().items()}
        self._act_spec = _bounded("action", core.action_spec())
        self._next_seed: Optional[int] = None
        self._obs: Dict[str, np.ndarray] = {}
        self._reward = 0.0
        self._terminated = self._truncated = False
        self.last_info: Dict[str, Any] = {}

    @property
    def random(self) -> np.random.RandomState:
        """The task's random state (dm_control convention): episode seeds are drawn from it."""
        return self._random

    def seed_next_episode(self, seed: Optional[int]) -> None:
        """World seed of the next ``initialize_episode`` (None: drawn from ``self.random``)."""
        self._next_seed = None if seed is None else int(seed)

    def initialize_episode(self, physics: QoloPhysics) -> None:
        seed = self._next_seed
        self._next_seed = None
        if seed is None:
            seed = int(self.random.randint(0, 2**31 - 1))
        self._obs = self.core.reset(seed)
        physics.attach(self.core.world)
        self._reward = 0.0
        self._terminated = self._truncated = False
        self.last_info = self.core.step_info(None)

    def before_step(self, action, physics: QoloPhysics) -> None:
        self.core.apply_action(action)

    def after_step(self, physics: QoloPhysics) -> None:
        obs, reward, terminated, truncated, info = self.core.finish_step()
        self._obs, self._reward = obs, float(reward)
        self._terminated, self._truncated = bool(terminated), bool(truncated)
        self.last_info = info

    def get_observation(self, physics: QoloPhysics) -> Dict[str, np.ndarray]:
        return dict(self._obs)

    def get_reward(self, physics: QoloPhysics) -> float:
        return self._reward

    def get_termination(self, physics: QoloPhysics) -> Optional[float]:
        if self._terminated:
            return 0.0
        if self._truncated:  # the scenario's time limit: the value of the next state still counts
            return 1.0
        return None

    def observation_spec(self, physics: QoloPhysics) -> Dict[str, specs.BoundedArray]:
        return dict(self._obs_spec)

    def action_spec(self, physics: QoloPhysics) -> specs.BoundedArray:
        return self._act_spec


class QoloEnvironment(control.Environment):
    """dm_control's ``control.Environment`` over :class:`QoloPhysics` and :class:`QoloTask`.

    ``config`` / ``**overrides``: the fields of ``experiments.envs.core.EnvConfig``;
    ``seed``: seed of the task's ``random`` (episode seeds are drawn from it).
    """

    def __init__(self, config: Optional[EnvConfig] = None, seed: Optional[int] = None,
                 **overrides: Any) -> None:
        self.core = QoloCore(make_config(config, **overrides))
        self.config = self.core.config
        task = QoloTask(self.core, random=seed)
        # A world to wrap before the first episode: the scenario's own seed (the first reset
        # replaces it with the episode's world).
        self.core.reset(self.core.scenario.seed)
        physics = QoloPhysics.from_world(self.core)
        super().__init__(physics, task, control_timestep=self.core.dt_s)

    def reset(self, seed: Optional[int] = None) -> dm_env.TimeStep:
        """Start an episode; ``seed`` fixes its world seed (default: drawn from the task)."""
        self.task.seed_next_episode(seed)
        return super().reset()

    @property
    def last_info(self) -> Dict[str, Any]:
        """``QoloCore.step_info`` of the last step (command, following error, clearance, …)."""
        return self.task.last_info

    def reward_spec(self) -> specs.Array:
        return specs.Array(shape=(), dtype=np.float64, name="reward")

    def render(self) -> np.ndarray:
        """An RGB frame (H, W, 3) uint8 with the pipeline's overlays (``sim.render``, EGL)."""
        return self.core.render()

    def close(self) -> None:
        """Free the renderers: dm_control's (``physics.render``) and ``sim.render``'s."""
        self.physics.free_rendering()
        self.core.close()


def load(scenario: Any = "demo_crowd_follow", seed: Optional[int] = None,
         **options: Any) -> QoloEnvironment:
    """The Qolo environment of ``scenario`` (a shipped name, a .toml path or a ``ScenarioConfig``).

    ``options`` are ``EnvConfig`` fields (``action_mode``, ``action_space``, ``observations``,
    ``crowd_count``, ``max_episode_s``, ``rewards={...}``, …), validated as the gymnasium
    environment's are (``experiments.envs.options``): unknown names raise ``TypeError``, a bad
    value a one-line ``ValueError`` naming the option.
    """
    return QoloEnvironment(seed=seed, scenario=scenario, **options)
