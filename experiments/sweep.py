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
    pipeline.control.controller = "go_to_goal"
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
validated up front against ``callable.params_type`` (a frozen dataclass) when it has one, and the
objective's terms against ``callable.metric_names`` (required for an objective).  Sweep files are
code, like a Makefile: the callable must be in the project's packages or a local module, never the
standard library or an installed package (``experiments.sweep_spec.check_function_ref``), and is
imported only once the rest of the file is valid.  The
shipped ``thesis_gain_grid.toml`` uses :func:`experiments.gain_grid.gain_grid_cell`: the 8³ = 512 stabilized-feedback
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
cells too, with ``status = "failed"`` and their traceback), so an interrupted sweep (Ctrl-C: the
pool is stopped at once, exit 130; a killed worker or driver) loses nothing that finished.  A
re-run skips the cells that verify (``cell.json`` says ``ok`` and matches the cell, carries the
fingerprint of this code, these libraries and this configuration (:mod:`experiments.fingerprint`),
every file has the SHA-1 recorded when it finished, metrics.json parses:
``experiments.sweep_cells.verify_cell``) and recomputes failed, missing, stale (counted in the
log and the summary) and corrupted ones.  One driver at a time writes a sweep folder (``.sweep.lock``, an
``flock``: a second ``qolo sweep`` on it exits 2), and workers die with their driver (Linux
``PR_SET_PDEATHSIG``), so a killed sweep leaves nothing computing.  A group whose mean is over
fewer seeds than the sweep asked for is marked incomplete in ``groups.csv`` and the summary, and
takes no part in the best group and the Pareto front.

Every number of a sweep file must be finite (a ``nan`` is a bad input, exit 2), a dotted key is
given once (``"a.b"`` and bare ``a.b`` are one key), seeds are in [0, 2^63), objective metrics
exist, and a sweep has at most ``MAX_CELLS`` cells.  A cell's id is a hash of its kind, scenario name,
*effective* scenario document (after overrides, without the seed) or function params, and seed:
editing a scenario file recomputes exactly the cells it affects.  Directory names are readable:
``<scenario>__<key=value>...__s<seed>__<id>``.  A failing cell never aborts the sweep.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Tuple

from experiments.gain_grid import GainGridParams, gain_grid_cell
from experiments.io import FolderLock
from experiments.schema import (
    ScenarioError,
)
from experiments.sweep_backends import default_workers, progress_bar, run_local, run_ray
from experiments.sweep_cells import (
    STALE,
    cell_done,
    clean_stale,
    execute_cell,
    expand_cells,
    verify_cell,
    write_json,
)
from experiments.sweep_spec import (
    WALL_CLOCK_KEYS,
    Cell,
    Objective,
    SweepSpec,
    list_sweeps,
    load_sweep,
    parse_sweep,
    resolve_sweep,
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
    stale: Tuple[str, ...] = ()  # ids recomputed because their fingerprint differed


def run_sweep(
    spec: SweepSpec,
    out_dir: Optional[Path] = None,
    backend: str = "local",
    address: Optional[str] = None,
    workers: Optional[int] = None,
    progress: bool = False,
    aggregate: bool = True,
    reuse: bool = True,
) -> SweepResult:
    """Run the missing, failed and stale cells of ``spec`` (every cell when ``reuse`` is false)
    and aggregate every finished cell."""
    if backend not in ("local", "ray"):
        raise ScenarioError(f"--backend: expected 'local' or 'ray', got {backend!r}")
    nworkers = check_workers(workers)
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        raise ScenarioError("--backend ray: ray is not installed (pip install 'qolo-testbed[ray]')")
    out = Path(out_dir) if out_dir is not None else Path("runs") / "sweeps" / spec.name
    cells = expand_cells(spec)  # every cell validated before anything is written
    # One driver per sweep folder: a second is refused (FolderBusyError), so no cell is computed
    # twice at once; the lock dies with its holder, whose workers die with it.
    with FolderLock(out / "sweep"):
        return _run_locked(spec, cells, out, backend, address, nworkers, progress, aggregate, reuse)


def check_workers(workers: Optional[int]) -> int:
    """``--workers``: None (every usable core) or a count >= 0 (0 runs the cells in-process)."""
    if workers is None:
        return default_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise ScenarioError(f"--workers: expected an integer >= 0, got {workers!r}")
    return workers


def _run_locked(spec: SweepSpec, cells, out: Path, backend: str, address: Optional[str],
                nworkers: int, progress: bool, aggregate: bool, reuse: bool) -> SweepResult:
    from experiments.aggregate import aggregate_sweep

    cells_dir = out / "cells"
    cells_dir.mkdir(parents=True, exist_ok=True)
    clean_stale(cells_dir)
    write_json(out / "sweep.json", {
        "name": spec.name, "source": spec.source, "kind": spec.kind, "description": spec.description,
        "spec": dataclasses.asdict(spec), "cells": [c.describe() for c in cells]})
    skipped, todo_cells, stale = [], [], []
    for c in cells:
        reason = verify_cell(cells_dir, c) if reuse else "missing"
        if reason is None:
            skipped.append(c)
            continue
        if reason == STALE:
            stale.append(c)
        elif reason != "missing":
            log.warning("cell %s: %s; computing it again", c.dirname, reason)
        todo_cells.append(c)
    if stale:  # one line, not one per cell: after a code change every cell is stale
        log.warning("sweep %s: %d finished cells are stale (computed by other code, libraries or "
                    "configuration); computing them again", spec.name, len(stale))
    # Seed by seed (each seed's cells in file order): an interrupted sweep has every group at
    # about the same number of seeds instead of the first scenarios complete and the rest empty.
    rank = {s: i for i, s in enumerate(dict.fromkeys(c.seed for c in cells))}
    todo_cells.sort(key=lambda c: rank[c.seed])
    todo = [{**c.describe(), "payload": c.payload_json} for c in todo_cells]
    log.info("sweep %s: %d cells, %d finished, %d to run on %s", spec.name, len(cells),
             len(skipped), len(todo), backend)
    t0 = time.perf_counter()
    bar = progress_bar(len(cells), len(skipped), progress, spec.name)
    try:
        if todo:
            if backend == "local":
                run_local(todo, cells_dir, nworkers, bar)
            else:
                run_ray(todo, cells_dir, address, max(1, nworkers), bar)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    failed = [c.cell_id for c in cells if not cell_done(cells_dir, c)]
    agg = aggregate_sweep(spec, cells, out) if aggregate else None
    return SweepResult(spec, out, tuple(cells), tuple(c.cell_id for c in todo_cells),
                       tuple(c.cell_id for c in skipped), tuple(failed), wall, agg,
                       tuple(c.cell_id for c in stale))


def run_sweep_cli(args: Any) -> int:
    """``qolo sweep``: run, then print the summary (the only function here that prints)."""
    from experiments.aggregate import summary_lines

    spec = load_sweep(resolve_sweep(args.spec))
    res = run_sweep(spec, Path(args.out) if args.out else None, backend=args.backend,
                    address=args.address, workers=args.workers, progress=not args.quiet)
    if not args.quiet:
        print(f"sweep              {spec.name} ({spec.source})")
        print(f"cells              {len(res.cells)}: {len(res.executed)} run now, "
              f"{len(res.skipped)} already finished, {len(res.stale)} stale recomputed, "
              f"{len(res.failed)} failed "
              f"({res.wall_time_s:.1f} s wall, backend {args.backend})")
        for line in summary_lines(res.aggregate):
            print(line)
        print(f"outputs            {res.out_dir}/ (results.csv, groups.csv, summary.png, cells/)")
    return 1 if res.failed else 0
