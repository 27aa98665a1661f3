"""Pedestrian motion models: the common interface and the scripted models (thesis Eq. 8.2, sinusoidal target velocity).

Every motion model moves a *group* of pedestrians, vectorised over the group: it receives a
``CrowdContext`` (the state of every pedestrian, the robot and the static map) and returns the new
positions and velocities of its own pedestrians.  The world owns the mocap bodies and calls each
model at the crowd rate; models never touch MuJoCo.

Scripted models here: ``static``, ``constant_velocity``, ``waypoints``, ``sinusoidal``.
Reactive crowds (``social_force``, ``orca``) and ``replay`` of ETH/UCY data live in ``sim.crowd``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence, Tuple

import numpy as np

from pipeline.types import WORLD_BOUND_M, WORLD_RANGE

__all__ = [
    "CrowdContext",
    "MotionModel",
    "PedestrianSpec",
    "StaticMotion",
    "ConstantVelocityMotion",
    "WaypointsMotion",
    "SinusoidalMotion",
    "build_scripted_models",
    "SCRIPTED_MOTIONS",
]

SCRIPTED_MOTIONS = ("static", "constant_velocity", "waypoints", "sinusoidal")


@dataclass(frozen=True)
class CrowdContext:
    """What a motion model may read at one crowd step (world frame, SI units).

    ``robot_segment`` is the robot footprint capsule's axis as two world points (2, 2), with radius
    ``robot_radius_m``; ``walls`` are static line segments (W, 2, 2) and ``circles`` static discs
    (C, 3: x, y, r) — boxes and ellipses are given to models as their boundary segments.
    ``robot_visible`` False means the crowd must ignore the robot (CrowdNav's invisible robot).
    """

    t_s: float
    dt_s: float
    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    robot_pose: np.ndarray
    robot_velocity: np.ndarray
    robot_segment: np.ndarray
    robot_radius_m: float
    robot_visible: bool
    walls: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    circles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


class MotionModel(Protocol):
    """A group of pedestrians moved together.

    ``indices`` are the pedestrians (rows of ``CrowdContext.positions``) it moves.
    ``initial_positions()`` gives their positions at t = 0, ``step(ctx)`` their positions and
    velocities at ``ctx.t_s + ctx.dt_s``.  ``reset(rng)`` restarts the model (seeded).
    A row of NaN in the returned positions means that pedestrian is absent at that time (a replayed
    person not yet in or already out of the scene): the world parks its body out of the way and
    leaves it out of ground truth and contacts.
    """

    indices: np.ndarray

    def initial_positions(self) -> np.ndarray: ...

    def reset(self, rng: np.random.Generator) -> None: ...

    def step(self, ctx: CrowdContext) -> Tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class PedestrianSpec:
    """One scripted pedestrian from a scenario file.

    ``motion`` selects the model; its parameters (all optional, defaults beside the model):
    - ``constant_velocity``: ``velocity`` (vx, vy) m/s.
    - ``waypoints``: ``waypoints`` [(x, y), ...], ``speed_mps``, ``loop``.
    - ``sinusoidal`` (thesis Eq. 8.2 family): v(t) = base + amplitude ⊙ (cos ωt, sin ωt), saturated
      at ``max_speed_mps``: ``base_velocity``, ``amplitude``, ``frequency_radps``, ``phase_rad``.
    ``is_target`` marks the person the robot must follow (at most one per scenario).
    ``collides`` False makes the body contact-free (the LIDAR still sees it): the thesis §8.1
    "simulated target" is a known virtual obstacle, not a body the robot can bump into.
    """

    start: Tuple[float, float] = field(
        metadata={"doc": "start position x, y in the world frame (m)", "range": WORLD_RANGE}
    )
    motion: str = field(
        default="static",
        metadata={
            "doc": "motion model: static (stands at start), constant_velocity, waypoints, or sinusoidal (thesis Eq. 8.2 family)",
            "choices": SCRIPTED_MOTIONS,
        },
    )
    radius_m: float = field(
        default=0.25,
        metadata={
            "doc": "body radius: collision cylinder and what the LIDAR sees (m)",
            "range": "[0.01, 5]",
        },
    )
    height_m: float = field(
        default=1.7,
        metadata={"doc": "body height (m); the LIDARs scan at 0.36-0.47 m", "range": "(0, 10]"},
    )
    velocity: Tuple[float, float] = field(
        default=(0.0, 0.0),
        metadata={
            "used_when": ("motion", ("constant_velocity",)),
            "doc": "velocity vx, vy (m/s)",
            "range": "[-10, 10]",
        },
    )
    waypoints: Tuple[Tuple[float, float], ...] = field(
        default=(),
        metadata={
            "used_when": ("motion", ("waypoints",)),
            "doc": "points x, y walked in order, starting from start (m)",
            "range": WORLD_RANGE,
        },
    )
    speed_mps: float = field(
        default=1.0,
        metadata={
            "used_when": ("motion", ("waypoints",)),
            "doc": "walking speed along the waypoints (m/s)",
            "range": "(0, 10]",
        },
    )
    loop: bool = field(
        default=False,
        metadata={
            "used_when": ("motion", ("waypoints",)),
            "doc": "walk back to the first waypoint and repeat (false: stop at the last one)",
        },
    )
    base_velocity: Tuple[float, float] = field(
        default=(0.3, 0.3),
        metadata={
            "used_when": ("motion", ("sinusoidal",)),
            "doc": "mean velocity vx, vy of v(t) = base + amplitude ⊙ (cos ωt, sin ωt) (m/s)",
            "range": "[-10, 10]",
        },
    )
    amplitude: Tuple[float, float] = field(
        default=(0.2, 0.2),
        metadata={
            "used_when": ("motion", ("sinusoidal",)),
            "doc": "amplitude of the oscillating velocity term, per axis (m/s)",
            "range": "[-10, 10]",
        },
    )
    frequency_radps: float = field(
        default=0.3,
        metadata={
            "used_when": ("motion", ("sinusoidal",)),
            "doc": "angular frequency ω of the oscillation (rad/s)",
            "range": "[-100, 100]",
        },
    )
    phase_rad: float = field(
        default=0.0,
        metadata={
            "used_when": ("motion", ("sinusoidal",)),
            "doc": "phase added to ωt (rad)",
            "range": "[-1000, 1000]",
        },
    )
    max_speed_mps: float = field(
        default=0.5,
        metadata={
            "used_when": ("motion", ("sinusoidal",)),
            "doc": "the speed |v(t)| is saturated at this (m/s)",
            "range": "[0, 10]",
        },
    )
    is_target: bool = field(
        default=False,
        metadata={
            "doc": "this pedestrian is the person the robot follows (at most one; not with a [target] table)"
        },
    )
    collides: bool = field(
        default=True,
        metadata={
            "doc": "the body takes part in contacts; false: contact-free, still seen by the LIDAR (the thesis §8.1 simulated target)"
        },
    )

    def __post_init__(self) -> None:
        if self.motion not in SCRIPTED_MOTIONS:
            raise ValueError(
                f"motion: unknown motion {self.motion!r}; expected one of "
                f"{', '.join(SCRIPTED_MOTIONS)}"
            )
        if self.motion == "waypoints" and len(self.waypoints) < 1:
            raise ValueError("waypoints: at least one waypoint is required for motion 'waypoints'")
        if not 0 < self.radius_m < float("inf"):
            raise ValueError(f"radius_m: must be a finite number > 0 m, got {self.radius_m}")
        points = [*self.start, *(c for w in self.waypoints for c in w)]
        if not all(abs(c) <= WORLD_BOUND_M for c in points):  # NaN fails too
            raise ValueError(
                f"start/waypoints: coordinates must be finite and within ±{WORLD_BOUND_M:g} m"
            )


class StaticMotion:
    """Pedestrians standing still."""

    def __init__(self, indices: Sequence[int], starts: np.ndarray) -> None:
        self.indices = np.asarray(indices, dtype=np.int64)
        self._start = np.asarray(starts, dtype=float).reshape(-1, 2)

    def initial_positions(self) -> np.ndarray:
        return self._start.copy()

    def reset(self, rng: np.random.Generator) -> None:
        del rng

    def step(self, ctx: CrowdContext) -> Tuple[np.ndarray, np.ndarray]:
        return self._start.copy(), np.zeros_like(self._start)


class ConstantVelocityMotion:
    """p(t) = p0 + v t, evaluated in closed form (no drift)."""

    def __init__(self, indices: Sequence[int], starts: np.ndarray, velocities: np.ndarray) -> None:
        self.indices = np.asarray(indices, dtype=np.int64)
        self._start = np.asarray(starts, dtype=float).reshape(-1, 2)
        self._vel = np.asarray(velocities, dtype=float).reshape(-1, 2)

    def initial_positions(self) -> np.ndarray:
        return self._start.copy()

    def reset(self, rng: np.random.Generator) -> None:
        del rng

    def step(self, ctx: CrowdContext) -> Tuple[np.ndarray, np.ndarray]:
        t = ctx.t_s + ctx.dt_s
        return self._start + self._vel * t, self._vel.copy()


class WaypointsMotion:
    """Piecewise-linear paths at constant speed through waypoints, optionally looping.

    Closed-form in time: the arc length s = speed·t is mapped onto the polyline (vectorised over
    pedestrians with padded paths).  Without ``loop`` a pedestrian stops at its last waypoint.
    """

    def __init__(
        self,
        indices: Sequence[int],
        paths: Sequence[np.ndarray],
        speeds_mps: np.ndarray,
        loop: np.ndarray,
    ) -> None:
        self.indices = np.asarray(indices, dtype=np.int64)
        n = len(paths)
        lens = [len(p) for p in paths]
        m = max(lens) + 1  # +1 for the closing segment of a loop
        pts = np.zeros((n, m, 2))
        cum = np.full((n, m), np.inf)
        self._loop = np.asarray(loop, dtype=bool).reshape(n)
        for i, p in enumerate(paths):
            p = np.asarray(p, dtype=float).reshape(-1, 2)
            if self._loop[i]:
                p = np.vstack([p, p[:1]])
            k = len(p)
            pts[i, :k] = p
            pts[i, k:] = p[-1]
            seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
            cum[i, :k] = np.concatenate([[0.0], np.cumsum(seg)])
        self._pts = pts
        self._cum = cum
        self._total = np.array([cum[i][np.isfinite(cum[i])][-1] for i in range(n)])
        self._speed = np.asarray(speeds_mps, dtype=float).reshape(n)

    def initial_positions(self) -> np.ndarray:
        return self._pts[:, 0].copy()

    def reset(self, rng: np.random.Generator) -> None:
        del rng

    def _position(self, t: float) -> np.ndarray:
        s = self._speed * t
        total = np.maximum(self._total, 1e-12)
        s = np.where(self._loop, np.mod(s, total), np.minimum(s, self._total))
        # Segment index: last cumulative length <= s.
        idx = np.sum(self._cum <= s[:, None], axis=1) - 1
        idx = np.clip(idx, 0, self._pts.shape[1] - 2)
        rows = np.arange(len(s))
        p0 = self._pts[rows, idx]
        p1 = self._pts[rows, idx + 1]
        c0 = self._cum[rows, idx]
        c1 = self._cum[rows, idx + 1]
        seg = np.where(np.isfinite(c1), c1 - c0, 0.0)
        frac = np.where(seg > 1e-12, (s - c0) / np.where(seg > 1e-12, seg, 1.0), 0.0)
        return p0 + np.clip(frac, 0.0, 1.0)[:, None] * (p1 - p0)

    def step(self, ctx: CrowdContext) -> Tuple[np.ndarray, np.ndarray]:
        t1 = ctx.t_s + ctx.dt_s
        p1 = self._position(t1)
        p0 = self._position(ctx.t_s)
        return p1, (p1 - p0) / max(ctx.dt_s, 1e-9)


class SinusoidalMotion:
    """Thesis §8.1 target motion: v(t) = base + amp ⊙ (cos(ωt + φ), sin(ωt + φ)), |v| ≤ v_max.

    The thesis's simulated target (Eq. 8.2 family) uses base (0.3, 0.3), amplitude (0.2, 0.2),
    ω = 0.3 rad/s, saturated at 0.5 m/s.  Integrated exactly per step with the midpoint rule.
    """

    def __init__(
        self,
        indices: Sequence[int],
        starts: np.ndarray,
        base: np.ndarray,
        amplitude: np.ndarray,
        frequency_radps: np.ndarray,
        phase_rad: np.ndarray,
        max_speed_mps: np.ndarray,
    ) -> None:
        self.indices = np.asarray(indices, dtype=np.int64)
        n = len(self.indices)
        self._start = np.asarray(starts, dtype=float).reshape(n, 2)
        self._base = np.asarray(base, dtype=float).reshape(n, 2)
        self._amp = np.asarray(amplitude, dtype=float).reshape(n, 2)
        self._w = np.asarray(frequency_radps, dtype=float).reshape(n)
        self._phase = np.asarray(phase_rad, dtype=float).reshape(n)
        self._vmax = np.asarray(max_speed_mps, dtype=float).reshape(n)
        self._pos = self._start.copy()

    def initial_positions(self) -> np.ndarray:
        return self._start.copy()

    def reset(self, rng: np.random.Generator) -> None:
        del rng
        self._pos = self._start.copy()

    def velocity(self, t_s: float) -> np.ndarray:
        arg = self._w * t_s + self._phase
        v = self._base + self._amp * np.stack([np.cos(arg), np.sin(arg)], axis=1)
        speed = np.linalg.norm(v, axis=1)
        scale = np.where(speed > self._vmax, self._vmax / np.maximum(speed, 1e-12), 1.0)
        return v * scale[:, None]

    def step(self, ctx: CrowdContext) -> Tuple[np.ndarray, np.ndarray]:
        v_mid = self.velocity(ctx.t_s + 0.5 * ctx.dt_s)
        self._pos = self._pos + v_mid * ctx.dt_s
        return self._pos.copy(), self.velocity(ctx.t_s + ctx.dt_s)


def build_scripted_models(specs: Sequence[PedestrianSpec], offset: int = 0) -> list:
    """Group scripted pedestrians by motion type into one vectorised model per type.

    ``offset`` is the index of ``specs[0]`` among all pedestrians of the world.
    Raises ``ValueError`` naming the pedestrian for an unknown motion or bad parameters.
    """
    groups: dict = {m: [] for m in SCRIPTED_MOTIONS}
    for i, s in enumerate(specs):
        if s.motion not in groups:
            raise ValueError(
                f"pedestrians[{i}].motion: unknown motion {s.motion!r}; "
                f"expected one of {', '.join(SCRIPTED_MOTIONS)}"
            )
        if s.motion == "waypoints" and len(s.waypoints) < 1:
            raise ValueError(f"pedestrians[{i}].waypoints: at least one waypoint is required")
        groups[s.motion].append(i)
    models: list = []
    for motion, rows in groups.items():
        if not rows:
            continue
        idx = [offset + r for r in rows]
        sel = [specs[r] for r in rows]
        starts = np.array([s.start for s in sel], dtype=float)
        if motion == "static":
            models.append(StaticMotion(idx, starts))
        elif motion == "constant_velocity":
            models.append(ConstantVelocityMotion(idx, starts, np.array([s.velocity for s in sel])))
        elif motion == "waypoints":
            paths = [np.vstack([np.array(s.start)[None], np.array(s.waypoints)]) for s in sel]
            models.append(
                WaypointsMotion(
                    idx,
                    paths,
                    np.array([s.speed_mps for s in sel]),
                    np.array([s.loop for s in sel]),
                )
            )
        elif motion == "sinusoidal":
            models.append(
                SinusoidalMotion(
                    idx,
                    starts,
                    np.array([s.base_velocity for s in sel]),
                    np.array([s.amplitude for s in sel]),
                    np.array([s.frequency_radps for s in sel]),
                    np.array([s.phase_rad for s in sel]),
                    np.array([s.max_speed_mps for s in sel]),
                )
            )
    return models
