"""One key per setting, and every key read: the configuration reference gives every key a meaning
and its exact default; setting any leaf of a shipped scenario to another valid value changes the
objects the wiring builds from it, unless the key is inert in that configuration (a field of a
component the scenario does not select, stated in the field's metadata)."""

from __future__ import annotations

import dataclasses
import enum
import math
import typing
from typing import Any, Dict, List, Optional

import numpy as np
import pytest

from experiments.config import ScenarioConfig, list_scenarios, load_scenario, with_overrides
from experiments.reference import (
    _inner_dataclass,
    inert_keys,
    leaf_keys,
    reference_markdown,
    reference_rows,
)
from experiments.schema import ScenarioError, check_range, plain, settable_fields, to_table
from experiments.wiring import build_detector, build_policy

SCENARIO = "demo_crowd_follow"
#: Keys with one valid value in a scenario (nothing else to set them to), and why.
ONE_VALUE = {"target.is_target": "the [target] table is the target: is_target is true there"}


# --------------------------------------------------------------------------- the reference
def test_every_key_of_the_reference_has_a_meaning():
    rows = reference_rows(ScenarioConfig)
    assert len(rows) > 300
    missing = [r["key"] for r in rows if not r["meaning"].strip()]
    assert not missing, f"keys without metadata['doc']: {missing}"


def test_reference_prints_defaults_exactly_and_cuts_nothing():
    rows = {r["key"]: r for r in reference_rows(ScenarioConfig)}
    assert rows["robot.v_min_mps"]["default"] == "-1.5"
    assert rows["robot.start"]["default"] == "[0.0, 0.0, 0.0]"
    assert rows["sim.lidar.fov_rad"]["default"] == repr(2 * math.pi)
    assert rows["sim.lidar.enabled"]["default"] == '["front", "rear"]'
    table = reference_markdown()
    assert "| `robot.v_min_mps` | a number | `-1.5` | [-10, 0] |" in table
    assert "..." not in table


def test_a_selected_components_parameters_say_when_they_are_read():
    rows = {r["key"]: r for r in reference_rows(ScenarioConfig)}
    assert "read only with method = kmeans" in rows["pipeline.perception.kmeans.n_clusters"]["meaning"]
    assert "read only with motion = waypoints" in rows["pedestrians[].speed_mps"]["meaning"]


def test_a_shadowed_or_duplicated_setting_has_one_key():
    sc = load_scenario(list_scenarios()[SCENARIO])
    keys = set(_leaves(sc))
    for gone in ("pipeline.perception.tracker.velocity_filter",
                 "pipeline.perception.target.initial_target_hint",
                 "pipeline.planning.robot_radius_m", "pipeline.planning.safety_margin_m"):
        assert gone not in keys
        with pytest.raises(ScenarioError, match="derived from pipeline.perception"):
            with_overrides(sc, {gone: 0.25 if gone.endswith("_m") else "linear_weight"})
    changed = with_overrides(sc, {"pipeline.perception.velocity_filter": "linear_weight",
                                  "pipeline.perception.safety_margin_m": 0.25})
    stack = build_policy(changed, 0).stack
    assert stack.perception.tracker.config.velocity_filter == "linear_weight"
    assert stack.planner.config.safety_margin_m == 0.25  # the target's enlargement (Eq. 8.1)
    assert stack.config.planning.robot_radius_m == changed.pipeline.perception.robot_radius_m


# --------------------------------------------------------------------------- every key read
def _held_config_types(obj: Any, seen: set, out: set) -> None:
    """Types of the configuration tables that a built (non-dataclass) object holds itself."""
    if id(obj) in seen or not _ours(obj):
        return
    seen.add(id(obj))
    for v in vars(obj).values():
        for item in (v if isinstance(v, (list, tuple)) else (v,)):
            if dataclasses.is_dataclass(item) and not isinstance(item, type):
                out.add(type(item))
            elif _ours(item):
                _held_config_types(item, seen, out)


def _ours(obj: Any) -> bool:
    mod = type(obj).__module__ or ""
    return (mod.split(".")[0] in ("pipeline", "sim", "experiments") and hasattr(obj, "__dict__")
            and not dataclasses.is_dataclass(obj) and not isinstance(obj, type))


def _dump(obj: Any, held: set, seen: set) -> Any:
    """A structural dump of what was built.  A table another built object holds itself is left
    out of the table that contains it: what counts is the copy the worker got (so a key that is
    overwritten on the way, or never handed on, shows as unread)."""
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, float):
        return repr(obj)
    if isinstance(obj, enum.Enum):
        return str(obj)
    if isinstance(obj, np.generic):
        return _dump(obj.item(), held, seen)
    if isinstance(obj, np.ndarray):
        return ("array", obj.shape, obj.tobytes() if obj.dtype != object else repr(obj))
    if isinstance(obj, (list, tuple)):
        return [_dump(v, held, seen) for v in obj]
    if isinstance(obj, dict):
        return {str(k): _dump(v, held, seen) for k, v in obj.items()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _dump(getattr(obj, f.name), held, seen) for f in dataclasses.fields(obj)
                if type(getattr(obj, f.name)) not in held}
    if _ours(obj):
        if id(obj) in seen:
            return "<seen>"
        seen.add(id(obj))
        return {"__type__": type(obj).__name__,
                **{k: _dump(v, held, seen) for k, v in sorted(vars(obj).items())}}
    return type(obj).__name__  # solver handles, generators, callables: built from the above


def _built(sc: ScenarioConfig) -> Dict[str, Any]:
    """What the wiring builds from a scenario: the stack, the people detector and the world spec,
    and the tables the runner hands over unchanged (render, metrics, faults, goal, run)."""
    stack = build_policy(sc, 0).stack
    detector = build_detector(sc, np.random.default_rng(0))
    held: set = set()
    _held_config_types(stack, set(), held)
    _held_config_types(detector, set(), held)
    run = {f.name: getattr(sc, f.name) for f in dataclasses.fields(sc)
           if f.name in ("name", "description", "duration_s", "seed", "goal", "render",
                         "metrics", "faults")}
    return {"stack": _dump(stack, held, set()), "detector": _dump(detector, held, set()),
            "world": _dump(sc.world_spec(), set(), set()), "run": _dump(run, set(), set())}


def _field_at(key: str) -> dataclasses.Field:
    cls: Any = ScenarioConfig
    parts = key.split(".")
    for i, part in enumerate(parts):
        if part.isdigit():
            continue
        f = next(f for f in settable_fields(cls) if f.name == part)
        if i == len(parts) - 1:
            return f
        cls = _inner_dataclass(typing.get_type_hints(cls)[part])
    raise KeyError(key)


def _number_candidates(x: float, spec: Optional[str], integer: bool) -> List[Any]:
    if integer:
        out = [x + 1, x - 1, x * 2, x + 10, 1, 0, x + 2, 4]
    else:
        out = [round(x * 1.1 + 0.01, 6), round(x * 0.9 - 0.01, 6), x + 0.5, x / 2, x - 0.5, 0.0,
               1.0, x / 5, x * 2]
    return [v for v in out if v != x and (spec is None or check_range(v, spec))]


def _alternatives(key: str, value: Any) -> List[Any]:
    f = _field_at(key)
    spec = f.metadata.get("range")
    if isinstance(value, bool):
        return [not value]
    if isinstance(value, (int, float)) and f.metadata.get("choices"):
        return [c for c in f.metadata["choices"] if c != value]
    if isinstance(value, (int, float)):
        return _number_candidates(value, spec, isinstance(value, int))
    if isinstance(value, str):
        choices = f.metadata.get("choices")
        if choices:
            return [c for c in choices if c != value]
        return [value + "x" if value else "x", "other"]
    if isinstance(value, list):
        if not value:
            return [[3], [[1.0, 1.0]], ["front"]]
        if all(isinstance(v, str) for v in value):
            return [value[:-1], value + value[:1]]
        if isinstance(value[0], list):
            return [[[c + 0.25 for c in value[0]]] + value[1:], value[:-1]]
        return [[a] + value[1:] for a in _number_candidates(value[0], spec,
                                                             isinstance(value[0], int))]
    return []


def _holds_tables(key: str) -> bool:
    f = _field_at(key)
    return _inner_dataclass(typing.get_type_hints(_owner_class(key))[f.name]) is not None


def _owner_class(key: str) -> Any:
    cls: Any = ScenarioConfig
    for part in [p for p in key.split(".") if not p.isdigit()][:-1]:
        cls = _inner_dataclass(typing.get_type_hints(cls)[part])
    return cls


def _leaves(sc: ScenarioConfig) -> Dict[str, Any]:
    table = to_table(sc)
    out = {}
    for key in leaf_keys(table, "root"):
        node: Any = table
        for part in key.split(".")[1:]:
            node = node[int(part)] if isinstance(node, list) else node[part]
        out[key.split(".", 1)[1]] = node
    return out


def _differences(a: Any, b: Any, path: str = "") -> set:
    """The paths at which two dumps differ."""
    if type(a) is not type(b):
        return {path}
    if isinstance(a, dict):
        return set().union(*(({f"{path}.{k}"} if k not in a or k not in b
                              else _differences(a[k], b[k], f"{path}.{k}"))
                             for k in set(a) | set(b)))
    if isinstance(a, list):
        if len(a) != len(b):
            return {path}
        return set().union(*(_differences(u, v, f"{path}[{i}]") for i, (u, v) in enumerate(zip(a, b))))
    return set() if a == b else {path}


@pytest.mark.slow
@pytest.mark.parametrize("name", [SCENARIO, "fault_pinned_wall"])
def test_every_key_of_a_shipped_scenario_is_read_or_documented_inert(name):
    sc = load_scenario(list_scenarios()[name])
    base = _built(sc)
    noise = _differences(base, _built(sc))  # measured, not configured (e.g. a solver's build time)
    assert len(noise) < 5, noise
    inert = inert_keys(sc)
    unread, no_alternative = [], []
    for key, value in _leaves(sc).items():
        if isinstance(value, dict) or value == [] and _holds_tables(key) or key in ONE_VALUE:
            continue  # an empty table ([faults] without faults) or array of tables
        for alt in _alternatives(key, value):
            try:
                other = with_overrides(sc, {key: alt})
            except ScenarioError:
                continue
            if plain(to_table(other)) != plain(to_table(sc)):
                break
        else:
            no_alternative.append(key)
            continue
        if not _differences(base, _built(other)) - noise and key not in inert:
            unread.append(f"{key} = {alt!r}")
    assert not no_alternative, f"no other valid value found for: {no_alternative}"
    assert not unread, f"keys that change nothing built and are not documented inert: {unread}"


def test_inert_keys_name_the_selector_that_leaves_them_unread():
    sc = load_scenario(list_scenarios()[SCENARIO])
    inert = inert_keys(sc)
    assert sc.pipeline.perception.method == "segments"
    assert "method = segments" in inert["pipeline.perception.kmeans.n_clusters"]
    assert "pipeline.perception.segmentation.merge_m" not in inert
    assert "policy = ds_mpc" in inert["pipeline.policies.dwa.horizon_s"]
    kmeans = with_overrides(sc, {"pipeline.perception.method": "kmeans"})
    assert "pipeline.perception.kmeans.n_clusters" not in inert_keys(kmeans)


def test_setting_a_removed_shadow_key_exits_2_naming_the_key_to_use(capsys):
    from experiments.cli import main

    assert main(["config", SCENARIO, "--set",
                 "pipeline.perception.tracker.velocity_filter=linear_weight"]) == 2
    err = capsys.readouterr().err
    assert "pipeline.perception.tracker.velocity_filter" in err
    assert "derived from pipeline.perception.velocity_filter" in err
    assert len(err.strip().splitlines()) == 1
