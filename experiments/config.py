"""Scenario files: TOML → the frozen ``ScenarioConfig`` tree, built and validated completely on load.

A scenario file holds only what differs from the defaults beside the code.  Top-level keys:
``name``, ``description``, ``duration_s``, ``seed``, tables ``[robot]``, ``[target]``, ``[goal]``,
``[[pedestrians]]``, ``[[obstacles]]``, ``[crowd]``, ``[pipeline]`` (``pipeline.stack.StackConfig``),
``[sim]`` (``physics``, ``lidar``, ``noise``, ``people_detector``), ``[faults]``, ``[render]`` and
``[metrics]``, and ``variant`` (:data:`VARIANTS`: "thesis" applies :data:`THESIS_VARIANT` on top
of the file, explicit ``--set``s still winning).  One walker (:mod:`experiments.schema`)
converts every table by its dataclass; unknown keys, wrong types, non-finite and out-of-range values raise ``ScenarioError`` naming the
file and the dotted key.  ``to_toml(scenario)`` writes the resolved tree (every default filled in;
a run folder's ``config.toml``), which loads back to an equal tree.

The robot's limits, the control period and the step deadline are defined once, in ``[robot]``,
``sim.physics.control_dt_s`` and ``pipeline.deadline_ms``; the controllers' copies are derived
from them when the tree is built (:func:`derive_pipeline`).
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Dict, Iterable, Mapping, Optional, Tuple

from experiments.faults import FaultsConfig
from experiments.schema import (
    ScenarioError,
    apply_override,
    check_document,
    dumps_toml,
    parse_dataclass,
    read_toml,
    resolve_named_file,
    shipped_files,
    to_table,
)
from pipeline.stack import StackConfig
from pipeline.types import QOLO_FOOTPRINT, WORLD_RANGE
from sim.config import (
    LidarConfig,
    NoiseConfig,
    ObstacleSpec,
    PhysicsConfig,
    RobotSpec,
    WorldSpec,
)
from sim.constants import SAFE_NAME, SAFE_NAME_RULE
from sim.crowd.replay import dataset_path, load_trajectories
from sim.crowd.spawn import MAX_CROWD_PEOPLE, CrowdSpec, crowd_count
from sim.pedestrians import PedestrianSpec
from sim.people_detector import PeopleDetectorConfig
from sim.render_config import RenderConfig

__all__ = [
    "ScenarioConfig",
    "GoalSpec",
    "MetricsConfig",
    "SimSection",
    "load_scenario",
    "parse_scenario",
    "scenario_dir",
    "list_scenarios",
    "resolve_scenario",
    "with_overrides",
    "derive_pipeline",
    "to_toml",
    "ScenarioError",
    "THESIS_VARIANT",
    "VARIANTS",
]

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"


def scenario_dir() -> Path:
    return SCENARIO_DIR


#: The top-level ``variant`` values: "default" runs the scenario as written; "thesis" runs the
#: thesis's algorithm as written (:data:`THESIS_VARIANT`).
VARIANTS = ("default", "thesis")

#: Where our default departs from the thesis's algorithm as written, with the thesis's value
#: (docs/thesis.md, "The thesis's algorithm as written"): ch. 8 planned around the detected
#: obstacles as if they stood still (Eq. 5.13 with u = 0); the nMPC costs (Eq. 6.44, 6.48) have
#: no direction-of-travel rule and no acceleration weight; ch. 6 ran with input noise uniform
#: ±5 % of the limits and pose noise N(0, (0.03 m, 0.03 m, 0.04 rad)) (§6.2.1, §6.5.1).
THESIS_VARIANT: Mapping[str, Any] = MappingProxyType({
    "pipeline.planning.use_obstacle_velocities": False,
    "pipeline.control.nmpc_velocity.travel_direction": False,
    "pipeline.control.nmpc_position.travel_direction": False,
    "pipeline.control.nmpc_velocity.accel_weight": 0.0,
    "pipeline.control.nmpc_position.accel_weight": 0.0,
    "sim.noise.input_frac": 0.05,
    "sim.noise.pose_std": (0.03, 0.03, 0.04),
})


def _apply_variant(doc: Dict[str, Any], set_keys: Iterable[str], where: str) -> None:
    """Apply the document's ``variant`` to ``doc`` (after its ``--set``s, which name
    ``set_keys``): "thesis" writes :data:`THESIS_VARIANT` over the document except the keys
    explicitly set, which are recorded in ``variant_kept`` so that the resolved tree (a run's
    ``config.toml``) loads back to the same values."""
    variant = doc.get("variant", "default")
    if variant != "thesis":  # "default" changes nothing; a bad value is the schema's to name
        return
    kept = doc.get("variant_kept", [])
    if not isinstance(kept, (list, tuple)) or not all(
            isinstance(k, str) and k in THESIS_VARIANT for k in kept):
        raise ScenarioError(f"{where}: variant_kept: expected keys of the thesis variant "
                            f"({', '.join(THESIS_VARIANT)}), got {kept!r}")
    keep = set(kept) | (set(set_keys) & set(THESIS_VARIANT))
    for key, value in THESIS_VARIANT.items():
        if key not in keep:
            apply_override(doc, key, list(value) if isinstance(value, tuple) else value, where)
    if keep:
        doc["variant_kept"] = sorted(keep)


@dataclass(frozen=True)
class GoalSpec:
    """A fixed goal: reached when the robot centre is within ``tolerance_m`` of ``position``."""

    position: Tuple[float, float] = field(default=(0.0, 0.0), metadata={
        "range": WORLD_RANGE, "doc": "goal x, y (m)"})
    tolerance_m: float = field(default=0.3, metadata={
        "range": "(0, 100]", "doc": "reached within this distance of the robot centre (m)"})


@dataclass(frozen=True)
class MetricsConfig:
    """Thresholds of the metrics (documented in docs/metrics.md).

    Following: the error is the distance between the robot and the desired following point
    (the target's position offset by ``follow_offset_m`` to its side); ``band_m`` is the
    half-width of the following band; ``discomfort_m`` the surface distance of discomfort.
    At-fault contacts, proxemic zones and the counterfactual crowd: ``experiments.social_metrics``
    and ``experiments.counterfactual``.
    """

    follow_offset_m: float = field(default=1.0, metadata={
        "range": "[0, 10]", "doc": "distance of the following point from the target (m)"})
    follow_side: str = field(default="left", metadata={
        "choices": ("left", "right", "behind"), "doc": "side of the target to follow on"})
    band_m: float = field(default=0.75, metadata={
        "range": "(0, 100]", "doc": "half-width of the following band (m)"})
    discomfort_m: float = field(default=0.2, metadata={
        "range": "[0, 5]", "doc": "surface distance counted as discomfort (m)"})
    at_fault_speed_mps: float = field(default=0.1, metadata={
        "range": "[0, 10]",
        "doc": "robot speed toward a person at contact onset above which the robot is at fault (m/s)"})
    intimate_zone_m: float = field(default=0.45, metadata={
        "range": "(0, 10]", "doc": "intimate zone: surface distance robot to person (m, Hall)"})
    personal_zone_m: float = field(default=1.2, metadata={
        "range": "(0, 10]", "doc": "personal zone: surface distance robot to person (m, Hall)"})
    counterfactual: bool = field(default=False, metadata={
        "doc": "re-simulate the crowd without the robot and report the robot's impact on it"})
    path_changed_m: float = field(default=0.1, metadata={
        "used_when": ("counterfactual", (True,)), "range": "(0, 10]",
        "doc": "a pedestrian's path changed: deviation from its counterfactual path above this (m)"})
    min_seen_share: float = field(default=0.5, metadata={
        "range": "[0, 1]", "doc": "following success needs the target present, and reported "
                                  "visible by perception, on at least this share of the steps"})
    # 0.2: the shipped following scenarios that keep up with their target spend 0.21 (ch. 8
    # Test 2, seed 2, catching up late) to 0.82 (ch. 6) of their steps in the band; robots that
    # trail it (the DS capped at its top speed, or slowed by faults) 0 to 0.15.
    min_band_share: float = field(default=0.2, metadata={
        "range": "[0, 1]", "doc": "following success needs the following error within band_m on "
                                  "at least this share of the steps (target.band_share)"})
    max_fallback_share: float = field(default=0.5, metadata={
        "range": "[0, 1)", "doc": "success needs at most this share of fallback or brake commands "
                                  "(control.fallback_share): the controller's own commands drove"})
    min_path_m: float = field(default=0.05, metadata={
        "range": "[0, 10]", "doc": "success needs the robot to travel at least this far (m) when "
                                   "standing at its start would not have done the task"})

    def __post_init__(self) -> None:
        if self.follow_side not in ("left", "right", "behind"):
            raise ValueError("metrics.follow_side: must be 'left', 'right' or 'behind'")
        if self.band_m <= 0:
            raise ValueError("metrics.band_m: must be > 0 m")
        if not self.intimate_zone_m < self.personal_zone_m:
            raise ValueError("metrics.intimate_zone_m: must be < metrics.personal_zone_m")


@dataclass(frozen=True)
class SimSection:
    """The simulator's settings: physics stepping, LIDARs, noise, the people detector."""

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    people_detector: PeopleDetectorConfig = field(default_factory=PeopleDetectorConfig)


def derive_pipeline(pipeline: StackConfig, robot: RobotSpec, physics: PhysicsConfig) -> StackConfig:
    """The pipeline with the robot's limits, the control period and the deadline filled in.

    The controllers' limits are ``robot.limits()``, their period
    ``sim.physics.control_dt_s``, the solver deadline ``pipeline.deadline_ms`` and what it is judged
    on (``pipeline.deadline_clock``, ``pipeline.model_solve_ms``): one definition each, whatever
    the pipeline's standalone defaults are.
    """
    lim = robot.limits()
    dt = physics.control_dt_s
    control = dataclasses.replace(pipeline.control, limits=lim, dt_s=dt,
                                  deadline_ms=pipeline.deadline_ms,
                                  deadline_clock=pipeline.deadline_clock,
                                  model_solve_ms=pipeline.model_solve_ms)
    return dataclasses.replace(pipeline, control=control)


@dataclass(frozen=True)
class ScenarioConfig:
    """One scenario, fully resolved (the pipeline's derived values filled in on construction)."""

    name: str = field(metadata={
        "pattern": SAFE_NAME, "pattern_doc": SAFE_NAME_RULE,
        "doc": "scenario name (default: the file stem); names runs/<name>/"})
    description: str = field(default="", metadata={"doc": "one line shown by `qolo scenarios`"})
    duration_s: float = field(default=30.0, metadata={"range": "(0, 86400]",
                                                      "doc": "simulated time (s)"})
    seed: int = field(default=0, metadata={"range": "[0, inf)", "doc": "episode seed"})
    variant: str = field(default="default", metadata={
        "choices": VARIANTS,
        "doc": "default: the scenario as written; thesis: the thesis's algorithm as written "
               "(static obstacles to the planner, no direction-of-travel rule, no acceleration "
               "weight, the ch. 6 noise; experiments.config.THESIS_VARIANT, docs/thesis.md) "
               "applied over the file, explicit --set keys winning"})
    variant_kept: Tuple[str, ...] = field(default=(), metadata={
        "used_when": ("variant", ("thesis",)),
        "doc": "keys of the thesis variant set explicitly (--set) and kept at their own value; "
               "filled in on load so that a run's config.toml loads back the same"})
    robot: RobotSpec = field(default_factory=RobotSpec)
    target: Optional[PedestrianSpec] = None
    goal: Optional[GoalSpec] = None
    pedestrians: Tuple[PedestrianSpec, ...] = ()
    obstacles: Tuple[ObstacleSpec, ...] = ()
    crowd: Optional[CrowdSpec] = None
    pipeline: StackConfig = field(default_factory=StackConfig)
    sim: SimSection = field(default_factory=SimSection)
    render: RenderConfig = field(default_factory=RenderConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    faults: FaultsConfig = field(default_factory=FaultsConfig, metadata={
        "doc": "fault injection: one [faults.<kind>] table (or array of tables) per kind: "
               "lidar_dropout, nan_ranges, range_spikes, timestamp_jitter, frozen_scan, "
               "false_positives, missed_target, pose_jump, solver, deadline_overrun, "
               "stage_exception (docs/robustness.md)"})
    source: str = field(default="<memory>", compare=False, metadata={"internal": True})

    def __post_init__(self) -> None:
        object.__setattr__(self, "pipeline",
                           derive_pipeline(self.pipeline, self.robot, self.sim.physics))
        if self.target is not None and not self.target.is_target:  # the [target] table is it
            object.__setattr__(self, "target", dataclasses.replace(self.target, is_target=True))

    def world_spec(self) -> WorldSpec:
        peds = list(self.pedestrians)
        if self.target is not None:
            peds.insert(0, self.target)
        return WorldSpec(
            robot=self.robot,
            physics=self.sim.physics,
            lidar=self.sim.lidar,
            noise=self.sim.noise,
            pedestrians=tuple(peds),
            obstacles=self.obstacles,
            crowd=self.crowd,
        )


#: Fault kinds that act on the controller's fault-injection hooks (the go-to-goal baseline has none).
_CONTROLLER_FAULTS = ("solver", "deadline_overrun")


def _check_people(n_explicit: int, n_crowd: int, source: str) -> None:
    """At most :data:`sim.crowd.spawn.MAX_CROWD_PEOPLE` people in one world: each is a MuJoCo
    body, and a few thousand exhaust MuJoCo's arena (``mj_stackAlloc: out of memory``)."""
    if n_explicit + n_crowd > MAX_CROWD_PEOPLE:
        crowd = f" and {n_crowd} of [crowd]" if n_crowd else ""
        raise ScenarioError(f"{source}: pedestrians: {n_explicit} people ([target] and "
                            f"[[pedestrians]]){crowd}; at most {MAX_CROWD_PEOPLE} in one world")


def _check_start(sc: ScenarioConfig, source: str) -> None:
    """The robot's footprint at ``robot.start`` overlaps no obstacle and no colliding person
    (unless ``robot.allow_start_in_contact``): MuJoCo would resolve the overlap in its first
    step with a contact force of kilonewtons and eject the robot metres away."""
    if sc.robot.allow_start_in_contact:
        return
    from sim.obstacle_geometry import capsule_overlap, corridor_wall_specs

    segment = QOLO_FOOTPRINT.segment(sc.robot.start)
    radius = QOLO_FOOTPRINT.radius_m
    bodies = [(f"obstacles[{i}]", ob) for i, ob in enumerate(sc.obstacles)]
    bodies += [(f"crowd corridor wall {i}", ob)
               for i, ob in enumerate(corridor_wall_specs(sc.crowd))]
    people = [(f"pedestrians[{i}]", p) for i, p in enumerate(sc.pedestrians)]
    if sc.target is not None:
        people.insert(0, ("target", sc.target))
    for label, p in people:
        if p.collides:  # a contact-free body overlaps nothing
            bodies.append((label, ObstacleSpec(shape="circle", center=p.start,
                                               radius_m=p.radius_m)))
    for label, ob in bodies:
        depth = capsule_overlap(segment, radius, ob)
        if depth > 0.0:
            name = f" {ob.name!r}" if ob.name else ""
            kind = "a person" if label.startswith(("pedestrians", "target")) else ob.shape
            raise ScenarioError(
                f"{source}: robot.start: the robot's footprint at {tuple(sc.robot.start)} is inside "
                f"{label}{name} ({kind}, {depth:.3f} m deep); move one of them, or set "
                "robot.allow_start_in_contact = true to start in contact on purpose")


def _check_scenario(sc: ScenarioConfig, source: str) -> None:
    """Checks across tables (each table validated itself already)."""
    n_crowd = 0
    if sc.crowd is not None:
        n_crowd = (crowd_count(sc.crowd) if sc.crowd.model != "replay"
                   else sc.crowd.max_pedestrians or 0)
    _check_people(len(sc.pedestrians) + (sc.target is not None), n_crowd, source)
    if sc.goal is None and sc.target is None:
        raise ScenarioError(f"{source}: goal: a scenario needs a [goal] or a [target] table")
    marked = [i for i, p in enumerate(sc.pedestrians) if p.is_target]
    if marked and sc.target is not None:
        raise ScenarioError(f"{source}: pedestrians[{marked[0]}].is_target: the [target] table "
                            "already names the person to follow; set is_target only without it")
    if len(marked) > 1:
        raise ScenarioError(f"{source}: pedestrians[{marked[1]}].is_target: at most one pedestrian "
                            f"may be the target (pedestrians[{marked[0]}] is already)")
    if sc.crowd is not None and sc.crowd.model == "replay":  # a missing data file is bad input
        try:
            rows = load_trajectories(dataset_path(sc.crowd.dataset))
        except (ValueError, OSError) as exc:  # not shipped, unreadable or malformed
            raise ScenarioError(f"{source}: crowd.dataset: {exc}") from None
        rp = sc.crowd.replace_pedestrian
        if rp is not None and not (rows[:, 1].astype(int) == rp).any():
            raise ScenarioError(f"{source}: crowd.replace_pedestrian: expected a person id of "
                                f"{sc.crowd.dataset} (ids {int(rows[:, 1].min())}-"
                                f"{int(rows[:, 1].max())}), got {rp}")
    if sc.obstacles:
        from sim.world import check_obstacle_names  # MuJoCo: only when there are obstacles

        try:
            check_obstacle_names(sc.world_spec().obstacles)
        except ValueError as exc:
            raise ScenarioError(f"{source}: {exc}") from None
    if sc.pipeline.control.controller == "go_to_goal":
        bad = sorted(set(sc.faults.kinds()) & set(_CONTROLLER_FAULTS))
        if bad:
            raise ScenarioError(f"{source}: faults.{bad[0]}: needs an MPC or feedback controller "
                                "(pipeline.control.controller = 'go_to_goal' has no fault-injection hooks)")
    _check_start(sc, source)


def parse_scenario(data: Dict[str, Any], source: str,
                   set_keys: Iterable[str] = ()) -> ScenarioConfig:
    """Validate a parsed TOML document and build the whole scenario tree; its ``variant`` is
    applied first, the dotted ``set_keys`` (explicit ``--set``s already in ``data``) winning."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: expected a TOML document")
    check_document(data, source)  # bounded depth and key length, whoever built the document
    # the thesis variant writes into nested tables: never into the caller's document
    data = copy.deepcopy(data) if data.get("variant") == "thesis" else dict(data)
    _apply_variant(data, set_keys, source)
    data.setdefault("name", Path(source).stem)
    peds = data.get("pedestrians")
    if isinstance(peds, list):  # before converting thousands of tables
        _check_people(len(peds), 0, source)
    tgt = data.get("target")
    if isinstance(tgt, dict) and tgt.get("is_target") is False:
        raise ScenarioError(f"{source}: target.is_target: the [target] table is the person to "
                            "follow; is_target is true there (false is only for [[pedestrians]])")
    sc = parse_dataclass(ScenarioConfig, data, "", source, {"source": source})
    _check_scenario(sc, source)
    return sc


def load_scenario(path: Path, overrides: Iterable[Tuple[str, Any]] = ()) -> ScenarioConfig:
    """Read and validate a scenario file, with dotted-key ``overrides`` applied first (``--set``);
    every problem is a ``ScenarioError``."""
    data = read_toml(path, "scenario")
    overrides = list(overrides)
    for key, value in overrides:
        apply_override(data, key, value, f"{path} (--set {key})")
    return parse_scenario(data, str(path), [k for k, _ in overrides])


def with_overrides(scenario: ScenarioConfig, overrides: Dict[str, Any],
                   where: Optional[str] = None) -> ScenarioConfig:
    """``scenario`` with dotted-key overrides, validated exactly like a file (``--set`` semantics)."""
    doc = to_table(scenario)
    where = where or scenario.source
    for key, value in overrides.items():
        apply_override(doc, key, value, where)
    return parse_scenario(doc, where, overrides)


def to_toml(scenario: ScenarioConfig, header: str = "") -> str:
    """The complete resolved configuration as a TOML document (``config.toml`` of a run)."""
    return dumps_toml(to_table(scenario), header)


def list_scenarios() -> Dict[str, Path]:
    """Shipped scenarios by name (the file stem)."""
    return shipped_files(SCENARIO_DIR)


def resolve_scenario(name_or_path: str) -> Path:
    """A shipped scenario's name, or a path to a .toml file."""
    return resolve_named_file(name_or_path, SCENARIO_DIR, "scenario",
                              "`qolo scenarios` lists the shipped ones")
