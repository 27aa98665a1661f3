"""The simulated world: Qolo + pedestrians + static obstacles built with MjSpec, stepped headless.

``World`` owns the MuJoCo model and data.  Per control step (20 Hz) the caller sets a command,
``advance()``s the physics (≈500 Hz) and the crowd (models at 20 Hz, bodies interpolated at 100 Hz), and reads scans, the robot's ground
truth and noisy estimate, pedestrians' ground truth and contacts.  Pedestrians are mocap capsule
bodies moved by motion models (sim.pedestrians, sim.crowd); a collision is a metric, not a crash.
"""

from __future__ import annotations

import dataclasses
import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence, Tuple

import mujoco
import numpy as np

from pipeline.types import RobotState, Scan
from sim import constants as C
from sim.config import ObstacleSpec, WorldSpec
from sim.lidar import Lidar, add_rangefinder_ring
from sim.obstacle_geometry import corridor_wall_specs
from sim.obstacle_geometry import static_map as _static_map
from sim.pedestrians import CrowdContext, MotionModel, PedestrianSpec, build_scripted_models
from sim.robot import DiffDrive, footprint_segment

__all__ = [
    "World",
    "Contacts",
    "PedestrianGoals",
    "PedestrianTruth",
    "build_model",
    "ModelBuildError",
    "check_obstacle_names",
    "obstacle_geom_name",
]

log = logging.getLogger(__name__)

_PARK_Z = -20.0  # absent pedestrians are parked below the floor, out of every ray and contact
BLOCK_PENETRATION_M = 0.03  # how deep a kinematic pedestrian may press into the footprint


class ModelBuildError(RuntimeError):
    """The MJCF could not be built or compiled without warnings."""


@dataclass(frozen=True)
class PedestrianTruth:
    """Ground truth of every pedestrian at one instant (rows = pedestrian index)."""

    t_s: float
    positions: np.ndarray  # (P, 2); NaN when absent
    velocities: np.ndarray  # (P, 2)
    radii: np.ndarray  # (P,)
    active: np.ndarray  # (P,) bool
    target_index: int  # -1 when the scenario has no target


@dataclass(frozen=True)
class PedestrianGoals:
    """First goal of every pedestrian (rows = pedestrian index; NaN: no goal)."""

    positions: np.ndarray  # (P, 2)
    tolerance_m: np.ndarray  # (P,) arrival distance
    preferred_speed_mps: np.ndarray  # (P,)


@dataclass(frozen=True)
class Contacts:
    """Robot contacts at one instant: with pedestrians (indices) and static obstacles (indices)."""

    pedestrians: np.ndarray  # (k,) pedestrian indices in contact with the robot
    obstacles: np.ndarray  # (j,) obstacle indices in contact with the robot
    max_force_n: float  # largest normal force among robot contacts


def _ellipse_prism_mesh(a: float, b: float, h: float, n: int = 128) -> np.ndarray:
    """Vertices of an elliptic cylinder (convex) from z = 0 to z = h, n points around."""
    t = 2 * np.pi * np.arange(n) / n
    ring = np.stack([a * np.cos(t), b * np.sin(t)], axis=1)
    bottom = np.hstack([ring, np.zeros((n, 1))])
    top = np.hstack([ring, np.full((n, 1), h)])
    return np.vstack([bottom, top])


def obstacle_geom_name(i: int, ob: ObstacleSpec) -> str:
    """The MuJoCo geom name of obstacle ``i``: its own name, else ``obstacle_<i>``."""
    return ob.name or f"obstacle_{i:03d}"


def check_obstacle_names(obstacles: Sequence[ObstacleSpec]) -> None:
    """``ValueError`` naming the first obstacle whose MuJoCo name is taken (by another obstacle,
    a generated ``pedestrian_<i>`` or ``corridor_wall_<i>`` name, or an element of the robot and scene
    model), which MuJoCo would refuse to compile."""
    base = mujoco.MjSpec.from_file(str(C.SCENE_XML))  # parsed, not compiled: ~1 ms
    taken = {g.name for g in base.geoms} | {m.name for m in base.meshes}
    names = [obstacle_geom_name(i, ob) for i, ob in enumerate(obstacles)]
    for i, name in enumerate(names):
        clash = (
            name in taken
            or name in names[:i]
            or f"{name}_mesh" in taken
            or re.fullmatch(r"pedestrian_\d{3}|corridor_wall_\d+", name) is not None
        )
        if clash:
            raise ValueError(
                f"obstacles[{i}].name: {name!r} is already taken; names must be unique"
            )


def _add_obstacle(spec: mujoco.MjSpec, i: int, ob: ObstacleSpec) -> None:
    wb = spec.worldbody
    name = obstacle_geom_name(i, ob)
    g = wb.add_geom()
    g.name = name
    # Lower than the capsule axis, the capsule's reach shrinks: such an obstacle also meets the
    # low body (assets/qolo.xml).
    low = ob.height_m < C.FOOTPRINT_Z_M
    g.contype = C.OBSTACLE_CONTYPE | (C.LOW_OBSTACLE_CONTYPE if low else 0)
    g.conaffinity = C.OBSTACLE_CONAFFINITY
    g.group = C.LIDAR_VISIBLE_GROUP
    g.material = "obstacle"
    h = ob.height_m
    if ob.shape == "circle":
        g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        g.size = [ob.radius_m, h / 2, 0]
        g.pos = [ob.center[0], ob.center[1], h / 2]
    elif ob.shape == "ellipse":
        mesh = spec.add_mesh()
        mesh.name = f"{name}_mesh"
        mesh.uservert = _ellipse_prism_mesh(ob.semi_axes[0], ob.semi_axes[1], h).ravel().tolist()
        # Keep vertices exactly where given (no recentring or inertia-frame alignment).
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        g.type = mujoco.mjtGeom.mjGEOM_MESH
        g.meshname = mesh.name
        g.pos = [ob.center[0], ob.center[1], 0.0]
        g.alt.type = mujoco.mjtOrientation.mjORIENTATION_EULER
        g.alt.euler = [0.0, 0.0, ob.angle_rad]
    elif ob.shape == "box":
        g.type = mujoco.mjtGeom.mjGEOM_BOX
        g.size = [ob.half_extents[0], ob.half_extents[1], h / 2]
        g.pos = [ob.center[0], ob.center[1], h / 2]
        g.alt.type = mujoco.mjtOrientation.mjORIENTATION_EULER
        g.alt.euler = [0.0, 0.0, ob.angle_rad]
    elif ob.shape == "wall":
        p0, p1 = np.asarray(ob.start, float), np.asarray(ob.end, float)
        mid = 0.5 * (p0 + p1)
        length = float(np.linalg.norm(p1 - p0))
        yaw = float(np.arctan2(*(p1 - p0)[::-1]))
        g.type = mujoco.mjtGeom.mjGEOM_BOX
        g.size = [length / 2, ob.thickness_m / 2, h / 2]
        g.pos = [mid[0], mid[1], h / 2]
        g.alt.type = mujoco.mjtOrientation.mjORIENTATION_EULER
        g.alt.euler = [0.0, 0.0, yaw]


def _add_pedestrian(
    spec: mujoco.MjSpec, i: int, radius: float, height: float, target: bool, collides: bool = True
) -> None:
    body = spec.worldbody.add_body()
    body.name = f"pedestrian_{i:03d}"
    body.mocap = True
    body.pos = [1000.0 + 3.0 * i, 1000.0, _PARK_Z]
    g = body.add_geom()
    g.name = f"pedestrian_{i:03d}"
    g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    half = max(height / 2 - radius, 0.01)
    g.size = [radius, half, 0]
    g.pos = [0, 0, 0]
    g.contype = C.PEDESTRIAN_CONTYPE if collides else 0
    g.conaffinity = C.PEDESTRIAN_CONAFFINITY if collides else 0
    # A pedestrian is a kinematic (mocap) body: it cannot be pushed back, so a stiff contact turns
    # any overlap into 1e5-1e6 N and tips Qolo over.  Soft, frictionless contacts (priority over
    # the footprint's friction) push like a person does: forces of a few hundred newtons.
    g.condim = 1
    g.priority = 2
    g.solref = [C.PEDESTRIAN_SOLREF_TIMECONST_S, 1.0]
    g.solimp = [0.5, 0.95, 0.1, 0.5, 2.0]
    g.group = C.LIDAR_VISIBLE_GROUP
    g.material = "target" if target else "pedestrian"


def _scene_extent(spec: WorldSpec, starts: np.ndarray) -> Tuple[np.ndarray, float]:
    pts = [np.asarray(spec.robot.start[:2], float)[None]]
    if len(starts):
        pts.append(starts[np.all(np.isfinite(starts), axis=1)])
    for ob in spec.obstacles:
        pts.append(
            np.array([ob.center, ob.start, ob.end], float)
            if ob.shape == "wall"
            else np.array([ob.center], float)
        )
    p = np.vstack(pts)
    lo, hi = p.min(axis=0) - 2.0, p.max(axis=0) + 2.0
    return 0.5 * (lo + hi), float(max(hi - lo))


def build_model(
    spec: WorldSpec,
    radii: np.ndarray,
    heights: np.ndarray,
    target_index: int,
    starts: np.ndarray,
    collides: Optional[np.ndarray] = None,
) -> mujoco.MjModel:
    """Compile the scene for ``spec`` with ``len(radii)`` pedestrians; refuse compile warnings."""
    ms = mujoco.MjSpec.from_file(str(C.SCENE_XML))
    ms.option.timestep = spec.physics.timestep_s
    ms.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{spec.physics.integrator.upper()}")
    base = ms.body(C.BASE_BODY)
    base.mass = float(base.mass) + (spec.robot.mass_kg - 53.0)
    q = spec.robot.start
    base.pos = [q[0], q[1], 0.0]
    base.quat = [np.cos(q[2] / 2), 0.0, 0.0, np.sin(q[2] / 2)]
    for i, ob in enumerate(spec.obstacles):
        _add_obstacle(ms, i, ob)
    for i, r in enumerate(radii):
        _add_pedestrian(
            ms,
            i,
            float(r),
            float(heights[i]),
            i == target_index,
            True if collides is None else bool(collides[i]),
        )
    if spec.lidar.backend == "rangefinder":
        add_rangefinder_ring(ms, spec.lidar)
    centre, extent = _scene_extent(spec, starts)
    cam = ms.camera(C.TOP_CAMERA)
    fovy = 60.0
    cam.pos = [centre[0], centre[1], 0.5 * extent / np.tan(np.deg2rad(fovy / 2)) + 1.0]
    try:
        model = ms.compile()
    except Exception as exc:  # MuJoCo raises ValueError with its own message
        raise ModelBuildError(f"MuJoCo could not compile the scene: {exc}") from exc
    return model


class World:
    """One seeded simulated episode."""

    def __init__(self, spec: WorldSpec, rng: np.random.Generator) -> None:
        walls = corridor_wall_specs(spec.crowd)
        if walls:
            spec = dataclasses.replace(spec, obstacles=tuple(spec.obstacles) + walls)
        self.spec = spec
        self.rng = rng
        scripted: Sequence[PedestrianSpec] = spec.pedestrians
        self.models: List[MotionModel] = build_scripted_models(scripted, offset=0)
        radii = [p.radius_m for p in scripted]
        heights = [p.height_m for p in scripted]
        target = [i for i, p in enumerate(scripted) if p.is_target]
        if len(target) > 1:
            raise ValueError("pedestrians: at most one pedestrian may have is_target = true")
        self.target_index = target[0] if target else -1
        if spec.crowd is not None:
            from sim.crowd import build_crowd  # reactive crowds / replay (numpy only)

            data_dir = (
                Path(spec.data_dir) if spec.data_dir else None
            )  # None: the shipped ETH/UCY files
            crowd_model, crowd_radii = build_crowd(spec.crowd, len(radii), rng, data_dir)
            self.models.append(crowd_model)
            radii.extend(float(r) for r in crowd_radii)
            heights.extend([1.7] * len(crowd_radii))
        self.n_peds = len(radii)
        # Class of each pedestrian (for per-class metrics): target, scripted, or the crowd model.
        classes = ["target" if p.is_target else "scripted" for p in scripted]
        classes += [str(spec.crowd.model)] * (len(radii) - len(scripted)) if spec.crowd else []
        self.pedestrian_classes = tuple(classes)
        self.radii = np.asarray(radii, dtype=float).reshape(-1)
        self._heights = np.asarray(heights, dtype=float).reshape(-1)
        self._pos = np.full((self.n_peds, 2), np.nan)
        self._vel = np.zeros((self.n_peds, 2))
        for m in self.models:
            self._pos[m.indices] = m.initial_positions()
        collides = [p.collides for p in scripted] + [True] * (self.n_peds - len(scripted))
        self.model = build_model(
            spec,
            self.radii,
            self._heights,
            self.target_index,
            self._pos,
            np.asarray(collides, dtype=bool),
        )
        self.data = mujoco.MjData(self.model)
        self.drive = DiffDrive(self.model, spec.robot, spec.noise)
        self.lidar = Lidar(self.model, spec.lidar)
        m = self.model
        self._mocap = np.array(
            [m.body_mocapid[m.body(f"pedestrian_{i:03d}").id] for i in range(self.n_peds)],
            dtype=np.int64,
        )
        # Vectorised contact classification: geom id -> pedestrian / obstacle index.
        self._geom_ped = np.full(m.ngeom, -1, dtype=np.int64)
        self._geom_obs = np.full(m.ngeom, -1, dtype=np.int64)
        for i in range(self.n_peds):
            self._geom_ped[m.geom(f"pedestrian_{i:03d}").id] = i
        for i, ob in enumerate(spec.obstacles):
            self._geom_obs[m.geom(obstacle_geom_name(i, ob)).id] = i
        # Robot geoms that touch the world apart from the floor: the footprint capsule and the low
        # body under it (wheels and castors touch only the floor; the low body encloses them).
        self._footprint_id = m.geom(C.FOOTPRINT_GEOM).id
        self._low_body_ids = tuple(m.geom(g).id for g in C.LOW_BODY_GEOMS)
        self._robot_geom = np.zeros(m.ngeom, dtype=bool)
        self._robot_geom[[self._footprint_id, *self._low_body_ids]] = True
        self._obstacle_geom_ids = np.array(
            [m.geom(obstacle_geom_name(i, ob)).id for i, ob in enumerate(spec.obstacles)],
            dtype=np.int64,
        )
        # The obstacles the low body meets (_add_obstacle: those lower than the capsule axis).
        self._obstacle_is_low = (
            m.geom_contype[self._obstacle_geom_ids] & C.LOW_OBSTACLE_CONTYPE
        ) != 0
        self._walls, self._circles = _static_map(spec.obstacles)
        self._force = np.zeros(6)
        self.reset()

    # ------------------------------------------------------------------ episode control
    def reset(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.drive.reset()
        for mdl in self.models:
            mdl.reset(self.rng)
        self._pos = np.full((self.n_peds, 2), np.nan)
        self._vel = np.zeros((self.n_peds, 2))
        for mdl in self.models:
            self._pos[mdl.indices] = mdl.initial_positions()
        self._write_mocap()
        mujoco.mj_forward(self.model, self.data)

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def set_command(self, v_mps: float, omega_radps: float) -> None:
        self.drive.set_command(v_mps, omega_radps, self.rng)

    def advance(self, duration_s: Optional[float] = None) -> None:
        """Step physics and crowd for one control period (or ``duration_s``)."""
        ph = self.spec.physics
        n_crowd = (
            ph.crowd_steps_per_control_step
            if duration_s is None
            else max(1, int(round(duration_s / ph.crowd_dt_s)))
        )
        k = ph.physics_steps_per_drive_step
        n_drive = ph.drive_steps_per_crowd_step
        dt_d = k * ph.timestep_s
        interp = n_drive > 1 and self.n_peds
        for _ in range(n_crowd):
            before = self._pos.copy()
            self._step_crowd(n_drive * dt_d)
            after = self._pos
            if interp:
                # Bodies move smoothly between crowd-model steps (linear interpolation), all
                # intermediate frames at once: frame j at fraction (j + 1) / n_drive.
                both = (np.isfinite(before).all(axis=1) & np.isfinite(after).all(axis=1))[:, None]
                f = self._interp_fractions(n_drive)
                frames = np.where(both, before + f * (after - before), after)
            for j in range(n_drive):
                if interp:
                    self._write_mocap(frames[j])
                self.drive.update(self.data, dt_d)
                mujoco.mj_step(self.model, self.data, nstep=k)
        if not np.all(np.isfinite(self.data.qpos)):
            raise FloatingPointError("MuJoCo state became non-finite")

    def advance_crowd(self, duration_s: Optional[float] = None) -> None:
        """Step the pedestrians alone for one control period (or ``duration_s``), as if the robot
        were not there: every model is told the robot is invisible, nobody is blocked at its
        footprint, the physics is not stepped (the clock is).  The counterfactual crowd."""
        ph = self.spec.physics
        n_crowd = (
            ph.crowd_steps_per_control_step
            if duration_s is None
            else max(1, int(round(duration_s / ph.crowd_dt_s)))
        )
        n_physics = ph.drive_steps_per_crowd_step * ph.physics_steps_per_drive_step
        for _ in range(n_crowd):
            self._step_crowd(n_physics * ph.timestep_s, robot_present=False)
            for _ in range(n_physics):  # the clock as mj_step advances it, addition by addition
                self.data.time += self.model.opt.timestep

    def _interp_fractions(self, n_drive: int) -> np.ndarray:
        """(n_drive, 1, 1) fractions (j + 1) / n_drive of the crowd step, made once."""
        cached = self.__dict__.get("_fractions")
        if cached is None or cached.shape[0] != n_drive:
            cached = self._fractions = np.array([(j + 1) / n_drive for j in range(n_drive)])[
                :, None, None
            ]
        return cached

    # ------------------------------------------------------------------ pedestrians
    def _step_crowd(self, dt_s: float, robot_present: bool = True) -> None:
        if not self.models:
            return
        st = self.drive.state(self.data)
        vel_world = st.twist[0] * np.array([np.cos(st.pose[2]), np.sin(st.pose[2])])
        ctx = CrowdContext(
            t_s=self.time_s,
            dt_s=dt_s,
            positions=self._pos.copy(),
            velocities=self._vel.copy(),
            radii=self.radii,
            robot_pose=st.pose,
            robot_velocity=vel_world,
            robot_segment=footprint_segment(st.pose),
            robot_radius_m=C.FOOTPRINT_RADIUS_M,
            robot_visible=robot_present
            and (self.spec.crowd is None or bool(self.spec.crowd.robot_visible)),
            walls=self._walls,
            circles=self._circles,
        )
        before = self._pos.copy()
        for mdl in self.models:
            p, v = mdl.step(ctx)
            self._pos[mdl.indices] = p
            self._vel[mdl.indices] = np.where(np.isfinite(v), v, 0.0)
        if robot_present:
            self._block_at_robot(before, ctx.robot_segment)
        self._write_mocap()

    def _block_at_robot(self, before: np.ndarray, segment: np.ndarray) -> None:
        """Kinematic bodies cannot walk through Qolo: a pedestrian whose step would push deeper
        than ``BLOCK_PENETRATION_M`` into the footprint stays where it was (velocity 0).

        Mocap bodies are not pushed back by contacts, so without this a scripted walker (or a crowd
        that ignores the robot) drives into the footprint with unbounded force and tips Qolo over.
        The contact still happens and is counted; moving out of an overlap is always allowed.
        """
        if self.n_peds == 0:
            return
        a, b = segment[0], segment[1]
        ab = b - a
        denom = max(float(ab @ ab), 1e-12)

        def depth(p):
            t = np.minimum(np.maximum(((p - a) @ ab) / denom, 0.0), 1.0)
            q = p - (a + t[:, None] * ab)
            d = np.sqrt(q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1])
            return C.FOOTPRINT_RADIUS_M + self.radii - d  # > 0: overlap

        ok = np.isfinite(self._pos).all(axis=1) & np.isfinite(before).all(axis=1)
        if not ok.any():
            return
        new_depth = np.where(ok, depth(np.where(ok[:, None], self._pos, 0.0)), -np.inf)
        deep = ok & (new_depth > BLOCK_PENETRATION_M)
        if not deep.any():  # nobody presses into the footprint: the old depths do not matter
            return
        old_depth = np.where(ok, depth(np.where(ok[:, None], before, 0.0)), -np.inf)
        blocked = deep & (new_depth > old_depth)
        if blocked.any():
            self._pos[blocked] = before[blocked]
            self._vel[blocked] = 0.0

    def _write_mocap(self, pos: Optional[np.ndarray] = None) -> None:
        if self.n_peds == 0:
            return
        pos = self._pos if pos is None else pos
        active = np.isfinite(pos).all(axis=1)
        cache = self.__dict__.get("_mocap_cache")
        if cache is None:  # parking spots and body heights are fixed for the world's lifetime
            park = np.empty((self.n_peds, 3))
            park[:, 0] = 1000.0 + 3.0 * np.arange(self.n_peds)
            park[:, 1] = 1000.0
            park[:, 2] = _PARK_Z
            cache = self._mocap_cache = (park, self._heights / 2)
        park, half_h = cache
        if active.all():
            mp = np.empty((self.n_peds, 3))
            mp[:, :2] = pos
            mp[:, 2] = half_h
        else:
            mp = park.copy()
            mp[active, :2] = pos[active]
            mp[active, 2] = half_h[active]
        self.data.mocap_pos[self._mocap] = mp

    def pedestrians(self) -> PedestrianTruth:
        active = np.all(np.isfinite(self._pos), axis=1)
        return PedestrianTruth(
            t_s=self.time_s,
            positions=self._pos.copy(),
            velocities=np.where(active[:, None], self._vel, 0.0),
            radii=self.radii.copy(),
            active=active,
            target_index=self.target_index,
        )

    def pedestrian_goals(self) -> PedestrianGoals:
        """The first goal of every goal-seeking crowd pedestrian (NaN for scripted and replayed
        people, who have none), with its arrival tolerance and preferred speed."""
        from sim.crowd.goal_seeking import GoalSeekingCrowd

        goals = np.full((self.n_peds, 2), np.nan)
        tol = np.full(self.n_peds, np.nan)
        speed = np.full(self.n_peds, np.nan)
        for mdl in self.models:
            if isinstance(mdl, GoalSeekingCrowd):
                goals[mdl.indices] = mdl.initial_goals
                tol[mdl.indices] = mdl.config.goal_tolerance_m
                speed[mdl.indices] = mdl.preferred_speeds_mps
        return PedestrianGoals(goals, tol, speed)

    # ------------------------------------------------------------------ sensing
    def robot_truth(self) -> RobotState:
        return self.drive.state(self.data)

    def robot_estimate(self, truth: Optional[RobotState] = None) -> RobotState:
        """The pose estimate the pipeline sees: truth + N(0, σ) noise (thesis ch. 6)."""
        truth = truth or self.robot_truth()
        n = self.spec.noise
        pose = np.asarray(truth.pose, float).copy()
        twist = np.asarray(truth.twist, float).copy()
        if any(n.pose_std):
            pose += self.rng.normal(0.0, 1.0, 3) * np.asarray(n.pose_std)
        if any(n.twist_std):
            twist += self.rng.normal(0.0, 1.0, 2) * np.asarray(n.twist_std)
        return RobotState(t_s=truth.t_s, pose=pose, twist=twist)

    def scans(self, estimate: Optional[RobotState] = None) -> Tuple[Scan, ...]:
        return self.lidar.scans(self.data, self.rng, estimate or self.robot_truth())

    # ------------------------------------------------------------------ contacts
    def contacts(self) -> Contacts:
        d = self.data
        n = d.ncon
        if n == 0:
            return Contacts(np.zeros(0, np.int64), np.zeros(0, np.int64), 0.0)
        g1 = d.contact.geom1[:n]
        g2 = d.contact.geom2[:n]
        robot = self._robot_geom[g1] | self._robot_geom[g2]
        if not robot.any():
            return Contacts(np.zeros(0, np.int64), np.zeros(0, np.int64), 0.0)
        idx = np.nonzero(robot)[0]
        other = np.where(self._robot_geom[g1[idx]], g2[idx], g1[idx])
        peds = self._geom_ped[other]
        obs = self._geom_obs[other]
        fmax = 0.0
        for ci in idx:
            mujoco.mj_contactForce(self.model, d, int(ci), self._force)
            fmax = max(fmax, abs(float(self._force[0])))
        return Contacts(np.unique(peds[peds >= 0]), np.unique(obs[obs >= 0]), fmax)

    def obstacle_clearance(self) -> float:
        """Surface distance (m) from the robot (footprint capsule and, for obstacles lower than the
        capsule axis, the low body under it) to the nearest static obstacle; < 0 in contact.

        ``mj_geomDistance`` returns its ``distmax`` argument for pairs farther apart than that;
        each pair's ``distmax`` is the gap between the geoms' centres plus both bounding radii
        (``geom_rbound``), an upper bound of their surface distance, so the true distance is
        returned however far the obstacle is.
        """
        best = np.inf
        fromto = np.zeros(6)
        m, d = self.model, self.data
        everything = (self._footprint_id, *self._low_body_ids)
        for gid, low in zip(self._obstacle_geom_ids, self._obstacle_is_low):
            for rid in everything if low else everything[:1]:
                gap = float(np.linalg.norm(d.geom_xpos[gid] - d.geom_xpos[rid]))
                distmax = gap + float(m.geom_rbound[gid] + m.geom_rbound[rid]) + 1.0
                dist = mujoco.mj_geomDistance(m, d, rid, int(gid), distmax, fromto)
                best = min(best, float(dist))
        return best
