"""Scenario files: TOML → the frozen ``ScenarioConfig`` tree (DESIGN §5).

A scenario file holds only what differs from the defaults beside the code.  Top-level keys:
``name``, ``description``, ``duration_s``, ``seed``, tables ``[robot]``, ``[target]``, ``[goal]``,
``[[pedestrians]]``, ``[[obstacles]]``, ``[crowd]``, ``[pipeline]``, ``[sim]`` (``physics``,
``lidar``, ``noise``, ``people_detector``), ``[render]`` and ``[metrics]``.  Unknown keys, wrong
types and out-of-range values raise ``ScenarioError`` naming the file and the dotted key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

from experiments.schema import (
    ScenarioError,
    parse_dataclass,
    read_toml,
    resolve_named_file,
    shipped_files,
)
from sim.config import (
    LidarConfig,
    NoiseConfig,
    ObstacleSpec,
    PhysicsConfig,
    RenderConfig,
    RobotSpec,
    WorldSpec,
)
from sim.crowd.replay import dataset_path
from sim.crowd.spawn import CrowdSpec
from sim.pedestrians import PedestrianSpec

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
    "ScenarioError",
]

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"


def scenario_dir() -> Path:
    return SCENARIO_DIR


@dataclass(frozen=True)
class GoalSpec:
    """A fixed goal: reached when the robot centre is within ``tolerance_m`` of ``position``."""

    position: Tuple[float, float] = (0.0, 0.0)
    tolerance_m: float = 0.3

    def __post_init__(self) -> None:
        if self.tolerance_m <= 0:
            raise ValueError("goal.tolerance_m: must be > 0 m")


@dataclass(frozen=True)
class MetricsConfig:
    """Thresholds of the metrics (documented in the README).

    Following: the error is the distance between the robot and the desired following point
    (the target's position offset by ``follow_offset_m`` to its side); ``band_m`` is the
    half-width of the following band; ``discomfort_m`` the surface distance of discomfort.
    A jerk above ``max_jerk_mps3`` or any collision fails ``success``.
    """

    follow_offset_m: float = 1.0
    follow_side: str = "left"
    band_m: float = 0.75
    discomfort_m: float = 0.2
    lost_target_distance_m: float = 3.0
    max_jerk_mps3: float = 1.0e9

    def __post_init__(self) -> None:
        if self.follow_side not in ("left", "right", "behind"):
            raise ValueError("metrics.follow_side: must be 'left', 'right' or 'behind'")
        if self.band_m <= 0:
            raise ValueError("metrics.band_m: must be > 0 m")


@dataclass(frozen=True)
class SimSection:
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    people_detector: Dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ScenarioConfig:
    """One scenario, fully resolved.  ``pipeline`` is validated against the stack's config."""

    name: str
    description: str = ""
    duration_s: float = 30.0
    seed: int = 0
    robot: RobotSpec = field(default_factory=RobotSpec)
    target: Optional[PedestrianSpec] = None
    goal: Optional[GoalSpec] = None
    pedestrians: Tuple[PedestrianSpec, ...] = ()
    obstacles: Tuple[ObstacleSpec, ...] = ()
    crowd: Optional[CrowdSpec] = None
    pipeline: Dict[str, Any] = field(default_factory=dict)
    sim: SimSection = field(default_factory=SimSection)
    render: RenderConfig = field(default_factory=RenderConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    faults: Dict[str, Any] = field(default_factory=dict)
    source: str = "<memory>"

    def world_spec(self) -> WorldSpec:
        peds = list(self.pedestrians)
        if self.target is not None:
            peds.insert(0, dataclasses.replace(self.target, is_target=True))
        return WorldSpec(
            robot=self.robot,
            physics=self.sim.physics,
            lidar=self.sim.lidar,
            noise=self.sim.noise,
            pedestrians=tuple(peds),
            obstacles=self.obstacles,
            crowd=self.crowd,
        )


_TOP_KEYS = {
    "name", "description", "duration_s", "seed", "robot", "target", "goal", "pedestrians",
    "obstacles", "crowd", "pipeline", "sim", "render", "metrics", "faults",
}


def parse_scenario(data: Dict[str, Any], source: str) -> ScenarioConfig:
    """Validate a parsed TOML document and build the scenario."""
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ScenarioError(
            f"{source}: {unknown[0]}: unknown key; allowed top-level keys: {', '.join(sorted(_TOP_KEYS))}"
        )
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{source}: name: expected a non-empty string, got {name!r}")
    kw: Dict[str, Any] = {"name": name, "source": source}
    if "description" in data:
        if not isinstance(data["description"], str):
            raise ScenarioError(f"{source}: description: expected a string")
        kw["description"] = data["description"]
    if "duration_s" in data:
        d = data["duration_s"]
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not (0 < d <= 86400):
            raise ScenarioError(f"{source}: duration_s: expected a number in (0, 86400] s, got {d!r}")
        kw["duration_s"] = float(d)
    if "seed" in data:
        s = data["seed"]
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ScenarioError(f"{source}: seed: expected an integer >= 0, got {s!r}")
        kw["seed"] = s
    if "robot" in data:
        kw["robot"] = parse_dataclass(RobotSpec, data["robot"], "robot", source)
    if "target" in data:
        kw["target"] = parse_dataclass(PedestrianSpec, data["target"], "target", source)
    if "goal" in data:
        kw["goal"] = parse_dataclass(GoalSpec, data["goal"], "goal", source)
    for key, cls in (("pedestrians", PedestrianSpec), ("obstacles", ObstacleSpec)):
        if key in data:
            items = data[key]
            if not isinstance(items, list):
                raise ScenarioError(f"{source}: {key}: expected an array of tables ([[{key}]])")
            kw[key] = tuple(
                parse_dataclass(cls, it, f"{key}[{i}]", source) for i, it in enumerate(items)
            )
    if "crowd" in data:
        kw["crowd"] = parse_dataclass(CrowdSpec, data["crowd"], "crowd", source)
        if kw["crowd"].model == "replay":  # a missing data file is bad input
            try:
                dataset_path(kw["crowd"].dataset)
            except ValueError as exc:
                raise ScenarioError(f"{source}: crowd.dataset: {exc}") from None
    if "pipeline" in data:
        if not isinstance(data["pipeline"], dict):
            raise ScenarioError(f"{source}: pipeline: expected a table")
        kw["pipeline"] = data["pipeline"]
    if "sim" in data:
        sim = data["sim"]
        if not isinstance(sim, dict):
            raise ScenarioError(f"{source}: sim: expected a table")
        allowed = {"physics": PhysicsConfig, "lidar": LidarConfig, "noise": NoiseConfig}
        extra = sorted(set(sim) - set(allowed) - {"people_detector"})
        if extra:
            raise ScenarioError(
                f"{source}: sim.{extra[0]}: unknown key; allowed keys here: "
                "physics, lidar, noise, people_detector"
            )
        skw = {k: parse_dataclass(c, sim[k], f"sim.{k}", source) for k, c in allowed.items() if k in sim}
        if "people_detector" in sim:
            pd = sim["people_detector"]
            if not isinstance(pd, dict):
                raise ScenarioError(f"{source}: sim.people_detector: expected a table")
            skw["people_detector"] = pd
        kw["sim"] = SimSection(**skw)
    if "render" in data:
        kw["render"] = parse_dataclass(RenderConfig, data["render"], "render", source)
    if "metrics" in data:
        kw["metrics"] = parse_dataclass(MetricsConfig, data["metrics"], "metrics", source)
    if "faults" in data:
        if not isinstance(data["faults"], dict):
            raise ScenarioError(f"{source}: faults: expected a table")
        kw["faults"] = data["faults"]
    if kw.get("goal") is None and kw.get("target") is None:
        raise ScenarioError(f"{source}: goal: a scenario needs a [goal] or a [target] table")
    return ScenarioConfig(**kw)


def load_scenario(path: Path) -> ScenarioConfig:
    """Read and validate a scenario file; every problem is a ``ScenarioError``."""
    data = read_toml(path, "scenario")
    return parse_scenario(data, str(path))


def list_scenarios() -> Dict[str, Path]:
    """Shipped scenarios by name (the file stem)."""
    return shipped_files(SCENARIO_DIR)


def resolve_scenario(name_or_path: str) -> Path:
    """A shipped scenario's name, or a path to a .toml file."""
    return resolve_named_file(name_or_path, SCENARIO_DIR, "scenario",
                              "`qolo scenarios` lists the shipped ones")
