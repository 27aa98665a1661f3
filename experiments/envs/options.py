"""Options of the Qolo learning environments: ``EnvConfig`` and its validation.

Every environment (gymnasium, dm_control, the bare ``QoloCore``) is built from an ``EnvConfig``
that went through :func:`make_config`: the options are converted by the scenario files' own walker
(``experiments.schema.parse_dataclass``), so they obey the same contract as a scenario key —
the right type (``True`` is not an integer, ``2.7`` is not an integer, no silent coercion),
finite, inside the range or choices stated in the field's metadata, and a bad value raises one
``ValueError`` (``experiments.schema.ScenarioError``) whose one-line message names the option and
what was expected, e.g. ``environment options: crowd_count: expected an integer, got True``.
Unknown option names raise ``TypeError``, as an unexpected keyword argument does.  NumPy scalars
count as the Python numbers they hold (``np.int64(3)`` is an integer).

Ranges shared with a scenario key are read from that key's field (``crowd_count`` from
``[crowd] count``, ``max_episode_s`` from ``duration_s``, ``render_*`` from ``[render]``), so the
two cannot disagree.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import numpy as np

from experiments.config import ScenarioConfig
from experiments.envs.rewards import RewardConfig
from experiments.schema import parse_dataclass
from sim.crowd.spawn import CrowdSpec
from sim.render_config import RenderConfig

__all__ = ["EnvConfig", "make_config", "OBSERVATION_KEYS", "ACTION_MODES", "ACTION_SPACES",
           "SOURCES", "OPTIONS_SOURCE"]

OBSERVATION_KEYS = ("lidar", "twist", "target", "obstacles", "ds_velocity", "pipeline_command",
                    "goal")
ACTION_MODES = ("direct", "residual")
#: ``normalized``: the agent acts in [-1, 1]² (mapped onto the physical bounds); ``raw``: the
#: agent acts in the physical bounds themselves.
ACTION_SPACES = ("normalized", "raw")
SOURCES = ("perception", "ground_truth")
#: What an option error names as its origin (the place of a file name in a scenario error).
OPTIONS_SOURCE = "environment options"


def _same_as(cls: type, name: str) -> Dict[str, Any]:
    """The validation metadata (range / choices) of the scenario field ``cls.name``."""
    meta = {f.name: f.metadata for f in dataclasses.fields(cls)}[name]
    return {k: meta[k] for k in ("range", "choices") if k in meta}


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of a Qolo learning environment (frozen; every field has a default).

    ``scenario``: a shipped scenario name, a path to a .toml file, or a ``ScenarioConfig``.
    ``crowd_count`` overrides the scenario crowd's size; ``max_episode_s`` its duration (the
    episode is truncated after ``round(duration / control period)`` steps, gymnasium's
    ``spec.max_episode_steps``).  ``action_space``: ``normalized`` (default) — the action is in
    [-1, 1]² and mapped linearly onto the physical bounds, (v, ω) within the robot's limits in
    ``direct`` mode or (±Δv, ±Δω) = ± ``residual_scale`` in ``residual`` mode; ``raw`` — the action
    is in those physical bounds.  ``position_bound_m`` / ``velocity_bound_mps``: observation
    bounds (values are clipped).  ``pipeline_seed``: seed of the stack (None: the scenario's
    seed).  ``run_pipeline`` runs the stack every step even when no observation needs it
    (``info["pipeline_command"]`` is then the pipeline's command; otherwise zeros).
    ``render_width`` × ``render_height`` is the size of ``render()``'s frame (640 × 360 by
    default, a quarter of the scenario video's pixels); ``render_camera`` overrides the
    scenario's ``[render] camera``.
    """

    scenario: Union[str, Path, ScenarioConfig] = "demo_crowd_follow"
    action_mode: str = field(default="direct", metadata={"choices": ACTION_MODES})
    action_space: str = field(default="normalized", metadata={"choices": ACTION_SPACES})
    observations: Tuple[str, ...] = ("lidar", "twist", "target", "obstacles", "ds_velocity")
    target_source: str = field(default="perception", metadata={"choices": SOURCES})
    obstacle_source: str = field(default="perception", metadata={"choices": SOURCES})
    max_obstacles: int = field(default=8, metadata={"range": "[1, 256]"})
    lidar_bins: Optional[int] = field(default=None, metadata={"range": "[1, 8192]"})
    # At most 10 m/s and 10 rad/s: the command box of Table 6.1 is 3 m/s by 6 rad/s wide, so a
    # larger residual only reaches the clip sooner (and 1e308 would overflow the mapping).
    residual_scale: Tuple[float, float] = field(default=(0.5, 1.0), metadata={"range": "(0, 10]"})
    crowd_count: Optional[int] = field(default=None, metadata=_same_as(CrowdSpec, "count"))
    max_episode_s: Optional[float] = field(default=None,
                                           metadata=_same_as(ScenarioConfig, "duration_s"))
    pipeline_seed: Optional[int] = field(default=None, metadata=_same_as(ScenarioConfig, "seed"))
    deterministic_pipeline: bool = True
    run_pipeline: bool = False
    position_bound_m: float = field(default=20.0, metadata={"range": "(0, 1000]"})
    velocity_bound_mps: float = field(default=5.0, metadata={"range": "(0, 100]"})
    rewards: RewardConfig = field(default_factory=RewardConfig)
    render_width: int = field(default=640, metadata=_same_as(RenderConfig, "width"))
    render_height: int = field(default=360, metadata=_same_as(RenderConfig, "height"))
    render_camera: Optional[str] = field(default=None, metadata=_same_as(RenderConfig, "camera"))

    def __post_init__(self) -> None:
        # What a field's metadata cannot say (the metadata is checked by make_config).
        if not isinstance(self.observations, (list, tuple)):
            raise TypeError(f"observations: expected a list of keys from "
                            f"{', '.join(OBSERVATION_KEYS)}, got {self.observations!r}")
        obs = tuple(self.observations)
        object.__setattr__(self, "observations", obs)
        bad = [k for k in obs if k not in OBSERVATION_KEYS]
        if bad or not obs or len(set(obs)) != len(obs):
            raise ValueError(f"observations: expected a non-empty list of distinct keys from "
                             f"{', '.join(OBSERVATION_KEYS)}, got {list(obs)!r}")


def _plain(value: Any) -> Any:
    """NumPy scalars and arrays as the Python values they hold; anything else unchanged."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    return value


def _table(obj: Any, skip: Tuple[str, ...] = ()) -> Dict[str, Any]:
    return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)
            if f.name not in skip}


def make_config(config: Optional[EnvConfig] = None, **overrides: Any) -> EnvConfig:
    """``config`` (or the defaults) with ``overrides`` of its fields, validated as a whole.

    ``rewards`` may be a dict of ``RewardConfig`` fields (merged into the base's) or a
    ``RewardConfig``.  Raises ``TypeError`` for an unknown option name and ``ValueError`` (one
    line naming the option) for a bad value, including one already in ``config``.
    """
    if config is not None and not isinstance(config, EnvConfig):
        raise TypeError(f"{OPTIONS_SOURCE}: config: expected an EnvConfig or None, got "
                        f"{type(config).__name__}")
    base = config if config is not None else EnvConfig()
    names = {f.name for f in dataclasses.fields(EnvConfig)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise TypeError(f"unknown environment option(s) {unknown}; options: {sorted(names)}")
    scenario = overrides.pop("scenario", base.scenario)
    if not isinstance(scenario, (str, Path, ScenarioConfig)):
        raise TypeError(f"{OPTIONS_SOURCE}: scenario: expected a scenario name, a .toml path or "
                        f"a ScenarioConfig, got {scenario!r}")
    table = _table(base, skip=("scenario", "rewards"))
    table["rewards"] = {}
    for rewards in (base.rewards, overrides.pop("rewards", None)):  # the overrides' on top
        if isinstance(rewards, RewardConfig):
            table["rewards"] = _table(rewards)
        elif isinstance(rewards, Mapping):
            table["rewards"].update({k: _plain(v) for k, v in rewards.items()})
        elif rewards is not None:
            raise TypeError(f"{OPTIONS_SOURCE}: rewards: expected a dict of reward options or a "
                            f"RewardConfig, got {rewards!r}")
    table.update({k: _plain(v) for k, v in overrides.items()})
    return parse_dataclass(EnvConfig, table, "", OPTIONS_SOURCE, fixed={"scenario": scenario})
