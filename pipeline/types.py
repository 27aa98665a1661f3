"""Contracts between the simulator and the pipeline stages: the data passed between them.

Plain frozen dataclasses of numpy arrays; numpy and the standard library only, so that both ``sim``
and ``pipeline`` can import them.  Everything is in the world frame (REP-103: x forward, y left,
z up, yaw counter-clockwise) unless a field name says otherwise; units are in the field names.

Arrays are converted to ``float64`` (or ``int64`` for ids) and made read-only in ``__post_init__``
so that a stage can never mutate another stage's data by accident.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Mapping, Optional, Tuple

import numpy as np

__all__ = [
    "CONTROL_PERIOD_S",
    "DEADLINE_CLOCKS",
    "DEADLINE_MS",
    "WORLD_BOUND_M",
    "WORLD_RANGE",
    "RobotLimits",
    "Footprint",
    "QOLO_FOOTPRINT",
    "Scan",
    "RobotState",
    "PeopleDetections",
    "Obstacles",
    "Target",
    "PlannerOutput",
    "CommandStatus",
    "Command",
    "StepTimings",
    "wrap_angle",
    "sensor_world_pose",
]


def wrap_angle(angle_rad):
    """Wrap an angle (scalar or array) to [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


def _frozen_array(value, shape_tail: Tuple[int, ...], name: str, dtype=np.float64) -> np.ndarray:
    """Return ``value`` as a read-only array whose trailing dimensions are ``shape_tail``."""
    if type(value) is np.ndarray and value.dtype == dtype:
        arr = value.copy(order="K")  # fast path, same result as np.array(..., copy=True)
    else:
        arr = np.array(value, dtype=dtype, copy=True)
    shape = arr.shape
    ok = len(shape) == len(shape_tail)
    if ok:
        for want, got in zip(shape_tail, shape):
            if want >= 0 and got != want:
                ok = False
                break
    if not ok:
        if shape_tail == ():
            raise ValueError(f"{name}: expected a scalar, got shape {arr.shape}")
        if arr.size == 0 and len(shape_tail) >= 1:
            # Accept any empty input for an (N, ...) array: N = 0 is valid everywhere.
            arr = np.zeros((0,) + tuple(max(s, 0) for s in shape_tail[1:]), dtype=dtype)
        else:
            raise ValueError(f"{name}: expected shape {shape_tail} (-1 = any), got {arr.shape}")
    arr.setflags(write=False)
    return arr


def sensor_world_pose(robot_pose, mount_pose) -> np.ndarray:
    """World pose (x, y, yaw) of a sensor mounted at ``mount_pose`` (robot frame) on a robot at
    ``robot_pose`` (Eq. 7.28, sensor frame to world frame).  The one composition used by the
    simulated LIDARs, the perception and the fault injection.

    Non-finite inputs give a non-finite pose (the caller falls back to the robot pose), silently.
    """
    x, y, th = map(float, robot_pose)
    mx, my, myaw = map(float, mount_pose)
    if abs(th) < 1e300 and abs(x) + abs(y) + abs(mx) + abs(my) < 1e300:
        # finite and not astronomically large (NaN and inf fail these Python-float tests):
        # nothing below can warn, so numpy's errstate (a context manager per call) is not needed
        c, s = np.cos(th), np.sin(th)
        return np.array([x + c * mx - s * my, y + s * mx + c * my, th + myaw])
    with np.errstate(invalid="ignore", over="ignore"):
        c, s = np.cos(th), np.sin(th)
        return np.array([x + c * mx - s * my, y + s * mx + c * my, th + myaw])


def clip_scalar(x, lo, hi):
    """``np.clip`` for one float without the array round trip (same result, NaN included)."""
    if x != x:  # NaN passes through, as in numpy
        return x
    t = x if x > lo else lo
    if t != t:
        return t
    return t if t < hi else hi


def _set(obj, name: str, value) -> None:
    object.__setattr__(obj, name, value)


#: The control period of the pipeline: 20 Hz (thesis Table 6.2).  Scenarios set it once, as
#: ``sim.physics.control_dt_s``; the stages' defaults refer to this constant.
CONTROL_PERIOD_S = 0.05
#: The real-time budget of one pipeline step, the control period (thesis §3: 20 Hz loop).
DEADLINE_MS = 50.0
#: What the deadline is judged on.  "model" (default): a deterministic compute-time model — each
#: solve takes the configured modelled time (0 ms unless set) plus any injected delay — so a run
#: is the same on an idle and on a loaded machine.  "wall": the measured wall-clock time
#: (real-time emulation; results then depend on the machine and its load).
DEADLINE_CLOCKS = ("model", "wall")
#: Every coordinate of a scenario (starts, goals, waypoints, obstacle geometry, crowd regions,
#: target hints) lies within ±``WORLD_BOUND_M`` of the origin, so that every distance computed
#: from them (MuJoCo's collision functions, the DS field, the metrics) stays finite and exact.
WORLD_BOUND_M = 1.0e4
#: :data:`WORLD_BOUND_M` as a configuration range (the ``"range"`` metadata of a coordinate field).
WORLD_RANGE = f"[-{WORLD_BOUND_M:g}, {WORLD_BOUND_M:g}]"


@dataclass(frozen=True)
class Footprint:
    """The robot's outline in the plane: a capsule whose axis runs along the robot's x axis from
    ``front_x_m`` to ``rear_x_m`` (metres from the reference point between the wheels), radius
    ``radius_m``.  Qolo's is :data:`QOLO_FOOTPRINT`, the one definition the MJCF's footprint geom,
    the metrics and the speed governor share."""

    front_x_m: float
    rear_x_m: float
    radius_m: float

    def segment(self, pose) -> np.ndarray:
        """The axis in the world, rows (front, rear) (2, 2), for a pose (x, y, θ)."""
        c, s = math.cos(pose[2]), math.sin(pose[2])
        xs = np.array([self.front_x_m, self.rear_x_m])
        return np.stack([pose[0] + c * xs, pose[1] + s * xs], axis=1)


#: Qolo: 0.8 m wide, 1.35 m long (0.45 m ahead of the wheel axle, 0.9 m behind it).
QOLO_FOOTPRINT = Footprint(front_x_m=0.05, rear_x_m=-0.50, radius_m=0.40)


@dataclass(frozen=True)
class RobotLimits:
    """Qolo's command limits, thesis Table 6.1 (speed, acceleration, jerk).

    ``v_min_mps`` (<= 0) is the backward speed limit; its default is the thesis's -v_max (-1.5 m/s).
    The scenario's ``[robot]`` sets all of them (``robot.v_min_mps`` etc.).
    """

    v_max_mps: float = 1.5
    v_min_mps: float = -1.5
    omega_max_radps: float = 3.0
    accel_max_mps2: float = 1.5
    ang_accel_max_radps2: float = 3.5
    jerk_max_mps3: float = 0.1
    ang_jerk_max_radps3: float = 0.05

    def __post_init__(self) -> None:
        speeds = (self.v_max_mps, -self.v_min_mps, self.omega_max_radps)
        if not all(0.0 <= x < float("inf") for x in speeds):  # NaN fails too
            raise ValueError(
                "RobotLimits: speed limits must be finite with v_max_mps >= 0 >= v_min_mps and "
                f"omega_max_radps >= 0, got {speeds}"
            )
        rates = (
            self.accel_max_mps2,
            self.ang_accel_max_radps2,
            self.jerk_max_mps3,
            self.ang_jerk_max_radps3,
        )
        if not all(x > 0.0 for x in rates):  # inf allowed: no rate limit
            raise ValueError(f"RobotLimits: rate limits must be > 0 (inf: none), got {rates}")

    def clip(self, v_mps: float, omega_radps: float) -> Tuple[float, float]:
        """Clip a command to the speed limits; NaN/inf become 0 (a safe value)."""
        v = float(v_mps) if np.isfinite(v_mps) else 0.0
        w = float(omega_radps) if np.isfinite(omega_radps) else 0.0
        v = float(clip_scalar(v, self.v_min_mps, self.v_max_mps))
        w = float(clip_scalar(w, -self.omega_max_radps, self.omega_max_radps))
        # Limits that are themselves non-finite (built around __post_init__) must not leak NaN.
        return (v if math.isfinite(v) else 0.0, w if math.isfinite(w) else 0.0)


@dataclass(frozen=True)
class Scan:
    """One LIDAR scan.

    ``mount_pose`` is the sensor's pose in the robot (base) frame: (x_m, y_m, yaw_rad).
    ``origin_pose`` is the sensor's pose in the world frame at ``t_s`` as the robot believed it
    when the scan was taken (x_m, y_m, yaw_rad); perception may ignore it and compose the
    estimated robot pose with ``mount_pose`` instead (Eq. 7.28–7.30).
    ``angles_rad[i]`` is the beam angle in the sensor frame, ``ranges_m[i]`` its range; ``inf``
    means no return within ``max_range_m``; NaN is possible from a faulty sensor and must be
    tolerated by consumers.
    """

    t_s: float
    sensor: str
    mount_pose: np.ndarray
    angles_rad: np.ndarray
    ranges_m: np.ndarray
    max_range_m: float = 6.0
    origin_pose: Optional[np.ndarray] = None

    def __post_init__(self) -> None:
        _set(self, "mount_pose", _frozen_array(self.mount_pose, (3,), "Scan.mount_pose"))
        angles = _frozen_array(self.angles_rad, (-1,), "Scan.angles_rad")
        ranges = _frozen_array(self.ranges_m, (-1,), "Scan.ranges_m")
        if angles.shape != ranges.shape:
            raise ValueError(
                f"Scan: angles_rad {angles.shape} and ranges_m {ranges.shape} differ in shape"
            )
        _set(self, "angles_rad", angles)
        _set(self, "ranges_m", ranges)
        if self.origin_pose is not None:
            _set(self, "origin_pose", _frozen_array(self.origin_pose, (3,), "Scan.origin_pose"))
        _set(self, "t_s", float(self.t_s))
        _set(self, "max_range_m", float(self.max_range_m))

    @property
    def n_beams(self) -> int:
        return int(self.ranges_m.shape[0])


@dataclass(frozen=True)
class RobotState:
    """Robot pose (x_m, y_m, theta_rad) and twist (v_mps, omega_radps) at ``t_s``.

    The simulator hands out two of these: the ground truth and the (noisy) estimate the pipeline
    sees; they are different objects and only ``experiments`` ever holds both.
    """

    t_s: float
    pose: np.ndarray
    twist: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self) -> None:
        _set(self, "t_s", float(self.t_s))
        _set(self, "pose", _frozen_array(self.pose, (3,), "RobotState.pose"))
        _set(self, "twist", _frozen_array(self.twist, (2,), "RobotState.twist"))

    @property
    def position(self) -> np.ndarray:
        return self.pose[:2]

    @property
    def theta_rad(self) -> float:
        return float(self.pose[2])

    @property
    def v_mps(self) -> float:
        return float(self.twist[0])

    @property
    def omega_radps(self) -> float:
        return float(self.twist[1])


@dataclass(frozen=True)
class PeopleDetections:
    """Output of the robot's people detector (thesis §3.1): world positions at ``t_s``.

    It runs at 10 Hz and may contain false positives and misses.  ``fresh`` is False when the
    detector produced nothing new since the previous control step (the previous list is repeated).
    """

    t_s: float
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    confidence: Optional[np.ndarray] = None
    fresh: bool = True

    def __post_init__(self) -> None:
        _set(self, "t_s", float(self.t_s))
        pos = _frozen_array(self.positions, (-1, 2), "PeopleDetections.positions")
        _set(self, "positions", pos)
        conf = self.confidence
        if conf is None:
            conf = np.ones(pos.shape[0])
        conf = _frozen_array(conf, (-1,), "PeopleDetections.confidence")
        if conf.shape[0] != pos.shape[0]:
            raise ValueError("PeopleDetections: confidence and positions differ in length")
        _set(self, "confidence", conf)

    @classmethod
    def empty(cls, t_s: float = 0.0) -> PeopleDetections:
        return cls(t_s=t_s)

    def __len__(self) -> int:
        return int(self.positions.shape[0])


@dataclass(frozen=True)
class Obstacles:
    """N obstacles as arrays (N = 0 is valid).

    ``axes_m[i] = (a, b)`` are the semi-axes of an ellipse rotated by ``angle_rad[i]`` about
    ``center[i]``; a circle of radius r has ``a = b = r``.  ``velocity`` (m/s) and
    ``angular_velocity_radps`` describe the obstacle motion (Eq. 5.13–5.14).  ``margin_m[i]`` is the
    safety margin the planner adds to the axes (the enlargement of Eq. 8.4 may already be folded
    into ``axes_m``; ``margin_m`` is extra).  ``track_id[i]`` is a stable identity (-1 = none).
    """

    center: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    # None (the default) is replaced by the field's default array in __post_init__: after
    # construction every field is an array, which is the type the rest of the code sees.
    velocity: np.ndarray = None  # type: ignore[assignment]
    axes_m: np.ndarray = None  # type: ignore[assignment]
    angle_rad: np.ndarray = None  # type: ignore[assignment]
    margin_m: np.ndarray = None  # type: ignore[assignment]
    track_id: np.ndarray = None  # type: ignore[assignment]
    angular_velocity_radps: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        center = _frozen_array(self.center, (-1, 2), "Obstacles.center")
        n = center.shape[0]
        _set(self, "center", center)

        def fill(name, value, tail, default, dtype=np.float64):
            if value is None:  # fresh and of the right shape: no copy or check needed
                arr = np.full((n,) + tail, default, dtype=dtype)
                arr.setflags(write=False)
                _set(self, name, arr)
                return
            arr = _frozen_array(value, (-1,) + tail, f"Obstacles.{name}", dtype=dtype)
            if arr.shape[0] != n:
                raise ValueError(f"Obstacles.{name}: {arr.shape[0]} rows for {n} obstacles")
            _set(self, name, arr)

        fill("velocity", self.velocity, (2,), 0.0)
        fill("axes_m", self.axes_m, (2,), 0.25)
        fill("angle_rad", self.angle_rad, (), 0.0)
        fill("margin_m", self.margin_m, (), 0.0)
        fill("track_id", self.track_id, (), -1, dtype=np.int64)
        fill("angular_velocity_radps", self.angular_velocity_radps, (), 0.0)

    @classmethod
    def empty(cls) -> Obstacles:
        return cls()

    @classmethod
    def circles(cls, center, radius_m, velocity=None, track_id=None, margin_m=None) -> Obstacles:
        """Circles of radius ``radius_m`` (scalar or per obstacle)."""
        center = np.asarray(center, dtype=float).reshape(-1, 2)
        r = np.broadcast_to(np.asarray(radius_m, dtype=float), (center.shape[0],))
        return cls(
            center=center,
            velocity=velocity,
            axes_m=np.stack([r, r], axis=1),
            track_id=track_id,
            margin_m=margin_m,
        )

    def __len__(self) -> int:
        return int(self.center.shape[0])

    @property
    def n(self) -> int:
        return int(self.center.shape[0])

    @property
    def radius_m(self) -> np.ndarray:
        """Bounding-circle radius of each obstacle (max semi-axis + margin)."""
        return np.max(self.axes_m, axis=1) + self.margin_m

    def select(self, mask) -> Obstacles:
        """The subset of obstacles where ``mask`` (bool array or index array) selects."""
        fields = dict(
            center=self.center[mask],
            velocity=self.velocity[mask],
            axes_m=self.axes_m[mask],
            angle_rad=self.angle_rad[mask],
            margin_m=self.margin_m[mask],
            track_id=self.track_id[mask],
            angular_velocity_radps=self.angular_velocity_radps[mask],
        )
        if isinstance(mask, np.ndarray) and mask.dtype.kind in "bi":
            return Obstacles._owned(**fields)  # advanced indexing: fresh arrays
        return Obstacles(**fields)

    @classmethod
    def _owned(cls, **arrays) -> Obstacles:
        """Construct from arrays the caller has just created and hands over (no copy).

        Validated like the constructor (shape, dtype, row count) and made read-only in place;
        an array that is not a plain, data-owning ndarray of the right shape and dtype goes
        through the regular (copying) constructor instead.
        """
        n = None
        for name, tail, dtype, _ in _OBSTACLE_FIELDS:
            a = arrays.get(name)
            if a is None:
                if name == "center":
                    return cls(**arrays)
                continue
            if (
                type(a) is not np.ndarray
                or a.dtype != dtype
                or a.ndim != 1 + len(tail)
                or a.shape[1:] != tail
                or a.base is not None
                or not a.flags.owndata
            ):
                return cls(**arrays)
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                return cls(**arrays)  # raises the constructor's error
        obj = object.__new__(cls)
        for name, tail, dtype, default in _OBSTACLE_FIELDS:
            a = arrays.get(name)
            if a is None:
                a = np.full((n,) + tail, default, dtype=dtype)
            a.setflags(write=False)
            _set(obj, name, a)
        return obj

    @staticmethod
    def concatenate(items) -> Obstacles:
        items = [o for o in items if len(o) > 0]
        if not items:
            return Obstacles()
        cat = lambda name: np.concatenate([getattr(o, name) for o in items], axis=0)  # noqa: E731
        return Obstacles(
            center=cat("center"),
            velocity=cat("velocity"),
            axes_m=cat("axes_m"),
            angle_rad=cat("angle_rad"),
            margin_m=cat("margin_m"),
            track_id=cat("track_id"),
            angular_velocity_radps=cat("angular_velocity_radps"),
        )


# Obstacles fields: (name, trailing shape, dtype, default when None), as in __post_init__.
_OBSTACLE_FIELDS = (
    ("center", (2,), np.float64, 0.0),
    ("velocity", (2,), np.float64, 0.0),
    ("axes_m", (2,), np.float64, 0.25),
    ("angle_rad", (), np.float64, 0.0),
    ("margin_m", (), np.float64, 0.0),
    ("track_id", (), np.int64, -1),
    ("angular_velocity_radps", (), np.float64, 0.0),
)


@dataclass(frozen=True)
class Target:
    """The person to follow, as perception believes it.

    ``visible`` is False when the target is not seen at this step (``position``/``velocity`` are
    then the last estimate, possibly predicted); ``confidence`` is in [0, 1]; ``track_id`` -1 when
    no target was ever acquired.  ``radius_m`` is its physical radius (before enlargement).
    """

    position: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    track_id: int = -1
    confidence: float = 0.0
    visible: bool = False
    radius_m: float = 0.3
    t_s: float = 0.0

    def __post_init__(self) -> None:
        _set(self, "position", _frozen_array(self.position, (2,), "Target.position"))
        _set(self, "velocity", _frozen_array(self.velocity, (2,), "Target.velocity"))
        _set(self, "track_id", int(self.track_id))
        _set(self, "confidence", float(self.confidence))
        _set(self, "visible", bool(self.visible))
        _set(self, "radius_m", float(self.radius_m))
        _set(self, "t_s", float(self.t_s))

    @property
    def acquired(self) -> bool:
        return self.track_id >= 0


@dataclass(frozen=True)
class PlannerOutput:
    """The DS planner's output (thesis ch. 5).

    ``xi_dot`` is the desired planar velocity of the robot (m/s, world frame) after modulation and
    saturation; ``attractor`` the attractor position used (and ``attractor_velocity`` its velocity,
    Eq. 5.29); ``gamma[i]`` the Γ of each obstacle at the robot (Eq. 5.5), ``weights[i]`` its
    weight (Eq. 5.17), ``reference_points[i]`` its reference point.  ``status`` is "ok", "inside"
    (the robot is inside an obstacle and is being repelled), "no_target" or "fallback".
    """

    xi_dot: np.ndarray
    attractor: np.ndarray
    attractor_velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    gamma: np.ndarray = field(default_factory=lambda: np.zeros(0))
    weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    reference_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    status: str = "ok"
    diagnostics: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _set(self, "xi_dot", _frozen_array(self.xi_dot, (2,), "PlannerOutput.xi_dot"))
        _set(self, "attractor", _frozen_array(self.attractor, (2,), "PlannerOutput.attractor"))
        _set(
            self,
            "attractor_velocity",
            _frozen_array(self.attractor_velocity, (2,), "PlannerOutput.attractor_velocity"),
        )
        _set(self, "gamma", _frozen_array(self.gamma, (-1,), "PlannerOutput.gamma"))
        _set(self, "weights", _frozen_array(self.weights, (-1,), "PlannerOutput.weights"))
        _set(
            self,
            "reference_points",
            _frozen_array(self.reference_points, (-1, 2), "PlannerOutput.reference_points"),
        )


class CommandStatus(str, enum.Enum):
    """How a command was obtained: solved normally, the shifted previous plan, or a safe brake."""

    OK = "ok"
    FALLBACK = "fallback"
    BRAKE = "brake"


@dataclass(frozen=True)
class Command:
    """A velocity command for the unicycle (Eq. 3.2) and how it was obtained.

    ``horizon_states[k] = (x, y, θ)`` and ``horizon_inputs[k] = (v, ω)`` are the controller's
    predicted plan (None for controllers without one).  ``solve_ms`` is the controller's own
    wall-clock time; ``judged_ms`` the time its deadline was judged on (the modelled compute time,
    or ``solve_ms`` with ``deadline_clock = "wall"``).
    The constructor refuses NaN/inf commands: a stage that cannot produce a finite command must
    return ``Command.brake(...)``.
    """

    v_mps: float
    omega_radps: float
    status: CommandStatus = CommandStatus.OK
    horizon_states: Optional[np.ndarray] = None
    horizon_inputs: Optional[np.ndarray] = None
    solve_ms: float = 0.0
    message: str = ""
    judged_ms: float = 0.0

    def __post_init__(self) -> None:
        v, w = float(self.v_mps), float(self.omega_radps)
        if not (np.isfinite(v) and np.isfinite(w)):
            raise ValueError(f"Command: non-finite command v={v}, omega={w}")
        _set(self, "v_mps", v)
        _set(self, "omega_radps", w)
        _set(self, "status", CommandStatus(self.status))
        if self.horizon_states is not None:
            _set(
                self,
                "horizon_states",
                _frozen_array(self.horizon_states, (-1, 3), "Command.horizon_states"),
            )
        if self.horizon_inputs is not None:
            _set(
                self,
                "horizon_inputs",
                _frozen_array(self.horizon_inputs, (-1, 2), "Command.horizon_inputs"),
            )

    @classmethod
    def brake(
        cls,
        previous_v_mps: float = 0.0,
        previous_omega_radps: float = 0.0,
        dt_s: float = CONTROL_PERIOD_S,
        limits: RobotLimits = RobotLimits(),
        message: str = "",
    ) -> Command:
        """A bounded brake: decelerate from the previous command at the acceleration limits.

        Always finite, whatever the limits: a step (``dt_s``·acceleration) that is not a positive
        number (NaN, or no limits at all) brakes to a stop at once, the safe last resort.
        """
        v0, w0 = limits.clip(previous_v_mps, previous_omega_radps)
        dv = limits.accel_max_mps2 * dt_s
        dw = limits.ang_accel_max_radps2 * dt_s
        dv = dv if dv > 0.0 else float("inf")  # NaN → stop
        dw = dw if dw > 0.0 else float("inf")
        v = math.copysign(max(abs(v0) - dv, 0.0), v0)
        w = math.copysign(max(abs(w0) - dw, 0.0), w0)
        return cls(v_mps=v, omega_radps=w, status=CommandStatus.BRAKE, message=message)


@dataclass(frozen=True)
class StepTimings:
    """Wall-clock milliseconds spent in each stage of one pipeline step."""

    perception_ms: float = 0.0
    planning_ms: float = 0.0
    control_ms: float = 0.0
    total_ms: float = 0.0
