"""The pipeline stack: perception (ch. 7) → DS planner (ch. 5) → low-level control (ch. 6).

``Stack.step(scans, robot_state, people_detections, t_s) -> (Command, StepInfo)`` composes the
three stages with per-stage timings and explicit state (tracks, warm starts live in the stage
objects the stack owns; nothing global).  Any stage is selectable by configuration, and a
ground-truth perception option exists for ablations: the ground truth is handed in by the caller
(experiments/) through ``ground_truth=``; the pipeline never reads it by itself.

Safety: whatever a stage does (exception, NaN, overrun), ``step`` returns a finite command within
Table 6.1 and says in ``Command.status`` / ``StepInfo.status`` what happened.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Sequence

import numpy as np

from pipeline.control import ControlConfig
from pipeline.control.references import planning_state
from pipeline.perception import Perception, PerceptionConfig
from pipeline.perception.enlargement import enlarge_obstacles
from pipeline.planning import DSPlanner, PlannerConfig
from pipeline.policy import POLICIES, PoliciesConfig, make_policy
from pipeline.types import (
    DEADLINE_CLOCKS,
    DEADLINE_MS,
    Command,
    CommandStatus,
    Obstacles,
    PeopleDetections,
    PlannerOutput,
    RobotState,
    Scan,
    StepTimings,
    Target,
)

__all__ = ["Stack", "StackConfig", "StepInfo"]

log = logging.getLogger(__name__)

PERCEPTION_SOURCES = ("lidar", "ground_truth")
#: Perception statuses that can mean "no usable LIDAR data".  "empty_scan" alone is not blindness:
#: an open space (every beam inf = no return) is valid free space; see :func:`sensor_blind`.
BLIND_STATUSES = ("empty_scan", "bad_pose")


def sensor_blind(scans, perception_status: str) -> bool:
    """True when the robot cannot see: no scan at all, every range NaN (a failed sensor), or a
    non-finite pose.  All-inf ranges mean "nothing within range" and are *not* blind."""
    if perception_status == "bad_pose":
        return True
    if perception_status != "empty_scan":
        return False
    scans = [s for s in (scans or ()) if s is not None]
    if not scans:
        return True
    return all(s.n_beams == 0 or bool(np.all(np.isnan(s.ranges_m))) for s in scans)


TARGET_SOURCES = ("perception", "ground_truth")


@dataclass(frozen=True)
class StackConfig:
    """Configuration tree of the whole pipeline (thesis defaults beside each stage's code).

    ``perception_source``: "lidar" (the perception stage on the scans) or "ground_truth"
    (obstacles and target from the simulator, for ablations).  ``policy`` selects what drives the
    robot (:data:`pipeline.policy.POLICIES`): "ds_mpc" (the thesis stack: the DS planner and the
    low-level controller ``control.controller``, ``make_controller``; "go_to_goal" is the simple
    proportional baseline) or a baseline ("orca", "social_force", "dwa", parameters in
    ``policies``) on the same perception output and the planner's attractor.
    ``target_source``: "perception" (Alg. 13 on the people detections) or "ground_truth" (the
    thesis §8.1 "simulated target": known exactly; the LIDAR track on it is dropped from the
    obstacles within ``target_exclusion_m`` of its centre).
    ``field_grid``: side of the n×n grid of DS-field arrows computed when ``step(...,
    with_field=True)`` asks for them (for the rerun recording; 0 = never).
    ``blind_timeout_s`` (default 0.5 s): after this long without usable LIDAR data (no scan
    message, every range NaN, or a non-finite pose: :func:`sensor_blind`; all-inf ranges are free
    space, not blindness) the robot is driving blind; the stack then
    overrides the controller with a bounded brake (``Command.brake``, status "brake", counted in
    ``Stack.fault_counts["blind"]``) until scans come back, and ramps back to the controller's
    command at the acceleration limits.
    """

    perception_source: str = field(
        default="lidar",
        metadata={
            "doc": "obstacles from lidar (the perception stage on the scans) or ground_truth (the simulator's, for ablations)",
            "choices": PERCEPTION_SOURCES,
        },
    )
    target_source: str = field(
        default="perception",
        metadata={
            "doc": "target from perception (Alg. 13 on the people detections) or ground_truth (known exactly: the thesis §8.1 simulated target)",
            "choices": TARGET_SOURCES,
        },
    )
    target_exclusion_m: float = field(
        default=0.6,
        metadata={
            "used_when": ("target_source", ("ground_truth",)),
            "range": "[0, 10]",
            "doc": "LIDAR tracks within this of the true target centre are dropped from the obstacles (m)",
        },
    )
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    planning: PlannerConfig = field(default_factory=PlannerConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    policy: str = field(
        default="ds_mpc",
        metadata={
            "choices": tuple(POLICIES),
            "doc": "what drives the robot: ds_mpc (the thesis stack) or a baseline on the same "
            "perception output and attractor: orca, social_force, dwa",
        },
    )
    policies: PoliciesConfig = field(default_factory=PoliciesConfig)
    deadline_ms: float = field(
        default=DEADLINE_MS,
        metadata={
            "range": "(0, 1e9]",
            "doc": "real-time budget of one step (ms); also the solver deadline",
        },
    )
    deadline_clock: str = field(
        default="model",
        metadata={
            "choices": DEADLINE_CLOCKS,
            "doc": "what the deadline is judged on: 'model' (deterministic modelled compute time) or "
            "'wall' (measured wall-clock: real-time emulation, results depend on machine load)",
        },
    )
    model_solve_ms: float = field(
        default=0.0,
        metadata={
            "range": "[0, 1e6]",
            "doc": "modelled controller compute time per step with deadline_clock = 'model' (ms)",
        },
    )
    field_grid: int = field(
        default=9,
        metadata={
            "range": "[0, 64]",
            "doc": "side n of the n×n grid of DS-field arrows stored in the recording (0: none)",
        },
    )
    field_half_width_m: float = field(
        default=3.0,
        metadata={
            "range": "(0, 50]",
            "doc": "half side of the DS-field arrow grid, centred on the robot (m)",
        },
    )
    blind_timeout_s: float = field(
        default=0.5,
        metadata={
            "range": "[0, 60]",
            "doc": "after this long without usable LIDAR data the stack brakes until scans return (s)",
        },
    )

    def __post_init__(self) -> None:
        # r_robot and ε_safe are defined once, in the perception config (the obstacles'
        # enlargement); the planner's copies (the target's enlargement, Eq. 8.1) follow them.
        pc = self.perception
        if (self.planning.robot_radius_m, self.planning.safety_margin_m) != (
            pc.robot_radius_m,
            pc.safety_margin_m,
        ):
            object.__setattr__(
                self,
                "planning",
                dataclasses.replace(
                    self.planning,
                    robot_radius_m=pc.robot_radius_m,
                    safety_margin_m=pc.safety_margin_m,
                ),
            )
        if self.perception_source not in PERCEPTION_SOURCES:
            raise ValueError(f"perception_source: must be one of {', '.join(PERCEPTION_SOURCES)}")
        if self.policy not in POLICIES:
            raise ValueError(f"policy: must be one of {', '.join(POLICIES)}")
        if self.target_source not in TARGET_SOURCES:
            raise ValueError(f"target_source: must be one of {', '.join(TARGET_SOURCES)}")
        if not self.deadline_ms > 0:
            raise ValueError("deadline_ms: must be > 0")
        if self.deadline_clock not in DEADLINE_CLOCKS:
            raise ValueError(f"deadline_clock: must be one of {', '.join(DEADLINE_CLOCKS)}")
        if not (np.isfinite(self.model_solve_ms) and self.model_solve_ms >= 0):
            raise ValueError("model_solve_ms: must be finite and >= 0")
        if not 0 <= self.field_grid <= 64:
            raise ValueError("field_grid: must be in [0, 64]")
        if not (np.isfinite(self.blind_timeout_s) and self.blind_timeout_s >= 0):
            raise ValueError("blind_timeout_s: must be finite and >= 0")


@dataclass(frozen=True)
class StepInfo:
    """What one step did: timings, stage outputs for logging, and the overall status."""

    timings: StepTimings
    obstacles: Obstacles
    target: Optional[Target]
    plan: PlannerOutput
    status: str
    perception_status: str = "ok"
    scan_points: Optional[np.ndarray] = None
    field_points: Optional[np.ndarray] = None
    field_vectors: Optional[np.ndarray] = None
    errors: Sequence[str] = ()
    raw_obstacles: Optional[Obstacles] = None
    tracks: Optional[Obstacles] = None

    def as_dict(self) -> Dict[str, Any]:
        """Flat view for the runner: timings in ms and arrays for logging/metrics."""
        ob = self.obstacles
        circles = np.column_stack([ob.center, ob.radius_m]) if len(ob) else np.zeros((0, 3))
        return {
            "timings_ms": {
                "perception": self.timings.perception_ms,
                "planning": self.timings.planning_ms,
                "control": self.timings.control_ms,
            },
            "scan_points": self.scan_points,
            "obstacle_circles": circles,
            "field_points": self.field_points,
            "field_vectors": self.field_vectors,
            "target_visible": None if self.target is None else bool(self.target.visible),
            "target_position": None if self.target is None else self.target.position,
            "target_track_id": -1 if self.target is None else self.target.track_id,
            "status": self.status,
            "perception_status": self.perception_status,
            "errors": list(self.errors),
            "tracks": self.tracks if self.tracks is not None else ob,
            "target": self.target,
            "obstacles": ob,
            "raw_obstacles": self.raw_obstacles,
            "plan": self.plan,
        }


class Stack:
    """Perception → planning → control with a safety net around every stage."""

    def __init__(
        self,
        config: StackConfig = StackConfig(),
        seed: int = 0,
        goal_xy: Optional[np.ndarray] = None,
    ) -> None:
        self.config = config
        self.seed = int(seed)
        self.goal_xy = None if goal_xy is None else np.asarray(goal_xy, dtype=float)
        self.perception = Perception(config.perception, seed=self.seed)
        self.planner = DSPlanner(config.planning)
        self.policy = make_policy(config.policy, config.policies, config.planning, config.control)
        self.controller = self.policy.controller  # the guarded stage faults are injected into
        self._last_cmd = Command(0.0, 0.0)
        self._logged: set = set()
        self.fault_counts: Dict[str, int] = {}
        self._reset_blind()

    # ------------------------------------------------------------------ helpers
    def describe(self) -> Dict[str, Any]:
        c = self.config
        return {
            "policy": c.policy,
            "perception_source": c.perception_source,
            "perception_method": getattr(c.perception, "method", None),
            "planner_mode": getattr(c.planning, "mode", None),
            "attractor": getattr(c.planning, "attractor", None),
            "controller": c.control.controller,
            "horizon": c.control.horizon,
            "solver": c.control.solver,
            "fault_counts": dict(self.fault_counts),
        }

    def reset(self) -> None:
        self.perception.reset()
        self.planner.reset()
        self.policy.reset()
        self._last_cmd = Command(0.0, 0.0)
        self._logged = set()
        self.fault_counts = {}
        self._reset_blind()

    def _reset_blind(self) -> None:
        self._blind_on = False  # the previous step was blind
        self._blind_s = 0.0  # how long perception has been blind (consecutive steps)
        self._blind_t: Optional[float] = None  # clock of the previous blind step
        self._ramp = False  # after a blind brake: rate-limit the controller against the brake

    def _fault(self, kind: str, exc: BaseException) -> str:
        self.fault_counts[kind] = self.fault_counts.get(kind, 0) + 1
        if kind not in self._logged:  # once per episode, not per step
            self._logged.add(kind)
            log.warning(
                "pipeline %s failed (%s: %s); using a safe fallback", kind, type(exc).__name__, exc
            )
        return f"{kind}: {type(exc).__name__}: {exc}"

    def _brake(self, message: str) -> Command:
        lim = self.config.control.limits
        return Command.brake(
            self._last_cmd.v_mps,
            self._last_cmd.omega_radps,
            dt_s=self.config.control.dt_s,
            limits=lim,
            message=message,
        )

    def _blind_guard(
        self, cmd: Command, perception_status: str, t_s: float, blind: bool
    ) -> Command:
        """Driving blind (:func:`sensor_blind`): brake after ``blind_timeout_s``, resume after.

        The blind time is measured on the step clock (a non-finite or backward clock counts one
        control period per step, a gap counts in full: braking is always safe).  When perception
        recovers, the controller's command is rate-limited against the last (braked) command
        until it is reachable at the acceleration limits, so the restart is smooth whatever the
        controller remembered.
        """
        cfg = self.config
        dt = cfg.control.dt_s
        if blind:
            t = float(t_s) if t_s is not None and np.isfinite(t_s) else None
            if self._blind_on:
                step = t - self._blind_t if t is not None and self._blind_t is not None else dt
                self._blind_s += step if step > 0 else dt
            self._blind_on, self._blind_t = True, t
            if self._blind_s >= cfg.blind_timeout_s - 1e-9:
                self.fault_counts["blind"] = self.fault_counts.get("blind", 0) + 1
                msg = (
                    f"driving blind: perception {perception_status} for {self._blind_s:.2f} s "
                    f"(>= blind_timeout_s {cfg.blind_timeout_s:.2f} s); braking"
                )
                if "blind" not in self._logged:  # once per episode, not per step
                    self._logged.add("blind")
                    log.warning("pipeline %s", msg)
                self._ramp = True
                return self._brake(msg)
            return cmd
        self._blind_on, self._blind_s, self._blind_t = False, 0.0, None
        if self._ramp:
            lim = cfg.control.limits
            pv, pw = self._last_cmd.v_mps, self._last_cmd.omega_radps
            dv, dw = lim.accel_max_mps2 * dt, lim.ang_accel_max_radps2 * dt
            v = float(np.clip(cmd.v_mps, pv - dv, pv + dv))
            w = float(np.clip(cmd.omega_radps, pw - dw, pw + dw))
            if (v, w) == (cmd.v_mps, cmd.omega_radps):
                self._ramp = False  # the controller's command is reachable: back to normal
            else:
                cmd = dataclasses.replace(cmd, v_mps=v, omega_radps=w)
        return cmd

    # ------------------------------------------------------------------ the step
    def step(
        self,
        scans: Sequence[Scan],
        robot_state: RobotState,
        people_detections: Optional[PeopleDetections],
        t_s: float,
        ground_truth: Any = None,
        with_field: bool = False,
    ):
        cfg = self.config
        errors = []
        t0 = time.perf_counter()
        # -- perception
        scan_points = None
        perception_status = "ok"
        raw = None
        tracks = None
        try:
            if cfg.perception_source == "ground_truth":
                if ground_truth is None:
                    raise ValueError("perception_source = 'ground_truth' needs ground_truth=")
                obstacles = Obstacles.concatenate(
                    [ground_truth.pedestrian_obstacles(), ground_truth.static_obstacles()]
                )
                pc = cfg.perception
                obstacles = enlarge_obstacles(
                    obstacles, pc.enlargement, pc.robot_radius_m, pc.safety_margin_m
                )
                target = ground_truth.target()
            else:
                out = self.perception.step(scans, robot_state, people_detections, t_s)
                obstacles, target = out.obstacles, out.target
                scan_points = out.points_world
                perception_status = out.status
                raw = out.raw_obstacles
                tracks = out.tracks
            if cfg.target_source == "ground_truth" and cfg.perception_source == "lidar":
                if ground_truth is None:
                    raise ValueError("target_source = 'ground_truth' needs ground_truth=")
                target = ground_truth.target()
                if target is not None and len(obstacles):
                    d = np.linalg.norm(obstacles.center - target.position, axis=1)
                    obstacles = obstacles.select(d > target.radius_m + cfg.target_exclusion_m)
        except Exception as exc:  # a stage bug must not crash the loop
            errors.append(self._fault("perception", exc))
            obstacles, target, perception_status = Obstacles.empty(), None, "error"
        t1 = time.perf_counter()
        # -- planning
        try:
            # the DS at the robot centre, or at the bounded MPC's point P (§6.6, modulate_at)
            at = planning_state(robot_state, cfg.control)
            plan = self.planner.step(at, obstacles, target, self.goal_xy, t_s)
            plan = self.policy.plan(robot_state, plan, obstacles, target, t_s)
            if not np.all(np.isfinite(plan.xi_dot)):
                raise FloatingPointError("non-finite desired velocity")
        except Exception as exc:
            errors.append(self._fault("planning", exc))
            plan = PlannerOutput(
                xi_dot=np.zeros(2),
                attractor=robot_state.pose[:2]
                if np.all(np.isfinite(robot_state.pose))
                else np.zeros(2),
                status="fallback",
            )
        t2 = time.perf_counter()
        # -- control
        try:
            cmd = self.policy.control(robot_state, plan, obstacles, target, t_s)
        except Exception as exc:
            errors.append(self._fault("control", exc))
            cmd = self._brake(f"controller exception: {exc}")
        t3 = time.perf_counter()
        total_ms = (t3 - t0) * 1e3
        # The step's compute time as judged: perception and planning are not modelled (0 ms), so a
        # modelled step overruns exactly when its controller's modelled solve does.
        judged_ms = total_ms if cfg.deadline_clock == "wall" else cmd.judged_ms
        if judged_ms > cfg.deadline_ms:
            self.fault_counts["deadline"] = self.fault_counts.get("deadline", 0) + 1
        lim = cfg.control.limits
        v, w = lim.clip(cmd.v_mps, cmd.omega_radps)
        if (v, w) != (cmd.v_mps, cmd.omega_radps):
            cmd = dataclasses.replace(cmd, v_mps=v, omega_radps=w)
        cmd = self._blind_guard(
            cmd,
            perception_status,
            t_s,
            cfg.perception_source == "lidar" and sensor_blind(scans, perception_status),
        )
        if errors and cmd.status is CommandStatus.OK:  # a stage failed: say so in the command
            cmd = dataclasses.replace(
                cmd,
                status=CommandStatus.FALLBACK,
                message="; ".join([*errors, cmd.message]).strip("; "),
            )
        self._last_cmd = cmd
        status = (
            cmd.status.value
            if not errors
            else ("brake" if cmd.status is CommandStatus.BRAKE else "fallback")
        )
        fp = fv = None
        if with_field and cfg.field_grid > 0 and POLICIES[cfg.policy].ds_field:
            try:
                g = np.linspace(-cfg.field_half_width_m, cfg.field_half_width_m, cfg.field_grid)
                gx, gy = np.meshgrid(g, g)
                fp = np.column_stack([gx.ravel(), gy.ravel()]) + robot_state.pose[:2]
                fv = self.planner.field(fp, obstacles, plan.attractor, plan.attractor_velocity)
            except Exception as exc:
                errors.append(self._fault("field", exc))
                fp = fv = None
        info = StepInfo(
            timings=StepTimings((t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3, total_ms),
            obstacles=obstacles,
            target=target,
            plan=plan,
            status=status,
            perception_status=perception_status,
            scan_points=scan_points,
            field_points=fp,
            field_vectors=fv,
            errors=tuple(errors),
            raw_obstacles=raw,
            tracks=tracks,
        )
        return cmd, info
