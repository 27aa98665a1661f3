"""Sweep files: the validated spec (scenarios, seeds, ``[set]``, ``[grid]``, ``[cases]``, objective).

The file format is documented in :mod:`experiments.sweep`.
"""

from __future__ import annotations

import importlib
import json
import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple

import numpy as np

from experiments.schema import (
    ScenarioError,
    read_toml,
    resolve_named_file,
    shipped_files,
)

log = logging.getLogger(__name__)


SWEEP_DIR = Path(__file__).resolve().parent / "sweeps"
#: Metrics that depend on the wall clock (differ between runs/backends); excluded from comparisons.
WALL_CLOCK_KEYS = ("compute", "realtime_factor", "wall_time_s", "pipeline.fault_counts.deadline")
_TOP_KEYS = {"name", "description", "kind", "scenarios", "function", "seeds", "set", "grid",
             "cases", "objective", "summary", "episode"}
_GENERATORS = ("linspace", "arange")
DEFAULT_SUMMARY = ("success", "collisions", "min_clearance_m", "target.mean_error_m",
                   "motion.distance_cost", "motion.derivative_cost")
#: Most cells a sweep may have (scenarios × variants × seeds), and so most values a generator
#: or a seed count may produce: beyond it the expansion alone would exhaust memory.
MAX_CELLS = 100_000
SAFE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")  # one path component, never hidden, never ".."
#: Seeds (and integers generally) are stored in Parquet as int64 and fed to numpy's generators:
#: both take any integer in [0, 2^63).
MAX_SEED = 2**63 - 1

#: The metrics an episode writes to metrics.json (``experiments.metrics``), flattened to dotted
#: names: what an objective term, a summary metric or a regress gate may name.  Families whose
#: members depend on the scenario (controllers, faults, pedestrian classes, ...) are prefixes.
EPISODE_METRICS = frozenset({
    "success", "collisions", "collisions_pedestrians", "collisions_obstacles",
    "collisions_at_fault", "collisions_not_at_fault", "max_contact_force_n", "min_clearance_m",
    "min_clearance_pedestrians_m", "min_clearance_obstacles_m", "min_clearance_target_m",
    "discomfort_frequency", "crowd_density_2_5m_ppsm", "crowd_density_5m_ppsm", "sim_time_s",
    "steps", "realtime_factor", "wall_time_s", "solver_failures",
    "target.mean_error_m", "target.p95_error_m", "target.lost_frames", "target.time_in_band_s",
    "target.visibility_ratio", "target.present_ratio", "goal.reached", "goal.time_to_goal_s",
    "motion.max_accel", "motion.max_ang_accel", "motion.max_jerk", "motion.max_ang_jerk",
    "motion.distance_cost", "motion.derivative_cost", "motion.path_length_m",
    "target.band_share", "control.fallback_share", "threshold_profile",
})
EPISODE_METRIC_FAMILIES = ("compute.", "command_status.", "detection.", "social.",
                           "counterfactual.", "faults.", "pipeline.", "min_clearance_by_class_m.",
                           "pedestrian_path_efficiency.", "nav.", "thresholds.")


def is_episode_metric(name: str) -> bool:
    """Whether an episode's metrics.json can hold the dotted metric ``name``."""
    return name in EPISODE_METRICS or (name.startswith(EPISODE_METRIC_FAMILIES)
                                       and not name.endswith(".") and ".." not in name)


# --------------------------------------------------------------------------- the spec
@dataclass(frozen=True)
class Objective:
    """Best group = argmin Σ_i w_i · mean_i (/ median over groups of mean_i when ``normalize``).

    A negative weight maximises its metric (e.g. ``success = -1``).  With two or more terms the
    Pareto front (non-dominated groups, all terms minimised where w > 0) is reported too.
    """

    terms: Tuple[Tuple[str, float], ...] = ()
    normalize: bool = True


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file.  Values are stored as canonical JSON (hashable, frozen)."""

    name: str
    source: str
    kind: str = "episode"
    description: str = ""
    scenarios: Tuple[str, ...] = ()  # resolved paths
    function: Optional[str] = None
    seeds: Optional[Tuple[int, ...]] = None
    fixed_json: str = "{}"
    grid: Tuple[Tuple[str, str], ...] = ()  # (dotted key, JSON list of values)
    cases_json: str = "[]"
    objective: Objective = Objective()
    summary_metrics: Tuple[str, ...] = DEFAULT_SUMMARY
    rerun: bool = False
    video: bool = False

    @property
    def fixed(self) -> Dict[str, Any]:
        return json.loads(self.fixed_json)

    @property
    def cases(self) -> List[Dict[str, Any]]:
        return json.loads(self.cases_json)

    def grid_values(self) -> List[Tuple[str, List[Any]]]:
        return [(k, json.loads(v)) for k, v in self.grid]


@dataclass(frozen=True)
class Cell:
    """One unit of work: (scenario or function, overrides, seed) with a deterministic id."""

    kind: str
    scenario: str  # scenario name, or the function's qualified name
    params_json: str  # the varying + fixed overrides, canonical JSON {dotted key: value}
    seed: int
    cell_id: str
    dirname: str
    payload_json: str  # what the worker needs: effective scenario document / function params

    @property
    def params(self) -> Dict[str, Any]:
        return json.loads(self.params_json)

    def describe(self) -> Dict[str, Any]:
        return {"id": self.cell_id, "dir": self.dirname, "kind": self.kind,
                "scenario": self.scenario, "params": self.params, "seed": self.seed}


def canonical(x: Any) -> str:
    return json.dumps(x, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _flatten_table(table: Mapping[str, Any], prefix: str = "") -> List[Tuple[str, Any]]:
    """Nested TOML tables → [(dotted key, leaf)]; generator tables are leaves."""
    out = []
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and not _is_generator(v):
            out.extend(_flatten_table(v, key + "."))
        else:
            out.append((key, v))
    return out


def flatten_table(table: Mapping[str, Any], source: str, where: str) -> Dict[str, Any]:
    """:func:`_flatten_table` as a dict, refusing a dotted key given twice: TOML keeps
    ``"a.b" = 1`` (one quoted key) and ``a.b = 2`` (table a, key b) apart, and both mean the
    override ``a.b``; one would silently win."""
    out: Dict[str, Any] = {}
    for k, v in _flatten_table(table):
        if k in out:
            raise ScenarioError(f"{source}: {where}.{k}: given twice (a quoted and a bare dotted "
                                "spelling of one key); keep one")
        out[k] = v
    return out


def _is_generator(v: Any) -> bool:
    return isinstance(v, dict) and len(v) == 1 and next(iter(v)) in _GENERATORS


def _expand_values(v: Any, where: str) -> List[Any]:
    if _is_generator(v):
        (gen, args), = v.items()
        if (not isinstance(args, list) or len(args) != 3
                or any(isinstance(a, bool) or not isinstance(a, (int, float)) for a in args)):
            raise ScenarioError(f"{where}: {{{gen} = [start, stop, {'num' if gen == 'linspace' else 'step'}]}}"
                                f": expected a list of 3 numbers, got {args!r}")
        if gen == "linspace":
            if not isinstance(args[2], int) or not 1 <= args[2] <= MAX_CELLS:
                raise ScenarioError(f"{where}: linspace count: expected an integer in [1, {MAX_CELLS}], "
                                    f"got {args[2]!r}")
            with np.errstate(over="ignore", invalid="ignore"):  # overflow is checked below
                vals = np.linspace(args[0], args[1], args[2])
        else:
            if args[2] == 0:
                raise ScenarioError(f"{where}: arange step must not be 0")
            count = (args[1] - args[0]) / args[2]
            if not count <= MAX_CELLS:
                raise ScenarioError(f"{where}: arange: expected at most {MAX_CELLS} values, "
                                    f"[start, stop, step] = {args!r} gives {count:.3g}")
            with np.errstate(over="ignore", invalid="ignore"):
                vals = np.arange(args[0], args[1], args[2])
            if not vals.size:
                raise ScenarioError(f"{where}: arange: [start, stop, step] = {args!r} gives no value")
            if not np.all(np.isfinite(vals)):
                raise ScenarioError(f"{where}: arange: [start, stop, step] = {args!r} overflows")
        if not np.all(np.isfinite(vals)):
            raise ScenarioError(f"{where}: {gen}: [start, stop, n] = {args!r} overflows")
        ints = all(isinstance(a, int) for a in args)
        return [int(x) if ints else float(x) for x in vals]
    if not isinstance(v, list) or not v:
        raise ScenarioError(f"{where}: expected a non-empty list of candidate values "
                            f"(or {{linspace = [a, b, n]}} / {{arange = [a, b, step]}}), got {v!r}")
    return list(v)


def list_sweeps() -> Dict[str, Path]:
    """Shipped sweep files by name (the file stem)."""
    return shipped_files(SWEEP_DIR)


def resolve_sweep(name_or_path: str) -> Path:
    return resolve_named_file(name_or_path, SWEEP_DIR, "sweep")


def load_sweep(path: Path) -> SweepSpec:
    data = read_toml(path, "sweep")
    return parse_sweep(data, str(path))


#: The project's own packages: a function cell may always name a callable in them.
FIRST_PARTY = ("experiments", "pipeline", "sim", "crowd_models")
_MODULE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
_ATTR = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def check_function_ref(ref: Any, source: str) -> str:
    """The rule for ``function = "package.module:callable"``, checked before anything is imported.

    ``package.module`` is dotted identifiers and ``callable`` a public name (no leading ``_``).
    ``package`` is one of the project's packages (:data:`FIRST_PARTY`) or a local one: found on
    ``sys.path`` outside the standard library and the installed distributions (site-packages),
    e.g. a module beside the sweep or the tests.  So ``subprocess:call``, ``os:system``,
    ``builtins:exec`` or ``numpy:...`` are refused without being imported.  A sweep file that
    names a local module still runs that module's code: sweep files are code, like a Makefile.
    """
    import importlib.machinery
    import sys
    import sysconfig

    if not isinstance(ref, str):
        raise ScenarioError(f"{source}: function: expected 'package.module:callable', got {ref!r}")
    mod, _, attr = ref.partition(":")
    if not _MODULE.fullmatch(mod) or not _ATTR.fullmatch(attr):
        raise ScenarioError(f"{source}: function: expected 'package.module:callable' (dotted "
                            f"identifiers, a public callable), got {ref!r}")
    top = mod.split(".")[0]
    if top in FIRST_PARTY:
        return ref
    refused = f"{source}: function: {ref!r}: only the project's packages ({', '.join(FIRST_PARTY)}) " \
              "or a local module (not the standard library nor an installed package) may be named"
    if top in sys.stdlib_module_names or top in sys.builtin_module_names:
        raise ScenarioError(refused)
    spec = importlib.machinery.PathFinder.find_spec(top)  # locates, imports nothing
    origin = None if spec is None else (spec.origin if spec.has_location else None)
    if origin is None and spec is not None and spec.submodule_search_locations:
        origin = next(iter(spec.submodule_search_locations), None)
    if origin is None:
        raise ScenarioError(f"{source}: function: cannot import {ref!r}: no module named {top!r}")
    installed = {sysconfig.get_paths()[k] for k in ("stdlib", "platstdlib", "purelib", "platlib")}
    where = Path(origin).resolve()
    if any(where.is_relative_to(Path(p).resolve()) for p in installed) \
            or "site-packages" in where.parts or "dist-packages" in where.parts:
        raise ScenarioError(refused)
    return ref


def import_callable(ref: str, source: str) -> Callable:
    check_function_ref(ref, source)
    mod, _, attr = ref.partition(":")
    try:
        fn = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError) as exc:
        raise ScenarioError(f"{source}: function: cannot import {ref!r}: {exc}") from exc
    if not callable(fn):
        raise ScenarioError(f"{source}: function: {ref!r} is not callable")
    return fn


def _check_finite(node: Any, source: str, key: str) -> None:
    """Every number of the document is finite (TOML allows nan and inf): else a ScenarioError
    naming the dotted key."""
    if isinstance(node, float) and not math.isfinite(node):
        raise ScenarioError(f"{source}: {key or '(document)'}: expected a finite number, got {node!r}")
    if isinstance(node, dict):
        for k, v in node.items():
            _check_finite(v, source, f"{key}.{k}" if key else str(k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            _check_finite(v, source, f"{key}[{i}]")


def parse_sweep(data: Mapping[str, Any], source: str) -> SweepSpec:
    """Validate a sweep document (structure only; :func:`expand_cells` validates every cell)."""
    from experiments.config import resolve_scenario

    _check_finite(data, source, "")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ScenarioError(f"{source}: {unknown[0]}: unknown key; allowed top-level keys: "
                            f"{', '.join(sorted(_TOP_KEYS))}")
    kw: Dict[str, Any] = {"source": source}
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not SAFE_NAME.fullmatch(name) or len(name) > 100:
        raise ScenarioError(f"{source}: name: expected 1-100 characters of [A-Za-z0-9_.-], not "
                            f"starting with '.' or '-', got {name!r}")
    kw["name"] = name
    if not isinstance(data.get("description", ""), str):
        raise ScenarioError(f"{source}: description: expected a string")
    kw["description"] = data.get("description", "")
    kind = data.get("kind", "episode")
    if kind not in ("episode", "function"):
        raise ScenarioError(f"{source}: kind: expected 'episode' or 'function', got {kind!r}")
    kw["kind"] = kind
    base = Path(source).resolve().parent
    if kind == "episode":
        if "function" in data:
            raise ScenarioError(f"{source}: function: only for kind = 'function'")
        scen = data.get("scenarios")
        if isinstance(scen, str):
            scen = [scen]
        if not isinstance(scen, list) or not scen or not all(isinstance(s, str) for s in scen):
            raise ScenarioError(f"{source}: scenarios: expected a non-empty list of scenario names or paths")
        paths = []
        for i, s in enumerate(scen):
            rel = base / s
            try:
                p = resolve_scenario(str(rel)) if (s.endswith(".toml") and rel.is_file()) else resolve_scenario(s)
            except ScenarioError as exc:
                raise ScenarioError(f"{source}: scenarios[{i}]: {exc}") from exc
            paths.append(str(Path(p).resolve()))
        kw["scenarios"] = tuple(paths)
    else:
        if "scenarios" in data:
            raise ScenarioError(f"{source}: scenarios: not used by kind = 'function'")
        # checked here, imported only once the whole spec is valid (at the end)
        kw["function"] = check_function_ref(data.get("function"), source)
    if "seeds" in data:
        s = data["seeds"]
        if isinstance(s, int) and not isinstance(s, bool) and 1 <= s <= MAX_CELLS:
            seeds = tuple(range(s))
        elif (isinstance(s, list) and s
              and all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= MAX_SEED for x in s)):
            seeds = tuple(s)
            if len(set(seeds)) != len(seeds):
                raise ScenarioError(f"{source}: seeds: duplicate seeds {list(s)}")
        else:
            raise ScenarioError(f"{source}: seeds: expected a count in [1, {MAX_CELLS}] or a list "
                                f"of integers in [0, 2^63), got {s!r}")
        kw["seeds"] = seeds
    elif kind == "function":
        kw["seeds"] = (0,)
    for tbl in ("set", "grid", "objective", "summary", "episode"):
        if tbl in data and not isinstance(data[tbl], dict):
            raise ScenarioError(f"{source}: {tbl}: expected a table")
    fixed = flatten_table(data.get("set", {}), source, "set")
    for k in fixed:
        if k == "seed":
            raise ScenarioError(f"{source}: set.seed: use the top-level 'seeds' list")
    kw["fixed_json"] = canonical(fixed)
    grid = []
    for k, v in flatten_table(data.get("grid", {}), source, "grid").items():
        if k == "seed":
            raise ScenarioError(f"{source}: grid.seed: use the top-level 'seeds' list")
        if k in fixed:
            raise ScenarioError(f"{source}: grid.{k}: also in [set]")
        vals = _expand_values(v, f"{source}: grid.{k}")
        grid.append((k, canonical(vals)))
    kw["grid"] = tuple(grid)
    cases = data.get("cases", [])
    if not isinstance(cases, list) or not all(isinstance(c, dict) for c in cases):
        raise ScenarioError(f"{source}: cases: expected an array of tables ([[cases]])")
    flat_cases = []
    for i, c in enumerate(cases):
        fc = flatten_table(c, source, f"cases[{i}]")
        for k in fc:
            if k == "seed" or k in fixed or k in dict(grid):
                raise ScenarioError(f"{source}: cases[{i}].{k}: seed, or also in [set]/[grid]")
        flat_cases.append(fc)
    kw["cases_json"] = canonical(flat_cases)
    n_cells = (len(kw.get("scenarios", ())) or 1) * max(1, len(flat_cases)) * len(kw.get("seeds") or (0,))
    for _k, v in grid:
        n_cells *= len(json.loads(v))
    if n_cells > MAX_CELLS:
        raise ScenarioError(f"{source}: grid: expected at most {MAX_CELLS} cells (scenarios x cases x "
                            f"grid x seeds), got {n_cells}")
    obj = data.get("objective", {})
    extra = sorted(set(obj) - {"terms", "normalize"})
    if extra:
        raise ScenarioError(f"{source}: objective.{extra[0]}: unknown key; allowed: terms, normalize")
    terms = obj.get("terms", {})
    if not isinstance(terms, dict):
        raise ScenarioError(f"{source}: objective.terms: expected a table {{metric = weight}}")
    tt = []
    for k, w in flatten_table(terms, source, "objective.terms").items():
        if isinstance(w, bool) or not isinstance(w, (int, float)) or w == 0:
            raise ScenarioError(f"{source}: objective.terms.{k}: expected a non-zero number, got {w!r}")
        tt.append((k, float(w)))
    norm = obj.get("normalize", True)
    if not isinstance(norm, bool):
        raise ScenarioError(f"{source}: objective.normalize: expected true or false")
    kw["objective"] = Objective(tuple(tt), norm)
    summ = data.get("summary", {})
    if set(summ) - {"metrics"}:
        raise ScenarioError(f"{source}: summary.{sorted(set(summ) - {'metrics'})[0]}: unknown key; allowed: metrics")
    if "metrics" in summ:
        m = summ["metrics"]
        if not isinstance(m, list) or not all(isinstance(x, str) for x in m):
            raise ScenarioError(f"{source}: summary.metrics: expected a list of dotted metric names")
        kw["summary_metrics"] = tuple(m)
    elif tt:
        kw["summary_metrics"] = tuple(k for k, _ in tt)
    ep = data.get("episode", {})
    for k, v in ep.items():
        if k not in ("rerun", "video"):
            raise ScenarioError(f"{source}: episode.{k}: unknown key; allowed: rerun, video")
        if not isinstance(v, bool):
            raise ScenarioError(f"{source}: episode.{k}: expected true or false")
        kw[k] = v
    if kind == "function" and kw.get("rerun") or kind == "function" and kw.get("video"):
        raise ScenarioError(f"{source}: episode: only for kind = 'episode'")
    known = None
    if kind == "function":  # the whole document is valid: only now is its module imported
        known = getattr(import_callable(kw["function"], source), "metric_names", None)
    for k, _ in tt:
        if kind == "episode" and not is_episode_metric(k):
            raise ScenarioError(f"{source}: objective.terms.{k}: unknown metric (not in an "
                                "episode's metrics.json)")
        if kind == "function" and known is None:
            raise ScenarioError(f"{source}: objective.terms.{k}: {kw['function']} declares no "
                                "metric_names, so the objective cannot be checked before running")
        if known is not None and k not in known:
            raise ScenarioError(f"{source}: objective.terms.{k}: unknown metric; "
                                f"{kw['function']} returns {', '.join(sorted(known))}")
    return SweepSpec(**kw)
