"""Frozen configuration of the simulated world: physics, robot, LIDAR, noise, static obstacles
(the video's in ``sim.render_config``).

Defaults live here, beside the code that uses them; scenario files (experiments/) hold only
differences.  Every field documents its unit; validation raises ``ValueError`` naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Tuple

from pipeline.types import CONTROL_PERIOD_S, WORLD_BOUND_M, WORLD_RANGE, RobotLimits
from sim.constants import MIN_OBSTACLE_HEIGHT_M, NAME_OR_EMPTY, SAFE_NAME_RULE
from sim.crowd.spawn import CrowdSpec
from sim.pedestrians import PedestrianSpec

__all__ = [
    "PhysicsConfig",
    "LidarConfig",
    "NoiseConfig",
    "RobotSpec",
    "ObstacleSpec",
    "WorldSpec",
    "PedestrianSpec",
    "TABLE_6_1",
]


def _check(cond: bool, key: str, allowed: str) -> None:
    if not cond:
        raise ValueError(f"{key}: must be {allowed}")


@dataclass(frozen=True)
class PhysicsConfig:
    """Physics stepping. ``implicitfast`` at 2 ms: Euler/RK4 blow up with stiff wheel servos."""

    timestep_s: float = field(
        default=0.002,
        metadata={
            "doc": "MuJoCo physics time step (s); 2 ms keeps the stiff wheel servos stable",
            "range": "[0.0001, 0.02]",
        },
    )
    integrator: str = field(
        default="implicitfast",
        metadata={
            "doc": "MuJoCo integrator; Euler and RK4 diverge with the stiff wheel servos at 2 ms",
            "choices": ("implicitfast", "implicit", "Euler", "RK4"),
        },
    )
    drive_dt_s: float = field(
        default=0.01,
        metadata={
            "doc": "period of the wheel-command rate limiter (s; 0.01 = 100 Hz)",
            "range": "(0, 1]",
        },
    )
    crowd_dt_s: float = field(
        default=0.05,
        metadata={
            "doc": "period of the crowd model's steps; bodies are interpolated in between (s)",
            "range": "(0, 1]",
        },
    )
    control_dt_s: float = field(
        default=CONTROL_PERIOD_S,
        metadata={
            "doc": "control period: the stack runs every this much simulated time (s; 0.05 = 20 Hz, thesis Table 6.2); also the controllers' step",
            "range": "(0, 1]",
        },
    )

    def __post_init__(self) -> None:
        _check(1e-4 <= self.timestep_s <= 0.02, "sim.physics.timestep_s", "in [0.0001, 0.02] s")
        _check(
            self.integrator in ("implicitfast", "implicit", "Euler", "RK4"),
            "sim.physics.integrator",
            "one of implicitfast, implicit, Euler, RK4",
        )
        _check(self.drive_dt_s >= self.timestep_s, "sim.physics.drive_dt_s", ">= timestep_s")
        _check(self.crowd_dt_s >= self.drive_dt_s, "sim.physics.crowd_dt_s", ">= drive_dt_s")
        _check(self.control_dt_s >= self.crowd_dt_s, "sim.physics.control_dt_s", ">= crowd_dt_s")
        for big, small, key in (
            (self.drive_dt_s, self.timestep_s, "drive_dt_s"),
            (self.crowd_dt_s, self.drive_dt_s, "crowd_dt_s"),
            (self.control_dt_s, self.crowd_dt_s, "control_dt_s"),
        ):
            ratio = big / small
            _check(
                abs(ratio - round(ratio)) < 1e-6,
                f"sim.physics.{key}",
                "an integer multiple of the next finer period "
                "(timestep_s | drive_dt_s | crowd_dt_s | control_dt_s)",
            )

    @property
    def physics_steps_per_drive_step(self) -> int:
        return max(1, int(round(self.drive_dt_s / self.timestep_s)))

    @property
    def drive_steps_per_crowd_step(self) -> int:
        return max(1, int(round(self.crowd_dt_s / self.drive_dt_s)))

    @property
    def physics_steps_per_crowd_step(self) -> int:
        return self.physics_steps_per_drive_step * self.drive_steps_per_crowd_step

    @property
    def crowd_steps_per_control_step(self) -> int:
        return max(1, int(round(self.control_dt_s / self.crowd_dt_s)))


@dataclass(frozen=True)
class LidarConfig:
    """Front and rear LIDARs: beams over ``fov_rad`` each, ranges clipped at max.

    ``backend``: ``"multiray"`` casts all beams of a sensor with one ``mj_multiRay`` call at the
    control rate (fastest, measured); ``"rangefinder"`` reads a ring of MuJoCo rangefinder sensors
    evaluated every ``sensor_interval_s``.  Both use the same sites and agree (tested).
    ``range_noise_std_m`` is Gaussian range noise, ``dropout_prob`` the chance a beam returns nothing.
    """

    beams: int = field(
        default=360,
        metadata={"doc": "beams per LIDAR over its field of view", "range": "[1, 8192]"},
    )
    fov_rad: float = field(
        default=6.283185307179586,
        metadata={
            "doc": "field of view of each LIDAR, centred on its forward axis (rad)",
            "range": "(0, 6.283185307179587]",
        },
    )
    max_range_m: float = field(
        default=6.0,
        metadata={"doc": "returns beyond this are no return (inf) (m)", "range": "(0, 100]"},
    )
    backend: str = field(
        default="multiray",
        metadata={
            "doc": "ray casting: multiray (one mj_multiRay call per sensor at the control rate) or rangefinder (MuJoCo rangefinder sensors)",
            "choices": ("multiray", "rangefinder"),
        },
    )
    range_noise_std_m: float = field(
        default=0.01,
        metadata={
            "doc": "standard deviation of the Gaussian noise added to every range (m)",
            "range": "[0, 10]",
        },
    )
    dropout_prob: float = field(
        default=0.0,
        metadata={
            "doc": "probability that a beam returns nothing (inf), per beam and scan",
            "range": "[0, 1]",
        },
    )
    enabled: Tuple[str, ...] = field(
        default=("front", "rear"),
        metadata={"doc": "LIDARs mounted and scanned: any of front, rear"},
    )
    sensor_interval_s: float = field(
        default=0.05,
        metadata={
            "used_when": ("backend", ("rangefinder",)),
            "doc": "period at which the sensors are evaluated (s)",
            "range": "(0, 10]",
        },
    )

    def __post_init__(self) -> None:
        _check(1 <= self.beams <= 8192, "sim.lidar.beams", "an integer in [1, 8192]")
        _check(0 < self.fov_rad <= 6.283185307179587, "sim.lidar.fov_rad", "in (0, 2π]")
        _check(0 < self.max_range_m <= 100, "sim.lidar.max_range_m", "in (0, 100] m")
        _check(
            self.backend in ("multiray", "rangefinder"),
            "sim.lidar.backend",
            "'multiray' or 'rangefinder'",
        )
        _check(self.range_noise_std_m >= 0, "sim.lidar.range_noise_std_m", ">= 0")
        _check(0 <= self.dropout_prob <= 1, "sim.lidar.dropout_prob", "in [0, 1]")
        _check(
            set(self.enabled) <= {"front", "rear"},
            "sim.lidar.enabled",
            "a list drawn from 'front', 'rear'",
        )

    def angles(self):
        """Beam angles in the sensor frame (rad), centred on the sensor's x axis."""
        import numpy as np

        if self.fov_rad >= 2 * np.pi - 1e-9:
            return -np.pi + 2 * np.pi * np.arange(self.beams) / self.beams
        return np.linspace(-self.fov_rad / 2, self.fov_rad / 2, self.beams)


@dataclass(frozen=True)
class NoiseConfig:
    """Noise of thesis ch. 6: input noise uniform ±``input_frac`` of the limits on every command,
    pose-estimate noise N(0, σ) on (x, y, θ).  Off by default; scenarios opt in."""

    input_frac: float = field(
        default=0.0,
        metadata={
            "doc": "command noise: uniform ±input_frac × the speed limits added to every (v, ω) command (fraction, thesis ch. 6)",
            "range": "[0, 1]",
        },
    )
    pose_std: Tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0),
        metadata={
            "doc": "standard deviation of the Gaussian noise on the pose estimate x, y (m), θ (rad)",
            "range": "[0, 10]",
        },
    )
    twist_std: Tuple[float, float] = field(
        default=(0.0, 0.0),
        metadata={
            "doc": "standard deviation of the Gaussian noise on the measured v (m/s) and ω (rad/s)",
            "range": "[0, 10]",
        },
    )

    def __post_init__(self) -> None:
        _check(0 <= self.input_frac <= 1, "sim.noise.input_frac", "in [0, 1]")
        _check(all(s >= 0 for s in self.pose_std), "sim.noise.pose_std", "three values >= 0")
        _check(all(s >= 0 for s in self.twist_std), "sim.noise.twist_std", "two values >= 0")


#: Thesis Table 6.1: the one definition of Qolo's default limits (``pipeline.types.RobotLimits``).
TABLE_6_1 = RobotLimits()


def _lim(default: float, rng: str, doc: str):
    return field(default=default, metadata={"range": rng, "doc": doc})


@dataclass(frozen=True)
class RobotSpec:
    """The robot's start pose and drive limits (thesis Table 6.1 by default).

    ``mass_kg`` 53 (empty) or 120 (with a user): the chassis mass is scaled to match.
    The limits here are the only definition of the robot's limits in a scenario: the drive
    enforces them and the planner and controllers get theirs from :meth:`limits` (wired in
    experiments/).  ``rate_limit``: the drive rate-limits commands at the acceleration limits,
    as the real robot does; ``false`` removes the acceleration limits everywhere (drive and
    controllers: speed limits only, thesis §6.4.1 Test 1).
    """

    start: Tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0),
        metadata={"range": WORLD_RANGE, "doc": "start pose x, y (m), θ (rad)"},
    )
    mass_kg: float = field(
        default=53.0,
        metadata={"range": "[20, 300]", "doc": "robot mass: 53 kg empty, 120 kg with a user (kg)"},
    )
    v_max_mps: float = _lim(TABLE_6_1.v_max_mps, "(0, 10]", "forward speed limit (m/s)")
    v_min_mps: float = _lim(TABLE_6_1.v_min_mps, "[-10, 0]", "backward speed limit (m/s, <= 0)")
    omega_max_radps: float = _lim(TABLE_6_1.omega_max_radps, "(0, 20]", "turn rate limit (rad/s)")
    accel_max_mps2: float = _lim(
        TABLE_6_1.accel_max_mps2, "(0, 50]", "linear acceleration limit (m/s²)"
    )
    ang_accel_max_radps2: float = _lim(
        TABLE_6_1.ang_accel_max_radps2, "(0, 100]", "angular acceleration limit (rad/s²)"
    )
    jerk_max_mps3: float = _lim(
        TABLE_6_1.jerk_max_mps3, "(0, 1000]", "linear jerk limit (m/s³; MPC jerk_limits only)"
    )
    ang_jerk_max_radps3: float = _lim(
        TABLE_6_1.ang_jerk_max_radps3,
        "(0, 1000]",
        "angular jerk limit (rad/s³; MPC jerk_limits only)",
    )
    rate_limit: bool = field(
        default=True,
        metadata={
            "doc": "acceleration limits on (false: speed limits only, drive and controllers)"
        },
    )
    allow_start_in_contact: bool = field(
        default=False,
        metadata={
            "doc": "start overlapping an obstacle or a person on purpose (a fault scenario); "
            "otherwise such a start is refused at load time"
        },
    )

    def __post_init__(self) -> None:
        _check(
            all(abs(x) <= WORLD_BOUND_M for x in self.start),
            "robot.start",
            f"finite, within ±{WORLD_BOUND_M:g} (m, m, rad)",
        )
        _check(20 <= self.mass_kg <= 300, "robot.mass_kg", "in [20, 300] kg")
        _check(self.v_max_mps > 0, "robot.v_max_mps", "> 0")
        _check(self.v_min_mps <= 0, "robot.v_min_mps", "<= 0")
        _check(self.omega_max_radps > 0, "robot.omega_max_radps", "> 0")
        _check(self.accel_max_mps2 > 0, "robot.accel_max_mps2", "> 0")
        _check(self.ang_accel_max_radps2 > 0, "robot.ang_accel_max_radps2", "> 0")

    def limits(self) -> RobotLimits:
        """The limits the planner and the controllers use (acceleration ∞ without rate limit)."""
        inf = float("inf")
        return RobotLimits(
            v_max_mps=self.v_max_mps,
            v_min_mps=self.v_min_mps,
            omega_max_radps=self.omega_max_radps,
            accel_max_mps2=self.accel_max_mps2 if self.rate_limit else inf,
            ang_accel_max_radps2=self.ang_accel_max_radps2 if self.rate_limit else inf,
            jerk_max_mps3=self.jerk_max_mps3,
            ang_jerk_max_radps3=self.ang_jerk_max_radps3,
        )


OBSTACLE_SHAPES = ("circle", "ellipse", "box", "wall")
#: Why an obstacle must be at least ``MIN_OBSTACLE_HEIGHT_M`` high (sim/constants.py).
LOW_OBSTACLE_REASON = (
    "Qolo's castors and wheels roll over a lower floor feature, which the simulation does not model"
)


@dataclass(frozen=True)
class ObstacleSpec:
    """A static obstacle.

    - ``circle``: ``center``, ``radius_m``.
    - ``ellipse``: ``center``, ``semi_axes`` (a, b), ``angle_rad`` (thesis ch. 6 uses these).
    - ``box``: ``center``, ``half_extents`` (hx, hy), ``angle_rad``.
    - ``wall``: segment ``start`` → ``end`` with ``thickness_m``.
    ``height_m`` is the vertical extent from the floor, at least 0.02 m as Qolo rolls over lower
    things (the LIDARs at 0.36–0.47 m see only taller ones).
    """

    shape: str = field(
        default="circle",
        metadata={
            "doc": "obstacle geometry: circle, ellipse, box or wall",
            "choices": OBSTACLE_SHAPES,
        },
    )
    center: Tuple[float, float] = field(
        default=(0.0, 0.0),
        metadata={
            "used_when": ("shape", ("circle", "ellipse", "box")),
            "doc": "centre x, y in the world frame (m)",
            "range": WORLD_RANGE,
        },
    )
    radius_m: float = field(
        default=0.3,
        metadata={
            "used_when": ("shape", ("circle",)),
            "doc": "radius (m)",
            "range": "[0.001, 1000]",
        },
    )
    semi_axes: Tuple[float, float] = field(
        default=(0.3, 0.3),
        metadata={
            "used_when": ("shape", ("ellipse",)),
            "doc": "semi-axes a, b along the obstacle's own x and y (m)",
            "range": "[0.001, 1000]",
        },
    )
    half_extents: Tuple[float, float] = field(
        default=(0.5, 0.5),
        metadata={
            "used_when": ("shape", ("box",)),
            "doc": "half side lengths hx, hy along the obstacle's own x and y (m)",
            "range": "[0.001, 1000]",
        },
    )
    angle_rad: float = field(
        default=0.0,
        metadata={
            "used_when": ("shape", ("ellipse", "box")),
            "doc": "rotation of the obstacle's x axis from the world x axis (rad)",
            "range": "[-1000, 1000]",
        },
    )
    start: Tuple[float, float] = field(
        default=(0.0, 0.0),
        metadata={
            "used_when": ("shape", ("wall",)),
            "doc": "first end point x, y of the wall's centre line (m)",
            "range": WORLD_RANGE,
        },
    )
    end: Tuple[float, float] = field(
        default=(1.0, 0.0),
        metadata={
            "used_when": ("shape", ("wall",)),
            "doc": "second end point x, y of the wall's centre line (m)",
            "range": WORLD_RANGE,
        },
    )
    thickness_m: float = field(
        default=0.1,
        metadata={
            "used_when": ("shape", ("wall",)),
            "doc": "thickness across the centre line (m)",
            "range": "[0.001, 100]",
        },
    )
    height_m: float = field(
        default=1.0,
        metadata={
            "doc": "vertical extent from the floor (m); below 0.36 m the LIDARs do not see it",
            "range": f"[{MIN_OBSTACLE_HEIGHT_M:g}, 100]",
            "range_reason": LOW_OBSTACLE_REASON,
        },
    )
    name: str = field(
        default="",
        metadata={
            "doc": "name of the body in the model (empty: numbered automatically)",
            "pattern": NAME_OR_EMPTY,
            "pattern_doc": "empty or " + SAFE_NAME_RULE,
        },
    )

    def __post_init__(self) -> None:
        _check(
            self.shape in OBSTACLE_SHAPES, "obstacles.shape", f"one of {', '.join(OBSTACLE_SHAPES)}"
        )
        # MuJoCo's collision functions crash on non-finite or astronomically large geometry
        # (mj_geomDistance segfaults): refuse it whoever builds the spec (files, gym, dm_env).
        label = f"obstacle {self.name!r} ({self.shape})" if self.name else f"{self.shape} obstacle"
        sizes = (
            self.radius_m,
            *self.semi_axes,
            *self.half_extents,
            self.thickness_m,
            self.height_m,
        )
        if not all(1e-3 <= x <= WORLD_BOUND_M for x in sizes):  # degenerate meshes fail too
            raise ValueError(
                f"{label}: sizes must be finite, in [0.001, {WORLD_BOUND_M:g}] m, got {sizes}"
            )
        _check(
            self.height_m >= MIN_OBSTACLE_HEIGHT_M,
            "obstacles.height_m",
            f"at least {MIN_OBSTACLE_HEIGHT_M:g} m ({LOW_OBSTACLE_REASON})",
        )
        coords = (*self.center, *self.start, *self.end)
        if not all(abs(x) <= WORLD_BOUND_M for x in coords):
            raise ValueError(
                f"{label}: center/start/end must be finite and within ±{WORLD_BOUND_M:g} m, "
                f"got {coords}"
            )
        if not abs(self.angle_rad) <= 1000.0:
            raise ValueError(
                f"{label}: angle_rad must be finite (|angle| <= 1000), got {self.angle_rad}"
            )
        if self.shape == "wall":
            length = (
                (self.end[0] - self.start[0]) ** 2 + (self.end[1] - self.start[1]) ** 2
            ) ** 0.5
            _check(length >= 1e-3, "obstacles.end", "at least 1 mm from start")


@dataclass(frozen=True)
class WorldSpec:
    """Everything the simulator needs to build and run one world."""

    robot: RobotSpec = field(default_factory=RobotSpec)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    pedestrians: Tuple[PedestrianSpec, ...] = ()
    obstacles: Tuple[ObstacleSpec, ...] = ()
    crowd: Optional[CrowdSpec] = None
    data_dir: Optional[str] = None  # replay files; None: the ETH/UCY files in sim/crowd/data
