"""ORCA pedestrians: Optimal Reciprocal Collision Avoidance (van den Berg, Guy, Lin, Manocha,
"Reciprocal n-body collision avoidance", Robotics Research, ISRR 2011), own numpy/Python port.

Why our own: the registry's only working prebuilt wheel, ``pyrvo`` 0.4.3 (RVO2 bindings), installs
and runs, but hard-depends on ``ir-sim`` (a whole robot simulator with matplotlib, shapely, loguru,
imageio, ...) and is a single-author release; ``rvo2`` / ``pyrvo2-*`` ship no wheel (the
Cython bindings of CrowdNav must be compiled — the installation pain users report).  The
algorithm (RVO2's ``Agent::computeNewVelocity``: half-planes and linear programs) lives in
:mod:`crowd_models.orca`, shared with the ORCA robot policy; this module builds each pedestrian's
neighbours (responsibility ½ between ORCA agents and 1 against everything that does not
reciprocate: other models' pedestrians, the robot, static obstacles) and integrates.  The velocity update
runs compiled (:mod:`sim.crowd.kernels.orca`, same arithmetic) unless ``QOLO_KERNELS=numpy``.

Approximations (documented): the robot capsule is three discs of the capsule radius along its
axis (≤ 2.5 cm under the true outline for Qolo); static circles are discs and walls the closest
point of each segment (a disc of radius 0), both with ``time_horizon_obst_s`` — RVO2's exact
polygon obstacles are not ported.  The robot velocity is read as world-frame (vx, vy).

A perfectly symmetric start (people exactly evenly spaced on a circle) can still deadlock, as in
RVO2 itself: the spawner's jitter (CrowdNav's ±0.5 m) avoids it.

Velocities are recomputed every ``update_period_s`` (RVO2's time step; CrowdNav uses 0.25 s) and
held in between; positions integrate every crowd step.  Defaults (CrowdNav's RVO2 setup):
neighbour distance 10 m, 10 neighbours, time horizons 5 s, max speed = preferred speed 1 m/s,
radius 0.3 m with a 0.01 m safety margin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np

from crowd_models.orca import orca_velocities
from sim.crowd.geometry import closest_point_on_segment
from sim.crowd.goal_seeking import GoalSeekingCrowd
from sim.pedestrians import CrowdContext

__all__ = ["OrcaConfig", "OrcaMotion", "orca_velocities"]


@dataclass(frozen=True)
class OrcaConfig:
    """ORCA parameters (RVO2 / CrowdNav defaults)."""

    preferred_speed_mps: float = 1.0
    max_speed_factor: float = 1.0
    neighbor_dist_m: float = 10.0
    max_neighbors: int = 10
    time_horizon_s: float = 5.0
    time_horizon_obst_s: float = 5.0
    safety_margin_m: float = 0.01
    update_period_s: float = 0.1
    robot_discs: int = 3
    goal_tolerance_m: float = 0.3
    on_goal: str = "stop"
    # RVO2's examples perturb preferred velocities "a little to avoid deadlocks due to perfect
    # symmetry" (uniform direction, magnitude up to 1e-4); drawn from the model's Generator.
    pref_velocity_perturbation_mps: float = 1e-4

    def __post_init__(self) -> None:
        if self.on_goal not in ("stop", "new_goal", "swap"):
            raise ValueError(f"OrcaConfig.on_goal: {self.on_goal!r}; expected stop, new_goal, swap")
        for name in (
            "time_horizon_s",
            "time_horizon_obst_s",
            "update_period_s",
            "preferred_speed_mps",
            "max_speed_factor",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"OrcaConfig.{name} must be > 0")
        if self.max_neighbors < 0 or self.robot_discs < 1:
            raise ValueError("OrcaConfig: max_neighbors >= 0 and robot_discs >= 1 required")


class OrcaMotion(GoalSeekingCrowd):
    """ORCA pedestrians (MotionModel).  See the module docstring."""

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)
        self._since_update = np.inf
        # A stream of its own (fixed count per update), independent of the caller's other draws.
        self._perturb_rng = rng.spawn(1)[0]

    def _candidates(self, ctx: CrowdContext):
        """Dynamic neighbour candidates, the same for every agent (K,): the agents themselves
        (the first n), other models' pedestrians, the robot's discs (if visible).

        Returns positions (K, 2), velocities (K, 2), radii (K,) and responsibilities (K,).
        """
        p_all = np.asarray(ctx.positions, dtype=float)
        own = np.zeros(p_all.shape[0], dtype=bool)
        own[self.indices[self.indices < own.shape[0]]] = True
        others = (~own) & np.all(np.isfinite(p_all), axis=1)
        n = self._pos.shape[0]
        cand_pos = [self._pos]
        cand_vel = [self._vel]
        cand_rad = [self.radii + self.config.safety_margin_m]
        cand_resp = [np.full(n, 0.5)]
        o_pos = p_all[others]
        if o_pos.shape[0]:
            cand_pos.append(o_pos)
            cand_vel.append(np.nan_to_num(np.asarray(ctx.velocities, dtype=float)[others]))
            cand_rad.append(np.asarray(ctx.radii, float)[others])
            cand_resp.append(np.ones(o_pos.shape[0]))
        if ctx.robot_visible:
            seg = np.asarray(ctx.robot_segment, dtype=float).reshape(2, 2)
            if np.all(np.isfinite(seg)):
                m = self.config.robot_discs
                f = np.linspace(0.0, 1.0, m) if m > 1 else np.array([0.5])
                discs = seg[0] + f[:, None] * (seg[1] - seg[0])
                rv = np.nan_to_num(np.asarray(ctx.robot_velocity, float).reshape(-1)[:2])
                cand_pos.append(discs)
                cand_vel.append(np.broadcast_to(rv, (m, 2)))
                cand_rad.append(np.full(m, float(ctx.robot_radius_m)))
                cand_resp.append(np.ones(m))
        return (
            np.concatenate(cand_pos),
            np.concatenate(cand_vel),
            np.concatenate(cand_rad),
            np.concatenate(cand_resp),
        )

    def _neighbours(self, ctx: CrowdContext):
        """:func:`orca_velocities`' per-agent neighbour arrays (the candidates, broadcast)."""
        n = self._pos.shape[0]
        c_pos, c_vel, c_rad, c_resp = self._candidates(ctx)
        k = c_pos.shape[0]
        a_pos = np.broadcast_to(c_pos, (n, k, 2)).copy()
        a_pos[np.arange(n), np.arange(n)] = np.nan  # not one's own neighbour
        agents = (
            a_pos,
            np.broadcast_to(c_vel, (n, k, 2)),
            np.broadcast_to(c_rad, (n, k)),
            np.broadcast_to(c_resp, (n, k)),
        )
        s_pos = [np.zeros((n, 0, 2))]
        s_rad = [np.zeros((n, 0))]
        circles = np.asarray(ctx.circles, dtype=float).reshape(-1, 3)
        if circles.shape[0]:
            s_pos.append(np.broadcast_to(circles[:, :2], (n, circles.shape[0], 2)))
            s_rad.append(np.broadcast_to(circles[:, 2], (n, circles.shape[0])))
        walls = np.asarray(ctx.walls, dtype=float).reshape(-1, 2, 2)
        if walls.shape[0]:
            c = closest_point_on_segment(
                self._pos[:, None, :], walls[None, :, 0], walls[None, :, 1]
            )
            s_pos.append(c)
            s_rad.append(np.zeros((n, walls.shape[0])))
        statics = (np.concatenate(s_pos, axis=1), np.concatenate(s_rad, axis=1))
        return agents, statics

    def _compiled_velocities(
        self, ctx: CrowdContext, pref: np.ndarray, vmax: np.ndarray, dt_s: float
    ) -> np.ndarray:
        """:func:`orca_velocities` on :meth:`_neighbours`, in :mod:`sim.crowd.kernels`."""
        from sim.crowd.kernels import orca_step_velocities

        cfg = self.config
        c_pos, c_vel, c_rad, c_resp = self._candidates(ctx)
        c = np.ascontiguousarray
        return orca_step_velocities(
            c(self._pos),
            c(self._vel),
            c(self.radii, dtype=float),
            c(pref),
            c(vmax, dtype=float),
            c(c_pos),
            c(np.nan_to_num(c_vel)),
            c(c_rad),
            c(c_resp),
            self._pos.shape[0],
            c(np.asarray(ctx.circles, dtype=float).reshape(-1, 3)),
            c(np.asarray(ctx.walls, dtype=float).reshape(-1, 2, 2)),
            float(cfg.safety_margin_m),
            float(cfg.neighbor_dist_m),
            int(cfg.max_neighbors),
            1.0 / cfg.time_horizon_s,
            1.0 / cfg.time_horizon_obst_s,
            float(cfg.time_horizon_obst_s),
            1.0 / dt_s,
        )

    def step(self, ctx: CrowdContext) -> Tuple[np.ndarray, np.ndarray]:
        n = self._pos.shape[0]
        if n == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        cfg = self.config
        period = cfg.update_period_s
        if self._since_update >= period - 1e-9 or ctx.dt_s >= period:
            to_goal = self._goal - self._pos
            dist = np.linalg.norm(to_goal, axis=1)
            speed = np.minimum(self._v0, dist / max(period, ctx.dt_s))
            speed = np.where(self._arrived, 0.0, speed)
            pref = to_goal / np.maximum(dist, 1e-12)[:, None] * speed[:, None]
            if cfg.pref_velocity_perturbation_mps > 0.0:
                ang = self._perturb_rng.uniform(0.0, 2.0 * np.pi, n)
                mag = self._perturb_rng.uniform(0.0, cfg.pref_velocity_perturbation_mps, n)
                pref = pref + mag[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
            vmax = cfg.max_speed_factor * self._v0
            if self.compiled:
                self._vel = self._compiled_velocities(ctx, pref, vmax, max(period, ctx.dt_s))
            else:
                agents, statics = self._neighbours(ctx)
                self._vel = orca_velocities(
                    self._pos,
                    self._vel,
                    self.radii,
                    pref,
                    vmax,
                    agents,
                    statics,
                    cfg,
                    max(period, ctx.dt_s),
                )
            self._since_update = 0.0
        self._pos = self._pos + self._vel * ctx.dt_s
        self._since_update += ctx.dt_s
        self._handle_goals()
        return self._pos.copy(), self._vel.copy()
