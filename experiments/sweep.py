"""Sweeps at scale: scenarios × seeds × parameter grids, resumable, on a process pool or Ray.

``qolo sweep SPEC [--out DIR] [--backend local|ray] [--address ADDR] [--workers N] [--quiet]``

Sweep file (TOML; shipped ones in ``experiments/sweeps/``, resolvable by name)::

    name = "horizon"                      # default: the file stem
    description = "nMPC horizon vs compute"
    kind = "episode"                      # "episode" (closed loop, default) or "function"
    scenarios = ["thesis_ch6_static_ellipses"]   # shipped names or paths (relative to this file)
    seeds = [0, 1, 2]                     # a list, or N for 0..N-1 (default: the scenario's seed)

    [set]                                 # fixed overrides applied to every cell
    duration_s = 5.0

    [grid]                                # cartesian product; a value is a list of candidates
    pipeline.control.horizon = [7, 15, 20]
    pipeline.planning.max_speed_mps = { linspace = [0.3, 0.5, 3] }   # or { arange = [a, b, step] }

    [[cases]]                             # optional: explicit cells (zip), crossed with the grid
    pipeline.controller = "go_to_goal"
    [[cases]]
    pipeline.control.controller = "nmpc_velocity"

    [objective]                           # best group = argmin Σ w·mean(metric) [/ median]
    terms = { "motion.distance_cost" = 1.0, "motion.derivative_cost" = 1.0 }
    normalize = true                      # divide each term by its median over groups
    [summary]
    metrics = ["success", "motion.distance_cost"]   # printed and plotted (summary.png)
    [episode]
    rerun = false                         # per-cell recording.rrd / video.mp4 (both off by default)
    video = false

Keys are dotted paths into the scenario's TOML document (``obstacles.1.center`` indexes an array
of tables).  They are applied to the parsed TOML dict *before* ``parse_scenario`` (the mechanism of
``qolo run --set``), so a bad key or value fails up front, before any cell runs, with a
``ScenarioError`` naming the sweep file, the scenario and the dotted key (the CLI exits with code 2).

``kind = "function"`` cells call ``function = "module:callable"`` with ``(params, seed)`` instead
of running an episode; ``params`` is the cell's overrides (``[set]`` + ``[grid]`` + ``[cases]``),
validated up front against ``callable.params_type`` (a frozen dataclass) when it has one.  The
shipped ``thesis_gain_grid.toml`` uses :func:`gain_grid_cell`: the 8³ = 512 stabilized-feedback
gain search of thesis §6.2.1 (Eq. 6.20–6.21, Fig. 6.16) on its Test 4 scenario (ideal unicycle +
the *modulated* DS of the three ellipses, 5 % input and Gaussian state noise, 25 s).  That is what
the thesis ran (its grid search is not a MuJoCo experiment); closed-loop MuJoCo cells of the same
gains are possible with ``pipeline.control.controller = "stabilized_feedback"`` and a
``pipeline.control.stabilized_feedback.k1/k2/k3`` grid (``thesis_gain_grid_closed_loop.toml``, a
2³ subset: 512 × 25 s MuJoCo episodes take ≈ 10 core-minutes more than the function form and
mix in actuator dynamics the thesis did not model).

Execution: every cell is independent.  The local backend is a ``ProcessPoolExecutor`` with the
"spawn" context (fresh interpreter, clean MuJoCo state; ``--workers`` default = usable cores;
``--workers 0`` runs in-process, for debugging); the Ray backend starts a local Ray instance, or
connects to ``--address``.  Both call the same :func:`execute_cell`, so metrics are identical for
the same seeds apart from wall-clock keys (``compute.*``, ``realtime_factor``, ``wall_time_s``,
``pipeline.fault_counts.deadline``).

Output layout (``--out``, default ``runs/sweeps/<name>``)::

    sweep.json            the spec as resolved (every cell's id and parameters)
    cells/<dir>/          one per cell: cell.json (parameters, status, attempt, timings),
                          metrics.json, trajectory.npz; traceback.txt when the cell failed
    results.csv|parquet   every cell's flattened metrics (one row per cell)
    groups.csv|parquet    mean, std, 95 % CI (Student t) per group = all parameters but the seed
    best.json, pareto.csv the best group by the objective, the Pareto front of its terms
    summary.txt, summary.png

Resumability: a cell is computed in ``cells/.tmp-*`` and renamed into place when done (failed
cells too, with ``status = "failed"`` and their traceback), so an interrupted sweep (Ctrl-C, a
killed worker or driver) loses nothing that finished.  A re-run skips cells whose ``cell.json``
says ``ok`` and retries failed and missing ones.  A cell's id is a hash of its kind, scenario name,
*effective* scenario document (after overrides, without the seed) or function params, and seed:
editing a scenario file recomputes exactly the cells it affects.  Directory names are readable:
``<scenario>__<key=value>...__s<seed>__<id>``.  A failing cell never aborts the sweep.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import importlib
import itertools
import json
import logging
import os
import re
import shutil
import socket
import time
import tomllib
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from experiments.io import atomic_write_text

from experiments.schema import (
    ScenarioError,
    apply_override,
    parse_dataclass,
    read_toml,
    resolve_named_file,
    shipped_files,
)

__all__ = [
    "SweepSpec",
    "Objective",
    "Cell",
    "SweepResult",
    "load_sweep",
    "parse_sweep",
    "resolve_sweep",
    "list_sweeps",
    "expand_cells",
    "execute_cell",
    "run_sweep",
    "run_sweep_cli",
    "GainGridParams",
    "gain_grid_cell",
    "WALL_CLOCK_KEYS",
]

log = logging.getLogger(__name__)

SWEEP_DIR = Path(__file__).resolve().parent / "sweeps"
#: Metrics that depend on the wall clock (differ between runs/backends); excluded from comparisons.
WALL_CLOCK_KEYS = ("compute", "realtime_factor", "wall_time_s", "pipeline.fault_counts.deadline")
_TOP_KEYS = {"name", "description", "kind", "scenarios", "function", "seeds", "set", "grid",
             "cases", "objective", "summary", "episode"}
_GENERATORS = ("linspace", "arange")
DEFAULT_SUMMARY = ("success", "collisions", "min_clearance_m", "target.mean_error_m",
                   "motion.distance_cost", "motion.derivative_cost")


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


def _canon(x: Any) -> str:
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
            if not isinstance(args[2], int) or args[2] < 1:
                raise ScenarioError(f"{where}: linspace count must be an integer >= 1")
            vals = np.linspace(args[0], args[1], args[2])
        else:
            if args[2] == 0:
                raise ScenarioError(f"{where}: arange step must not be 0")
            vals = np.arange(args[0], args[1], args[2])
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


def _import_callable(ref: str, source: str) -> Callable:
    mod, _, attr = ref.partition(":")
    if not mod or not attr:
        raise ScenarioError(f"{source}: function: expected 'package.module:callable', got {ref!r}")
    try:
        fn = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError) as exc:
        raise ScenarioError(f"{source}: function: cannot import {ref!r}: {exc}") from exc
    if not callable(fn):
        raise ScenarioError(f"{source}: function: {ref!r} is not callable")
    return fn


def parse_sweep(data: Mapping[str, Any], source: str) -> SweepSpec:
    """Validate a sweep document (structure only; :func:`expand_cells` validates every cell)."""
    from experiments.config import resolve_scenario

    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ScenarioError(f"{source}: {unknown[0]}: unknown key; allowed top-level keys: "
                            f"{', '.join(sorted(_TOP_KEYS))}")
    kw: Dict[str, Any] = {"source": source}
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise ScenarioError(f"{source}: name: expected a non-empty string of [A-Za-z0-9_.-], got {name!r}")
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
        ref = data.get("function")
        if not isinstance(ref, str):
            raise ScenarioError(f"{source}: function: expected 'package.module:callable'")
        _import_callable(ref, source)
        kw["function"] = ref
    if "seeds" in data:
        s = data["seeds"]
        if isinstance(s, int) and not isinstance(s, bool) and s >= 1:
            seeds = tuple(range(s))
        elif (isinstance(s, list) and s
              and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in s)):
            seeds = tuple(s)
            if len(set(seeds)) != len(seeds):
                raise ScenarioError(f"{source}: seeds: duplicate seeds {list(s)}")
        else:
            raise ScenarioError(f"{source}: seeds: expected a count >= 1 or a list of integers >= 0, got {s!r}")
        kw["seeds"] = seeds
    elif kind == "function":
        kw["seeds"] = (0,)
    for tbl in ("set", "grid", "objective", "summary", "episode"):
        if tbl in data and not isinstance(data[tbl], dict):
            raise ScenarioError(f"{source}: {tbl}: expected a table")
    fixed = dict(_flatten_table(data.get("set", {})))
    for k in fixed:
        if k == "seed":
            raise ScenarioError(f"{source}: set.seed: use the top-level 'seeds' list")
    kw["fixed_json"] = _canon(fixed)
    grid = []
    for k, v in _flatten_table(data.get("grid", {})):
        if k == "seed":
            raise ScenarioError(f"{source}: grid.seed: use the top-level 'seeds' list")
        if k in fixed:
            raise ScenarioError(f"{source}: grid.{k}: also in [set]")
        vals = _expand_values(v, f"{source}: grid.{k}")
        grid.append((k, _canon(vals)))
    kw["grid"] = tuple(grid)
    cases = data.get("cases", [])
    if not isinstance(cases, list) or not all(isinstance(c, dict) for c in cases):
        raise ScenarioError(f"{source}: cases: expected an array of tables ([[cases]])")
    flat_cases = []
    for i, c in enumerate(cases):
        fc = dict(_flatten_table(c))
        for k in fc:
            if k == "seed" or k in fixed or k in dict(grid):
                raise ScenarioError(f"{source}: cases[{i}].{k}: seed, or also in [set]/[grid]")
        flat_cases.append(fc)
    kw["cases_json"] = _canon(flat_cases)
    obj = data.get("objective", {})
    extra = sorted(set(obj) - {"terms", "normalize"})
    if extra:
        raise ScenarioError(f"{source}: objective.{extra[0]}: unknown key; allowed: terms, normalize")
    terms = obj.get("terms", {})
    if not isinstance(terms, dict):
        raise ScenarioError(f"{source}: objective.terms: expected a table {{metric = weight}}")
    tt = []
    for k, w in _flatten_table(terms):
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
    return SweepSpec(**kw)


# --------------------------------------------------------------------------- cells
def _fmt_value(v: Any) -> str:
    if isinstance(v, float):
        s = f"{v:.4g}"
    elif isinstance(v, (list, dict)):
        s = _canon(v)
    else:
        s = str(v)
    return re.sub(r"[^A-Za-z0-9_.+-]+", "-", s).strip("-") or "x"


def _dirname(scenario: str, params: Mapping[str, Any], varying: Sequence[str], seed: int, cid: str) -> str:
    parts = [re.sub(r"[^A-Za-z0-9_.-]+", "-", scenario)[:40]]
    for k in varying:
        if k in params:
            parts.append(f"{k.split('.')[-1]}={_fmt_value(params[k])}"[:32])
    parts += [f"s{seed}", cid]
    name = "__".join(parts)
    if len(name) > 200:
        name = "__".join([parts[0], f"s{seed}", cid])
    return name


def _variants(spec: SweepSpec) -> List[Dict[str, Any]]:
    grid = spec.grid_values()
    keys = [k for k, _ in grid]
    combos = list(itertools.product(*[v for _, v in grid])) if grid else [()]
    cases = spec.cases or [{}]
    out = []
    for case in cases:
        for combo in combos:
            p = dict(spec.fixed)
            p.update(case)
            p.update(zip(keys, combo))
            out.append(p)
    return out


def expand_cells(spec: SweepSpec) -> List[Cell]:
    """Every cell of the sweep, validated (``ScenarioError`` names the sweep file and key)."""
    from experiments.config import parse_scenario

    variants = _variants(spec)
    varying = [k for k, _ in spec.grid]
    varying += sorted({k for c in spec.cases for k in c} - set(varying))
    cells: List[Cell] = []
    if spec.kind == "function":
        fn = _import_callable(spec.function, spec.source)
        ptype = getattr(fn, "params_type", None)
        fname = spec.function.rpartition(":")[2]
        for p in variants:
            if ptype is not None:
                nested: Dict[str, Any] = {}
                for k, v in p.items():
                    apply_override(nested, k, v, spec.source)
                parse_dataclass(ptype, nested, "", spec.source)
            for seed in spec.seeds:
                cid = hashlib.sha1(_canon(["function", spec.function, p, seed]).encode()).hexdigest()[:10]
                cells.append(Cell("function", fname, _canon(p), seed, cid,
                                  _dirname(fname, p, varying, seed, cid),
                                  _canon({"function": spec.function, "params": p})))
        return _unique(cells, spec)
    for spath in spec.scenarios:
        try:
            base = tomllib.loads(Path(spath).read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"{spath}: cannot read scenario: {exc}") from exc
        for p in variants:
            doc = copy.deepcopy(base)
            where = f"{spec.source} [scenario {Path(spath).name}]"
            for k, v in p.items():
                apply_override(doc, k, v, where)
            scen = parse_scenario(doc, where)  # the whole tree, every grid value, up front
            seeds = spec.seeds if spec.seeds is not None else (scen.seed,)
            doc.pop("seed", None)
            for seed in seeds:
                cid = hashlib.sha1(_canon(["episode", scen.name, doc, seed]).encode()).hexdigest()[:10]
                cells.append(Cell("episode", scen.name, _canon(p), seed, cid,
                                  _dirname(scen.name, p, varying, seed, cid),
                                  _canon({"doc": doc, "source": f"{spath} + sweep {spec.name}",
                                          "rerun": spec.rerun, "video": spec.video})))
    return _unique(cells, spec)


def _unique(cells: List[Cell], spec: SweepSpec) -> List[Cell]:
    seen: Dict[str, Cell] = {}
    for c in cells:
        if c.cell_id in seen:
            log.warning("%s: duplicate cell %s (same effective parameters); run once",
                        spec.source, c.dirname)
            continue
        seen[c.cell_id] = c
    return list(seen.values())


# --------------------------------------------------------------------------- cell execution
def _read_cell_json(d: Path) -> Optional[Dict[str, Any]]:
    try:
        return json.loads((d / "cell.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def cell_done(cells_dir: Path, cell: Cell) -> bool:
    meta = _read_cell_json(cells_dir / cell.dirname)
    return bool(meta and meta.get("status") == "ok" and (cells_dir / cell.dirname / "metrics.json").is_file())


def execute_cell(cell_desc: Dict[str, Any], cells_dir: Optional[str], backend: str = "local") -> Dict[str, Any]:
    """Run one cell into ``cells_dir/<dir>`` atomically; never raises for a failing cell.

    Runs in a worker (process pool or Ray) or in-process.  The cell is computed in a hidden
    temporary directory and renamed into place when finished (ok or failed).  Returns the
    cell.json dict (``status`` "ok" or "failed", ``error``).  With ``cells_dir=None`` (Ray: the
    worker may be on another node) the cell is computed in a node-local temporary directory and
    its files are returned under ``"_files"`` ({name: bytes}) for the driver to publish.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    if cells_dir is None:
        import tempfile

        scratch = Path(tempfile.mkdtemp(prefix="qolo-cell-"))
        try:
            meta = execute_cell(cell_desc, str(scratch), backend)
            d = scratch / cell_desc["dir"]
            meta["_files"] = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}
            return meta
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    root = Path(cells_dir)
    final = root / cell_desc["dir"]
    prev = _read_cell_json(final) or {"attempt": cell_desc.get("prev_attempt", 0)}
    tmp = root / f".tmp-{cell_desc['id']}-{os.getpid()}-{time.monotonic_ns()}"
    tmp.mkdir(parents=True)
    payload = json.loads(cell_desc["payload"])
    meta = {k: cell_desc[k] for k in ("id", "dir", "kind", "scenario", "params", "seed")}
    meta.update(attempt=int(prev.get("attempt", 0)) + 1, backend=backend, host=socket.gethostname(),
                pid=os.getpid(), started=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    t0 = time.perf_counter()
    try:
        if cell_desc["kind"] == "episode":
            metrics = _run_episode_cell(payload, cell_desc["seed"], tmp)
        else:
            metrics = _run_function_cell(payload, cell_desc["seed"])
            _atomic_json(tmp / "metrics.json", metrics)
        meta.update(status="ok", error=None)
    except Exception as exc:  # noqa: BLE001 - recorded in the cell, never aborts the sweep
        tb = traceback.format_exc()
        (tmp / "traceback.txt").write_text(tb, encoding="utf-8")
        meta.update(status="failed", error=f"{type(exc).__name__}: {exc}")
        log.warning("cell %s failed: %s", cell_desc["dir"], meta["error"])
    meta["elapsed_s"] = time.perf_counter() - t0
    meta["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    _atomic_json(tmp / "cell.json", meta)
    _publish(tmp, final)
    return meta


def _atomic_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default))


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    return str(o)


def _publish(tmp: Path, final: Path) -> None:
    """Rename the finished temp dir over ``final`` (an old failed attempt is moved aside first)."""
    if final.exists():
        trash = final.with_name(f".old-{final.name}-{os.getpid()}-{time.monotonic_ns()}")
        os.replace(final, trash)
        os.replace(tmp, final)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(tmp, final)


def _run_episode_cell(payload: Mapping[str, Any], seed: int, out: Path) -> Dict[str, Any]:
    from experiments.config import parse_scenario
    from experiments.runner import run_episode

    scenario = parse_scenario(payload["doc"], payload["source"])
    res = run_episode(scenario, seed=seed, out_dir=out, video=payload.get("video", False),
                      rerun=payload.get("rerun", False), progress=False)
    return res.metrics


def _run_function_cell(payload: Mapping[str, Any], seed: int) -> Dict[str, Any]:
    fn = _import_callable(payload["function"], payload["function"])
    params = payload["params"]
    ptype = getattr(fn, "params_type", None)
    if ptype is not None:
        nested: Dict[str, Any] = {}
        for k, v in params.items():
            apply_override(nested, k, v, payload["function"])
        params = parse_dataclass(ptype, nested, "", payload["function"])
    out = fn(params, seed)
    if not isinstance(out, Mapping):
        raise TypeError(f"{payload['function']} returned {type(out).__name__}, expected a mapping")
    return dict(out)


# --------------------------------------------------------------------------- backends
def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _progress(total: int, initial: int, enabled: bool, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="cell", disable=not enabled,
                dynamic_ncols=True, smoothing=0.1)


def _run_local(todo: List[Dict[str, Any]], cells_dir: Path, workers: int, bar,
               max_pool_restarts: int = 20) -> List[Dict[str, Any]]:
    import multiprocessing

    results: List[Dict[str, Any]] = []
    if workers == 0:
        for c in todo:
            results.append(execute_cell(c, str(cells_dir), "inline"))
            bar.update(1)
        return results
    ctx = multiprocessing.get_context("spawn")
    pending = list(todo)
    restarts = 0
    suspects: set = set()
    while pending:
        # Cells in flight when a worker died run alone first, each in its own one-worker pool:
        # if that pool breaks too, the cell killed its worker and is recorded as failed.
        for c in [c for c in pending if c["id"] in suspects]:
            ex = ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_worker_init)
            try:
                meta = ex.submit(execute_cell, c, str(cells_dir), "local").result()
            except BrokenProcessPool:
                _clean_stale(cells_dir)
                meta = _record_crash(c, cells_dir)
            except BaseException:
                _terminate_pool(ex)
                raise
            ex.shutdown(wait=True)
            results.append(meta)
            pending.remove(c)
            suspects.discard(c["id"])
            bar.update(1)
        if not pending:
            break
        ex = ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=ctx,
                                 initializer=_worker_init)
        futs = {ex.submit(execute_cell, c, str(cells_dir), "local"): c for c in pending}
        broken = False
        try:
            not_done = set(futs)
            while not_done:
                done, not_done = wait(not_done, return_when=FIRST_COMPLETED)
                for f in done:
                    c = futs[f]
                    try:
                        results.append(f.result())
                        pending.remove(c)
                        bar.update(1)
                    except BrokenProcessPool:
                        broken = True
                    except Exception as exc:  # noqa: BLE001 - e.g. unpicklable result
                        log.warning("cell %s: worker error %s", c["dir"], exc)
                        results.append({**c, "status": "failed", "error": f"worker: {exc}"})
                        pending.remove(c)
                        bar.update(1)
        except BaseException:  # Ctrl-C: stop now; finished cells are already on disk
            _terminate_pool(ex)
            raise
        ex.shutdown(wait=True, cancel_futures=True)
        if broken:
            restarts += 1
            # A worker died (killed, segfault, OOM).  Finished cells are on disk; the cells that
            # were in flight left a .tmp-<id>-* dir: they become suspects, the others are retried.
            pending = [c for c in pending if not cell_done(cells_dir, _cell_from_desc(c))]
            suspects |= {c["id"] for c in pending if any(cells_dir.glob(f".tmp-{c['id']}-*"))}
            _clean_stale(cells_dir)
            if restarts > max_pool_restarts:
                log.error("process pool broke %d times; %d cells left for the next run",
                          restarts, len(pending))
                break
            if pending:
                log.warning("a worker process died; %d cells left (%d run alone first)",
                            len(pending), len(suspects))
    return results


_CRASH = ("worker process died while running this cell (alone, after dying once with it in "
          "flight): killed, crashed or out of memory")


def _record_crash(c: Dict[str, Any], cells_dir: Path, error: str = _CRASH,
                  backend: str = "local") -> Dict[str, Any]:
    """Write a failed cell whose worker process died while running it."""
    final = cells_dir / c["dir"]
    prev = _read_cell_json(final) or {}
    tmp = cells_dir / f".tmp-{c['id']}-{os.getpid()}-{time.monotonic_ns()}"
    tmp.mkdir(parents=True)
    meta = {k: c[k] for k in ("id", "dir", "kind", "scenario", "params", "seed")}
    meta.update(status="failed", attempt=int(prev.get("attempt", 0)) + 1, backend=backend, error=error)
    (tmp / "traceback.txt").write_text(meta["error"] + "\n", encoding="utf-8")
    _atomic_json(tmp / "cell.json", meta)
    _publish(tmp, final)
    log.warning("cell %s: %s", c["dir"], meta["error"])
    return meta


def _worker_init() -> None:
    """Workers ignore SIGINT: Ctrl-C is handled once, by the driver, which stops the pool."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _terminate_pool(ex: ProcessPoolExecutor) -> None:
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:  # in-flight cells are abandoned (their temp dirs are removed next run)
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


def _cell_from_desc(c: Dict[str, Any]) -> Cell:
    return Cell(c["kind"], c["scenario"], _canon(c["params"]), c["seed"], c["id"], c["dir"], c["payload"])


def _run_ray(todo: List[Dict[str, Any]], cells_dir: Path, address: Optional[str], workers: int,
             bar) -> List[Dict[str, Any]]:
    try:
        import ray
    except ImportError as exc:
        raise ScenarioError("--backend ray: ray is not installed (pip install 'qolo-testbed[ray]')") from exc
    started = False
    if not ray.is_initialized():
        root = str(Path(__file__).resolve().parents[1])
        runtime_env = {"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
                                    "PYTHONPATH": os.pathsep.join(
                                        [root, os.getcwd()] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}}
        if address:
            ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
        else:
            ray.init(address="local", num_cpus=workers, include_dashboard=False, runtime_env=runtime_env,
                     log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=2)(execute_cell)
        refs = {remote.remote({**c, "prev_attempt": (_read_cell_json(cells_dir / c["dir"]) or {}).get("attempt", 0)},
                              None, "ray"): c for c in todo}
        results: List[Dict[str, Any]] = []
        waiting = list(refs)
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            for r in done:
                c = refs[r]
                try:
                    meta = ray.get(r)
                    files = meta.pop("_files")
                    tmp = cells_dir / f".tmp-{c['id']}-{os.getpid()}-{time.monotonic_ns()}"
                    tmp.mkdir(parents=True)
                    for name in sorted(files, key=lambda n: n == "cell.json"):  # cell.json last
                        (tmp / name).write_bytes(files[name])
                    _publish(tmp, cells_dir / c["dir"])
                    results.append(meta)
                except Exception as exc:  # noqa: BLE001 - the worker died (after Ray's retries)
                    results.append(_record_crash(c, cells_dir, f"ray task failed: {type(exc).__name__}: {exc}", "ray"))
                bar.update(1)
        return results
    except BaseException:
        for r in list(refs):
            try:
                ray.cancel(r, force=True)
            except Exception:  # noqa: BLE001
                pass
        raise
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------- the sweep
@dataclass(frozen=True)
class SweepResult:
    spec: SweepSpec
    out_dir: Path
    cells: Tuple[Cell, ...]
    executed: Tuple[str, ...]  # ids run by this invocation
    skipped: Tuple[str, ...]  # ids already finished
    failed: Tuple[str, ...]  # ids whose status is failed after this invocation
    wall_time_s: float
    aggregate: Any = None  # experiments.aggregate.Aggregate


def _clean_stale(cells_dir: Path) -> None:
    for p in cells_dir.glob(".tmp-*"):
        shutil.rmtree(p, ignore_errors=True)
    for p in cells_dir.glob(".old-*"):
        shutil.rmtree(p, ignore_errors=True)


def run_sweep(
    spec: SweepSpec,
    out_dir: Optional[Path] = None,
    backend: str = "local",
    address: Optional[str] = None,
    workers: Optional[int] = None,
    progress: bool = False,
    aggregate: bool = True,
) -> SweepResult:
    """Run the missing/failed cells of ``spec`` and aggregate every finished cell."""
    from experiments.aggregate import aggregate_sweep

    if backend not in ("local", "ray"):
        raise ScenarioError(f"--backend: expected 'local' or 'ray', got {backend!r}")
    out = Path(out_dir) if out_dir is not None else Path("runs") / "sweeps" / spec.name
    cells = expand_cells(spec)
    cells_dir = out / "cells"
    cells_dir.mkdir(parents=True, exist_ok=True)
    _clean_stale(cells_dir)
    _atomic_json(out / "sweep.json", {
        "name": spec.name, "source": spec.source, "kind": spec.kind, "description": spec.description,
        "spec": dataclasses.asdict(spec), "cells": [c.describe() for c in cells]})
    skipped = [c for c in cells if cell_done(cells_dir, c)]
    todo_cells = [c for c in cells if c.cell_id not in {s.cell_id for s in skipped}]
    todo = [{**c.describe(), "payload": c.payload_json} for c in todo_cells]
    nworkers = _default_workers() if workers is None else int(workers)
    if nworkers < 0:
        raise ScenarioError(f"--workers: expected >= 0, got {nworkers}")
    log.info("sweep %s: %d cells, %d finished, %d to run on %s", spec.name, len(cells),
             len(skipped), len(todo), backend)
    t0 = time.perf_counter()
    bar = _progress(len(cells), len(skipped), progress, spec.name)
    try:
        if todo:
            if backend == "local":
                _run_local(todo, cells_dir, nworkers, bar)
            else:
                _run_ray(todo, cells_dir, address, max(1, nworkers), bar)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    failed = []
    for c in cells:
        meta = _read_cell_json(cells_dir / c.dirname)
        if not meta or meta.get("status") != "ok":
            failed.append(c.cell_id)
    agg = aggregate_sweep(spec, cells, out) if aggregate else None
    return SweepResult(spec, out, tuple(cells), tuple(c.cell_id for c in todo_cells),
                       tuple(c.cell_id for c in skipped), tuple(failed), wall, agg)


def run_sweep_cli(args: Any) -> int:
    """``qolo sweep``: run, then print the summary (the only function here that prints)."""
    from experiments.aggregate import summary_lines

    spec = load_sweep(resolve_sweep(args.spec))
    res = run_sweep(spec, Path(args.out) if args.out else None, backend=args.backend,
                    address=args.address, workers=args.workers, progress=not args.quiet)
    if not args.quiet:
        print(f"sweep              {spec.name} ({spec.source})")
        print(f"cells              {len(res.cells)}: {len(res.executed)} run now, "
              f"{len(res.skipped)} already finished, {len(res.failed)} failed "
              f"({res.wall_time_s:.1f} s wall, backend {args.backend})")
        for line in summary_lines(res.aggregate):
            print(line)
        print(f"outputs            {res.out_dir}/ (results.csv, groups.csv, summary.png, cells/)")
    return 1 if res.failed else 0


# --------------------------------------------------------------------------- thesis gain grid
@dataclass(frozen=True)
class GainGridParams:
    """One cell of the §6.2.1 gain grid search (Test 4 scenario; see :func:`gain_grid_cell`).

    ``ds``: "modulated" (the three ellipses of Test 4, as in the thesis) or "linear" (obstacle-
    free).  ``noise``: the thesis's 5 % input noise and N(0, (0.03, 0.03, 0.04)) state noise.
    """

    k1: float = 1.5
    k2: float = 1.8
    k3: float = 2.5
    ds: str = "modulated"
    noise: bool = True
    duration_s: float = 25.0
    lookahead_s: float = 0.05

    def __post_init__(self) -> None:
        if self.ds not in ("modulated", "linear"):
            raise ValueError("ds: must be 'modulated' or 'linear'")
        if self.duration_s <= 0:
            raise ValueError("duration_s: must be > 0")


#: Test 4 ellipses (centre, semi-axes), thesis §6.2.1 (= experiments/scenarios/thesis_ch6_static_ellipses).
TEST4_ELLIPSES = (((3.5, 0.1), (0.3, 0.4)), ((7.0, -1.0), (0.3, 0.7)), ((2.0, 0.0), (0.7, 0.3)))


def _modulated_test4_ds(goal, max_speed: float) -> Callable[[np.ndarray], np.ndarray]:
    from pipeline.planning.config import ModulationConfig
    from pipeline.planning.modulation import linear_ds, modulated_velocity, saturate

    centers = np.array([c for c, _ in TEST4_ELLIPSES], float)
    axes = np.array([a for _, a in TEST4_ELLIPSES], float)
    angles = np.zeros(len(centers))
    cfg = ModulationConfig(max_speed_mps=max_speed)
    goal = np.asarray(goal, float)

    def ds(p: np.ndarray) -> np.ndarray:
        f = saturate(linear_ds(p, goal), max_speed)
        return np.asarray(modulated_velocity(p, f, centers, axes, angles, config=cfg,
                                             attractor=goal).velocity, float)

    return ds


def gain_grid_cell(params: GainGridParams, seed: int) -> Dict[str, Any]:
    """One stabilized-feedback cell of the thesis's 8³ grid search (§6.2.1 Test 4, Fig. 6.16).

    Calls :func:`pipeline.control.stabilized_feedback.grid_search` on the one-cell subset
    (k1, k2, k3) with the Test 4 scenario (start [0, −0.5, 0], goal [10, 0], 25 s, dt 0.05, the
    modulated DS of the three ellipses, noise seeded by ``seed``).  Returns ``k1..k3``, the grid
    ``index`` (i1·64 + i2·8 + i3 when the gains are thesis grid values, else −1),
    ``distance_cost``, ``derivative_cost`` (Eq. 6.20–6.21) and ``final_distance_m``.
    """
    from pipeline.control.stabilized_feedback import GRID_VALUES, GridScenario, grid_search

    sc = GridScenario(duration_s=params.duration_s, lookahead_s=params.lookahead_s,
                      input_noise_fraction=0.05 if params.noise else 0.0,
                      state_noise_sigma=(0.03, 0.03, 0.04) if params.noise else None, seed=int(seed))
    ds = _modulated_test4_ds(sc.goal, sc.max_speed_mps) if params.ds == "modulated" else None
    row = grid_search(cells=[(params.k1, params.k2, params.k3)], scenario=sc, ds=ds)[0]
    idx = [_grid_index(k, GRID_VALUES) for k in (params.k1, params.k2, params.k3)]
    m = len(GRID_VALUES)
    row["index"] = idx[0] * m * m + idx[1] * m + idx[2] if min(idx) >= 0 else -1
    return {k: (float(v) if k != "index" else int(v)) for k, v in row.items()}


gain_grid_cell.params_type = GainGridParams  # type: ignore[attr-defined]


def _grid_index(v: float, values: Sequence[float]) -> int:
    for i, g in enumerate(values):
        if abs(g - v) <= 1e-9 * max(1.0, abs(g)):
            return i
    return -1
