"""The leaves of the scenario tree, derived from the typed dataclasses, and scenario documents to
put fuzzed values into (the scenario-file fuzz tests).

``leaves()`` walks ``ScenarioConfig`` as ``experiments.schema`` does (settable fields only, every
``[faults.<kind>]`` table, the first element of each array of tables) and yields each leaf's
document path, annotation and field.  ``base_documents(path)`` are small valid scenarios in which
that leaf matters (its controller or detector selected, its motion model, obstacle shape or crowd
layout in use).
"""

from __future__ import annotations

import copy
import dataclasses
import re
import types
import typing
from typing import Any, Dict, Iterator, List, Tuple, Union

from experiments.config import ScenarioConfig
from experiments.faults import FAULT_KINDS
from experiments.schema import CustomTable
from pipeline.control.config import CONTROLLERS

Path_ = Tuple[Union[str, int], ...]

#: The perception sub-table that is used by each detector ``method``.
DETECTOR_TABLES = {"segmentation": "segments", "dbscan": "dbscan", "kmeans": "kmeans",
                   "gmm": "gmm", "lof": "gmm_lof", "gmm_approach": "gmm_approach2"}

BASE: Dict[str, Any] = {
    "name": "fuzz",
    "duration_s": 0.2,
    "robot": {"start": [0.0, 0.0, 0.0]},
    "target": {"start": [2.0, 0.0], "motion": "waypoints", "waypoints": [[3.0, 0.0], [2.0, 1.0]]},
    "pedestrians": [{"start": [0.0, 3.0], "motion": "sinusoidal", "waypoints": [[1.0, 3.0]]}],
    "obstacles": [{"shape": "circle", "center": [0.0, -3.0]}],
}

CROWDS = (
    {"model": "social_force", "layout": "circle_crossing", "count": 3},
    {"model": "orca", "layout": "corridor", "count": 3},
    {"model": "social_force", "layout": "random_crossing", "count": 3},
    {"model": "replay", "dataset": "zara1"},
)


def _table(tp: Any):
    """The dataclass an annotation holds directly or as an Optional (not a CustomTable)."""
    if isinstance(tp, type) and issubclass(tp, CustomTable):
        return None
    if dataclasses.is_dataclass(tp):
        return tp
    if typing.get_origin(tp) in (Union, types.UnionType):
        for a in typing.get_args(tp):
            d = _table(a)
            if d is not None:
                return d
    return None


def settable(cls: type) -> List[dataclasses.Field]:
    return [f for f in dataclasses.fields(cls)
            if f.init and not f.metadata.get("internal") and not f.metadata.get("derived")]


def leaves(cls: type = ScenarioConfig, path: Path_ = ()) -> Iterator[Tuple[Path_, Any, dataclasses.Field]]:
    """(document path, annotation, field) of every settable leaf of ``cls``."""
    hints = typing.get_type_hints(cls)
    for f in settable(cls):
        tp, p = hints[f.name], path + (f.name,)
        if isinstance(tp, type) and issubclass(tp, CustomTable):  # [faults]: one table per kind
            for kind, kcls in FAULT_KINDS.items():
                yield from leaves(kcls, p + (kind,))
            continue
        args = typing.get_args(tp)
        if typing.get_origin(tp) is tuple and len(args) == 2 and args[1] is Ellipsis:
            sub = _table(args[0])
            if sub is not None:  # an array of tables: its first element
                yield from leaves(sub, p + (0,))
                continue
        sub = _table(tp)
        if sub is not None:
            yield from leaves(sub, p)
            continue
        yield p, tp, f


def dotted(path: Path_) -> str:
    """``("obstacles", 0, "center")`` → ``"obstacles[0].center"`` (the key errors name)."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def base_documents(path: Path_) -> List[Dict[str, Any]]:
    """Valid scenario documents in which the leaf at ``path`` is used."""
    b = copy.deepcopy(BASE)
    head = path[0]
    if head == "goal":
        b.pop("target")
        b["goal"] = {"position": [2.0, 0.0]}
        return [b]
    if head in ("target", "pedestrians"):
        out = []
        for motion in ("static", "constant_velocity", "waypoints", "sinusoidal"):
            d = copy.deepcopy(b)
            (d["target"] if head == "target" else d["pedestrians"][0])["motion"] = motion
            out.append(d)
        return out
    if head == "obstacles":
        out = []
        for shape in ("circle", "ellipse", "box", "wall"):
            d = copy.deepcopy(b)
            d["obstacles"][0]["shape"] = shape
            out.append(d)
        return out
    if head == "crowd":
        out = []
        for crowd in CROWDS:
            d = copy.deepcopy(b)
            d["crowd"] = dict(crowd)
            out.append(d)
        return out
    if head == "faults":
        b["faults"] = {path[1]: {}}
        return [b]
    if head == "pipeline" and len(path) > 2 and path[1] == "control" and path[2] in CONTROLLERS:
        b["pipeline"] = {"control": {"controller": path[2]}}
        if path[2] == "go_to_goal":
            b.pop("target")
            b["goal"] = {"position": [2.0, 0.0]}
        return [b]
    if head == "pipeline" and len(path) > 2 and path[1] == "perception" and path[2] in DETECTOR_TABLES:
        b["pipeline"] = {"perception": {"method": DETECTOR_TABLES[path[2]]}}
        return [b]
    return [b]


def set_path(doc: Dict[str, Any], path: Path_, value: Any) -> None:
    """Set the leaf at ``path`` of ``doc`` (creating tables on the way)."""
    node: Any = doc
    for p in path[:-1]:
        node = node[p] if isinstance(p, int) else node.setdefault(p, {})
    node[path[-1]] = value


def _tree_keys() -> frozenset:
    """Every leaf and table key of the tree, without array indices (``obstacles.center``)."""
    keys = set()
    for p, _, _ in leaves():
        parts = [x for x in p if not isinstance(x, int)]
        keys.update(".".join(parts[:i]) for i in range(1, len(parts) + 1))
    return frozenset(keys)


TREE_KEYS = _tree_keys()


def known_key(key: str) -> bool:
    """True when ``key`` (as an error names it: ``obstacles[1].center``, ``crowd``) is a leaf or a
    table of the scenario tree."""
    return re.sub(r"\[\d+\]", "", key) in TREE_KEYS
