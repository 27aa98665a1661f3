"""Episode logic shared by the dm_control and gymnasium environments (one implementation, two APIs).

``QoloCore`` drives an ``experiments.episode.Episode`` (the runner's episode loop: the same
``World``, people detector, pipeline stack, fault hooks and per-step measures), with the agent's
action in place of the policy's command; per control step (20 Hz):

1. the agent's action becomes a command.  With ``action_space="normalized"`` (the default) the
   action lies in [-1, 1]² and is mapped linearly onto the physical bounds (−1 → the lower bound,
   +1 → the upper); with ``"raw"`` it is given in those bounds.  The physical bounds are the
   robot's Table 6.1 limits (v ∈ [v_min, v_max] = ±1.5 m/s, |ω| ≤ 3 rad/s by default) in
   ``direct`` mode, where the action *is* (v, ω), and ± ``residual_scale`` in ``residual`` mode,
   where the action is added to the pipeline's command computed on the current observation.  The
   command is clipped to the robot's limits; non-finite entries are 0;
2. the world advances one control period (physics ≈500 Hz, crowd 100 Hz);
3. the next observation is sensed (``Episode.observe``: scans, the noisy pose estimate, people
   detections, faults), and the reward and terminations are computed from the step's measures
   on the ground truth (``Episode.measure``, ``experiments.envs.rewards``);
4. when an observation or the action mode needs it, the pipeline stack steps on that observation
   (``Episode.decide``).

Observations (a dict; the keys are chosen with ``EnvConfig.observations``; everything float32,
positions and velocities in the *robot frame* of the pose estimate, x forward, y left):

- ``lidar`` (B,): front then rear ranges in metres, ``inf``/NaN → max range; ``lidar_bins``
  min-pools each sensor's beams into that many bins (None: every beam).
- ``twist`` (2,): the estimated (v, ω) of the robot (bounds: twice the command limits, to
  leave room for estimate noise; every entry is clipped into its bounds, NaN → 0).
- ``target`` (5,): (x, y, vx, vy, visible) of the target, from the pipeline's perception
  (``target_source = "perception"``) or the ground truth; zeros with visible = 0 when unknown.
- ``obstacles`` (K, 5) and ``obstacles_mask`` (K,): the K nearest obstacles (x, y, vx, vy, radius),
  tracked by the perception (``obstacle_source = "perception"``) or ground-truth pedestrians and
  static obstacles, padded with zeros, mask 1 for real rows.
- ``ds_velocity`` (2,): the DS planner's desired velocity ξ̇.
- ``pipeline_command`` (2,): the pipeline's command (v, ω) for this observation.
- ``goal`` (3,): (x, y, present) of the scenario goal.

Seeding: ``reset(seed)`` rebuilds the world with ``numpy.random.default_rng(seed)`` and the
detector with ``default_rng([seed, 1])``, exactly as the runner does, so an episode of the env
with seed s sees the same crowd as ``qolo run SCENARIO --seed s``.  The pipeline stack is built
once (its solver build takes ≈0.5 s) with ``pipeline_seed`` and ``reset()`` every episode.  With
``deterministic_pipeline`` (default) the controller's wall-clock deadline is disabled so that
results do not depend on machine load; the runner keeps the 50 ms deadline.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple

import numpy as np

from experiments.config import ScenarioConfig, load_scenario, resolve_scenario, with_overrides
from experiments.envs.options import (
    ACTION_MODES,
    ACTION_SPACES,
    OBSERVATION_KEYS,
    OPTIONS_SOURCE,
    EnvConfig,
    make_config,
)
from experiments.envs.rewards import RewardTracker, StepOutcome
from experiments.episode import Episode, Observation
from experiments.wiring import GroundTruthView, build_policy
from pipeline.types import Obstacles, RobotState
from sim.world import World

__all__ = ["EnvConfig", "QoloCore", "ArraySpec", "make_config", "load_env_scenario",
           "OBSERVATION_KEYS", "ACTION_MODES", "ACTION_SPACES", "NO_FOLLOW_ERROR"]

#: ``info["follow_error_m"]`` of a step without a following error (no target in the scenario, or
#: the target absent): a negative distance instead of NaN, so that infos compare equal across
#: identical episodes (gymnasium's checker) and the key is present, with one type, every step.
NO_FOLLOW_ERROR = -1.0

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class ArraySpec:
    """Shape, dtype and bounds of one observation/action entry (converted by each adapter)."""

    shape: Tuple[int, ...]
    low: np.ndarray
    high: np.ndarray
    dtype: Any = np.float32


def _spec(shape, low, high) -> ArraySpec:
    lo = np.broadcast_to(np.asarray(low, np.float32), shape).copy()
    hi = np.broadcast_to(np.asarray(high, np.float32), shape).copy()
    return ArraySpec(tuple(shape), lo, hi)


def load_env_scenario(config: EnvConfig) -> ScenarioConfig:
    """The scenario of ``config`` with the environment's overrides applied."""
    sc = config.scenario
    if not isinstance(sc, ScenarioConfig):
        sc = load_scenario(resolve_scenario(str(sc)))
    over: Dict[str, Any] = {}
    if config.crowd_count is not None:
        if sc.crowd is None:
            raise ValueError(f"{OPTIONS_SOURCE}: crowd_count: scenario {sc.name!r} has no [crowd] "
                             "table to resize")
        over["crowd.count"] = int(config.crowd_count)
    if config.max_episode_s is not None:
        over["duration_s"] = float(config.max_episode_s)
    if config.deterministic_pipeline:
        over["pipeline.deadline_ms"] = 1e9  # no wall-clock fallback: results independent of load
    over["render.width"], over["render.height"] = config.render_width, config.render_height
    if config.render_camera is not None:
        over["render.camera"] = config.render_camera
    sc = with_overrides(sc, over, f"{sc.source} (environment overrides)")
    if config.crowd_count is not None:  # a count replaces the file's density
        sc = dataclasses.replace(sc, crowd=dataclasses.replace(sc.crowd, density_ppsm=None))
    return sc


def _to_robot(pose: np.ndarray, xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = np.asarray(xy, float).reshape(-1, 2) - pose[:2]
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)


def _rot_to_robot(pose: np.ndarray, v: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    v = np.asarray(v, float).reshape(-1, 2)
    return np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], axis=1)


class QoloCore:
    """One environment instance: builds the stack once, a new seeded world every ``reset``."""

    def __init__(self, config: Optional[EnvConfig] = None) -> None:
        self.config = config = make_config(config)  # validated however it was built
        self.scenario = load_env_scenario(config)
        sc = self.scenario
        self.dt_s = float(sc.sim.physics.control_dt_s)
        self.max_steps = max(1, int(round(sc.duration_s / self.dt_s)))
        r = sc.robot
        self.v_limits = (float(r.v_min_mps), float(r.v_max_mps))
        self.omega_max = float(r.omega_max_radps)
        obs = config.observations
        self.needs_stack = (
            config.run_pipeline or config.action_mode == "residual"
            or "ds_velocity" in obs or "pipeline_command" in obs
            or ("target" in obs and config.target_source == "perception")
            or ("obstacles" in obs and config.obstacle_source == "perception")
        )
        self._policy = None  # the StackPolicy, built lazily (solver build ≈0.5 s)
        self.goal = np.asarray(sc.goal.position, float) if sc.goal else None
        self._lidar_n = self._lidar_sizes()
        self._obs_specs = self._build_observation_specs()
        self.world: Optional[World] = None
        self.episode: Optional[Episode] = None
        self._renderer = None
        self._renderer_model = None
        self._tracker = RewardTracker(
            config.rewards, self.dt_s, sc.goal.tolerance_m if sc.goal else 0.3,
            (float(r.v_max_mps - r.v_min_mps), float(2.0 * r.omega_max_radps)), sc.metrics.band_m,
        )
        self._steps = 0
        self._pipeline_cmd = np.zeros(2)
        self.episode_seed: Optional[int] = None

    # ------------------------------------------------------------------ specs
    def _lidar_sizes(self) -> Tuple[int, ...]:
        lc = self.scenario.sim.lidar
        n = lc.beams if self.config.lidar_bins is None else min(self.config.lidar_bins, lc.beams)
        return tuple(n for _ in lc.enabled)

    def observation_specs(self) -> Dict[str, ArraySpec]:
        """Shape and bounds of every observation entry (``obstacles`` adds ``obstacles_mask``)."""
        return dict(self._obs_specs)

    def _build_observation_specs(self) -> Dict[str, ArraySpec]:
        c = self.config
        P, V = c.position_bound_m, c.velocity_bound_mps
        K = c.max_obstacles
        lim_v = max(abs(self.v_limits[0]), abs(self.v_limits[1]))
        specs: Dict[str, ArraySpec] = {}
        for key in c.observations:
            if key == "lidar":
                specs[key] = _spec((sum(self._lidar_n),), 0.0, self.scenario.sim.lidar.max_range_m)
            elif key == "twist":
                specs[key] = _spec((2,), [-2 * lim_v, -2 * self.omega_max], [2 * lim_v, 2 * self.omega_max])
            elif key == "target":
                specs[key] = _spec((5,), [-P, -P, -V, -V, 0.0], [P, P, V, V, 1.0])
            elif key == "obstacles":
                specs[key] = _spec((K, 5), [-P, -P, -V, -V, 0.0], [P, P, V, V, P])
                specs["obstacles_mask"] = _spec((K,), 0.0, 1.0)
            elif key == "ds_velocity":
                specs[key] = _spec((2,), -V, V)
            elif key == "pipeline_command":
                specs[key] = _spec((2,), [self.v_limits[0], -self.omega_max],
                                   [self.v_limits[1], self.omega_max])
            elif key == "goal":
                specs[key] = _spec((3,), [-P, -P, 0.0], [P, P, 1.0])
        return specs

    def action_spec(self) -> ArraySpec:
        """Bounds of the action: [-1, 1]² (``action_space="normalized"``) or the physical ones."""
        if self.config.action_space == "normalized":
            return _spec((2,), -1.0, 1.0)
        return self.physical_action_spec()

    def physical_action_spec(self) -> ArraySpec:
        """(v, ω) within the robot's limits (``direct``) or ± ``residual_scale`` (``residual``)."""
        if self.config.action_mode == "residual":
            dv, dw = self.config.residual_scale
            return _spec((2,), [-dv, -dw], [dv, dw])
        return _spec((2,), [self.v_limits[0], -self.omega_max], [self.v_limits[1], self.omega_max])

    # ------------------------------------------------------------------ episode
    @property
    def policy(self):
        if self._policy is None:
            seed = self.scenario.seed if self.config.pipeline_seed is None else self.config.pipeline_seed
            self._policy = build_policy(self.scenario, int(seed))
        return self._policy

    def reset(self, seed: int) -> Dict[str, np.ndarray]:
        """Start an episode with a world seeded by ``seed``; returns the first observation."""
        seed = int(seed)
        self.episode_seed = seed
        ep = self.episode = Episode(self.scenario, seed, self.policy if self.needs_stack else False)
        ep.reset(reset_policy=True)
        self.world = ep.world
        pose = self.world.robot_truth().pose
        self._tracker.reset(None if self.goal is None else float(np.linalg.norm(pose[:2] - self.goal)))
        self._steps = 0
        self._last_cmd = np.zeros(2)
        self._pipeline_cmd = np.zeros(2)
        self._outcome: Optional[StepOutcome] = None
        self._collisions = 0
        self._failed = False
        return self._sense(ep.observe())

    def command_from_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"action: expected shape (2,), got {np.shape(action)}")
        a = np.where(np.isfinite(a), a, 0.0)
        phys = self.physical_action_spec()
        if self.config.action_space == "normalized":
            a = phys.low + (np.clip(a, -1.0, 1.0) + 1.0) * 0.5 * (phys.high - phys.low)
        if self.config.action_mode == "residual":
            a = self._pipeline_cmd + np.clip(a, phys.low, phys.high)
        return np.array([np.clip(a[0], *self.v_limits), np.clip(a[1], -self.omega_max, self.omega_max)])

    def step(self, action) -> Tuple[Dict[str, np.ndarray], float, bool, bool, Dict[str, Any]]:
        """Apply ``action`` for one control period: (obs, reward, terminated, truncated, info).

        The three phases are public so that the dm_control environment (``experiments.envs.dmc``)
        runs them from its ``Task`` and ``Physics`` hooks: one episode loop for both APIs.
        """
        self.apply_action(action)
        self.advance()
        return self.finish_step()

    def apply_action(self, action) -> np.ndarray:
        """Phase 1: the action becomes the command held by the drive for the next period."""
        if self.world is None:
            raise RuntimeError("step() before reset()")
        cmd = self.command_from_action(action)
        self.episode.apply(cmd[0], cmd[1])
        self._last_cmd = cmd
        self._failed = False
        return cmd

    def advance(self, duration_s: Optional[float] = None) -> None:
        """Phase 2: the world advances one control period (or ``duration_s``) under the command."""
        if self.world is None:
            raise RuntimeError("step() before reset()")
        try:
            self.episode.advance(duration_s)
        except FloatingPointError as exc:
            log.warning("episode seed %s: %s; terminating", self.episode_seed, exc)
            self._failed = True

    def finish_step(self) -> Tuple[Dict[str, np.ndarray], float, bool, bool, Dict[str, Any]]:
        """Phase 3: the next observation, reward and terminations on the ground truth (the step's
        ``StepMeasures``), then the pipeline on the observation."""
        ep = self.episode
        failed = self._failed
        cmd = self._last_cmd
        self._steps += 1
        obs = None if failed else ep.observe()
        truth = obs.truth if obs is not None else self.world.robot_truth()
        peds = obs.peds if obs is not None else self.world.pedestrians()
        _, m = ep.measure(truth, peds)
        out = self._tracker.step(m, (cmd[0], cmd[1]), physics_failed=failed)
        self._outcome = out
        self._collisions += out.new_collisions
        truncated = (not out.terminated) and self._steps >= self.max_steps
        obs = self._sense(obs) if obs is not None else self._zero_obs()
        info = self.step_info(out)
        return obs, out.reward, out.terminated, truncated, info

    def step_info(self, out: Optional[StepOutcome]) -> Dict[str, Any]:
        """Deterministic per-step info (no wall-clock timings), same keys and types every step,
        never NaN: ``follow_error_m`` is :data:`NO_FOLLOW_ERROR` when there is no following error
        (and at reset); ``min_clearance_m`` is ``inf`` without another pedestrian."""
        return {
            "pipeline_command": self._pipeline_cmd.copy(),
            "command": np.asarray(self._last_cmd, float).copy(),
            "follow_error_m": (float(out.follow_error_m) if out and np.isfinite(out.follow_error_m)
                               else NO_FOLLOW_ERROR),
            "min_clearance_m": float(out.min_clearance_m) if out else float("inf"),
            "collisions": int(self._collisions),
            "goal_reached": bool(out.goal_reached) if out else False,
            "termination": out.reason if out else "",
            "sim_time_s": float(self.world.time_s) if self.world else 0.0,
            "episode_seed": int(self.episode_seed if self.episode_seed is not None else -1),
        }

    @property
    def last_scans(self) -> Tuple[Any, ...]:
        """The LIDAR scans of the last observation (``pipeline.types.Scan``, one per sensor)."""
        return tuple(self._scans) if self.world is not None else ()

    @property
    def last_stack_info(self):
        """The pipeline's step info of the last observation (``StepInfo.as_dict()``: scan points,
        obstacles, target, plan, ...; None when the stack did not run)."""
        return self._stack_info if self.world is not None else None

    # ------------------------------------------------------------------ sensing
    def _sense(self, obs: Observation) -> Dict[str, np.ndarray]:
        info = None
        if self.needs_stack:
            dec = self.episode.decide(obs)
            info = dec.info
            self._pipeline_cmd = np.array([dec.command.v_mps, dec.command.omega_radps], float)
        self._stack_info = info
        self._scans = obs.scans
        return self._observe(obs.scans, obs.estimate, obs.truth, obs.ground_truth, info)

    def _observe(self, scans, est: RobotState, truth: RobotState, gt: GroundTruthView,
                 info) -> Dict[str, np.ndarray]:
        c = self.config
        specs = self._obs_specs
        obs: Dict[str, np.ndarray] = {}
        for key in c.observations:
            if key == "lidar":
                obs[key] = self._lidar(scans)
            elif key == "twist":
                obs[key] = np.asarray(est.twist, float)
            elif key == "target":
                obs[key] = self._target(est, truth, gt, info)
            elif key == "obstacles":
                obs[key], obs["obstacles_mask"] = self._obstacles(est, truth, gt, info)
            elif key == "ds_velocity":
                obs[key] = _rot_to_robot(est.pose, info["plan"].xi_dot)[0]
            elif key == "pipeline_command":
                obs[key] = self._pipeline_cmd.copy()
            elif key == "goal":
                if self.goal is None:
                    obs[key] = np.zeros(3)
                else:
                    obs[key] = np.concatenate([_to_robot(est.pose, self.goal)[0], [1.0]])
        out = {}
        for k, v in obs.items():
            s = specs[k]
            a = np.nan_to_num(np.asarray(v, float), nan=0.0)
            out[k] = np.clip(a, s.low, s.high).astype(np.float32)
        return out

    def _zero_obs(self) -> Dict[str, np.ndarray]:
        return {k: np.clip(np.zeros(s.shape, np.float32), s.low, s.high)
                for k, s in self.observation_specs().items()}

    def _lidar(self, scans) -> np.ndarray:
        parts = []
        by_n = iter(self._lidar_n)
        for scan in scans:
            r = np.asarray(scan.ranges_m, float)
            r = np.where(np.isfinite(r), np.minimum(r, scan.max_range_m), scan.max_range_m)
            n = next(by_n, len(r))
            if n < len(r):  # min-pool into n bins (the nearest return of each bin)
                edges = np.linspace(0, len(r), n + 1).astype(int)
                r = np.minimum.reduceat(r, edges[:-1])
            parts.append(r)
        want = sum(self._lidar_n)
        out = np.concatenate(parts) if parts else np.zeros(0)
        if out.size != want:  # a sensor missing from this step's scans: pad with max range
            pad = np.full(want, self.scenario.sim.lidar.max_range_m)
            pad[: min(want, out.size)] = out[:want]
            out = pad
        return out

    def _target(self, est, truth, gt, info) -> np.ndarray:
        if self.config.target_source == "ground_truth":
            tgt, pose = gt.target(), truth.pose
        else:
            tgt, pose = (info["target"] if info is not None else None), est.pose
        if tgt is None or not tgt.visible or not np.all(np.isfinite(tgt.position)):
            return np.zeros(5)
        p = _to_robot(pose, tgt.position)[0]
        v = _rot_to_robot(pose, tgt.velocity)[0]
        return np.array([p[0], p[1], v[0], v[1], 1.0])

    def _obstacles(self, est, truth, gt, info) -> Tuple[np.ndarray, np.ndarray]:
        K = self.config.max_obstacles
        if self.config.obstacle_source == "ground_truth":
            obs = Obstacles.concatenate([gt.pedestrian_obstacles(), gt.static_obstacles()])
            pose = truth.pose
        else:
            obs = Obstacles.empty() if info is None else (
                info["raw_obstacles"] if info["raw_obstacles"] is not None else info["obstacles"])
            pose = est.pose
        rows = np.zeros((K, 5))
        mask = np.zeros(K)
        if len(obs):
            ok = np.all(np.isfinite(obs.center), axis=1)
            p = _to_robot(pose, obs.center[ok])
            v = _rot_to_robot(pose, np.nan_to_num(obs.velocity[ok]))
            r = np.asarray(obs.radius_m, float)[ok]
            order = np.argsort(np.hypot(p[:, 0], p[:, 1]) - r, kind="stable")[:K]
            n = len(order)
            rows[:n] = np.column_stack([p[order], v[order], r[order]])
            mask[:n] = 1.0
        return rows, mask

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray:
        """An RGB frame (H, W, 3) uint8 through the EGL renderer (``sim.render``)."""
        from sim.render import Renderer

        if self.world is None:
            raise RuntimeError("render() before reset()")
        if self._renderer is None or self._renderer_model is not self.world.model:
            self.close_renderer()
            self._renderer = Renderer(self.world.model, self.scenario.render)
            self._renderer_model = self.world.model
        info = self._stack_info
        circles = None
        points = None
        path = None
        if info is not None:
            ob = info["obstacles"]
            circles = np.column_stack([ob.center, ob.radius_m]) if len(ob) else None
            points = info["scan_points"]
        return self._renderer.render(self.world.data, points=points, circles=circles, path=path)

    def close_renderer(self) -> None:
        if self._renderer is not None:
            try:
                self._renderer.close()
            finally:
                self._renderer = None
                self._renderer_model = None

    def close(self) -> None:
        self.close_renderer()
        self.world = None
        self.episode = None
