"""Sweep cells: the grid expanded into cells (ids, folder names) and one cell's execution.

A cell is computed in a scratch folder and renamed into place when done (``execute_cell``);
both backends (``experiments.sweep_backends``) call the same function.  A finished cell records
the hash of what it computed and of every file it wrote; ``verify_cell`` checks them before the
cell is trusted (skipped on a re-run, averaged).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import logging
import os
import re
import shutil
import socket
import time
import traceback
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

from experiments.fingerprint import fingerprint
from experiments.io import atomic_write_json, replace_dir
from experiments.schema import (
    ScenarioError,
    apply_override,
    parse_dataclass,
    read_toml,
)
from experiments.sweep_spec import Cell, SweepSpec, canonical, import_callable

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- cells
def _fmt_value(v: Any) -> str:
    if isinstance(v, float):
        s = f"{v:.4g}"
    elif isinstance(v, (list, dict)):
        s = canonical(v)
    else:
        s = str(v)
    return re.sub(r"[^A-Za-z0-9_.+-]+", "-", s).strip("-") or "x"


def _dirname(scenario: str, params: Mapping[str, Any], varying: Sequence[str], seed: int, cid: str) -> str:
    # Never hidden: hidden entries of cells/ are scratch (``clean_stale`` removes them).
    parts = [re.sub(r"[^A-Za-z0-9_.-]+", "-", scenario)[:40].lstrip(".") or "x"]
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
        fn = import_callable(spec.function, spec.source)
        ptype = getattr(fn, "params_type", None)
        fname = spec.function.rpartition(":")[2]
        for p in variants:
            if ptype is not None:
                nested: Dict[str, Any] = {}
                for k, v in p.items():
                    apply_override(nested, k, v, spec.source)
                parse_dataclass(ptype, nested, "", spec.source)
            for seed in spec.seeds:
                cid = hashlib.sha1(canonical(["function", spec.function, p, seed]).encode()).hexdigest()[:10]
                cells.append(Cell("function", fname, canonical(p), seed, cid,
                                  _dirname(fname, p, varying, seed, cid),
                                  canonical({"function": spec.function, "params": p})))
        return _unique(cells, spec)
    for spath in spec.scenarios:
        try:
            base = read_toml(Path(spath), "scenario")  # bounded size and depth
        except ScenarioError as exc:
            raise ScenarioError(f"{spec.source}: scenarios: {spath}: cannot read scenario: {exc}") from exc
        for p in variants:
            doc = copy.deepcopy(base)
            where = f"{spec.source} [scenario {Path(spath).name}]"
            for k, v in p.items():
                apply_override(doc, k, v, where)
            scen = parse_scenario(doc, where)  # the whole tree, every grid value, up front
            seeds = spec.seeds if spec.seeds is not None else (scen.seed,)
            doc.pop("seed", None)
            for seed in seeds:
                cid = hashlib.sha1(canonical(["episode", scen.name, doc, seed]).encode()).hexdigest()[:10]
                cells.append(Cell("episode", scen.name, canonical(p), seed, cid,
                                  _dirname(scen.name, p, varying, seed, cid),
                                  canonical({"doc": doc, "source": f"{spath} + sweep {spec.name}",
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
def read_cell_json(d: Path) -> Optional[Dict[str, Any]]:
    try:
        return json.loads((d / "cell.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _sha1(path: Path) -> str:
    h = hashlib.sha1()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def payload_digest(payload_json: str) -> str:
    """The hash of what a cell computes (effective scenario document or function params)."""
    return hashlib.sha1(payload_json.encode()).hexdigest()


#: ``verify_cell``'s reason for a cell computed by other code, libraries or configuration.
STALE = "stale: computed by other code, libraries or configuration (fingerprint differs)"


def verify_cell(cells_dir: Path, cell: Cell) -> Optional[str]:
    """None when ``cells_dir/<dir>`` holds this cell finished and intact, else why not.

    Intact: cell.json parses, says ``ok`` and matches the spec's cell (id, kind, seed, parameters,
    the payload's hash), carries the fingerprint this process would compute it with
    (:mod:`experiments.fingerprint`: else :data:`STALE`), every file it lists has the recorded
    SHA-1, and metrics.json parses to a table of this seed.  Anything else is recomputed, never
    trusted.
    """
    d = cells_dir / cell.dirname
    if not d.is_dir():
        return "missing"
    meta = read_cell_json(d)
    if not isinstance(meta, dict):
        return "cell.json missing or unreadable"
    if meta.get("status") != "ok":
        return f"status {meta.get('status')!r}"
    expected = {"id": cell.cell_id, "kind": cell.kind, "seed": cell.seed, "params": cell.params,
                "payload_sha1": payload_digest(cell.payload_json)}
    for key, want in expected.items():
        if meta.get(key) != want:
            return f"cell.json {key} does not match the sweep's cell"
    if meta.get("fingerprint") != fingerprint(cell.payload_json):
        return STALE
    files = meta.get("files")
    if not isinstance(files, dict) or "metrics.json" not in files:
        return "cell.json lists no files"
    for name, digest in files.items():
        p = d / str(name)
        if not p.is_file() or _sha1(p) != digest:
            return f"{name} missing or changed since the cell finished"
    try:
        metrics = json.loads((d / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return f"metrics.json unreadable: {exc}"
    if not isinstance(metrics, dict):
        return "metrics.json is not a table"
    if cell.kind == "episode" and metrics.get("seed") != cell.seed:
        return "metrics.json is of another seed"
    return None


def cell_done(cells_dir: Path, cell: Cell) -> bool:
    return verify_cell(cells_dir, cell) is None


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
    prev = read_cell_json(final) or {"attempt": cell_desc.get("prev_attempt", 0)}
    tmp = root / f".tmp-{cell_desc['id']}-{os.getpid()}-{time.monotonic_ns()}"
    tmp.mkdir(parents=True)
    payload = json.loads(cell_desc["payload"])
    fp = fingerprint(cell_desc["payload"])  # what this worker computes it with, before it runs
    meta = {k: cell_desc[k] for k in ("id", "dir", "kind", "scenario", "params", "seed")}
    meta.update(attempt=int(prev.get("attempt", 0)) + 1, backend=backend, host=socket.gethostname(),
                pid=os.getpid(), started=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    t0 = time.perf_counter()
    try:
        if cell_desc["kind"] == "episode":
            metrics = _run_episode_cell(payload, cell_desc["seed"], tmp)
        else:
            metrics = _run_function_cell(payload, cell_desc["seed"])
            write_json(tmp / "metrics.json", metrics)
        meta.update(status="ok", error=None)
    except Exception as exc:  # noqa: BLE001 - recorded in the cell, never aborts the sweep
        tb = traceback.format_exc()
        (tmp / "traceback.txt").write_text(tb, encoding="utf-8")
        meta.update(status="failed", error=f"{type(exc).__name__}: {exc}")
        log.warning("cell %s failed: %s", cell_desc["dir"], meta["error"])
    meta["elapsed_s"] = time.perf_counter() - t0
    meta["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    meta["payload_sha1"] = payload_digest(cell_desc["payload"])
    meta["fingerprint"] = fp
    meta["files"] = {p.name: _sha1(p) for p in sorted(tmp.iterdir()) if p.is_file()}
    write_json(tmp / "cell.json", meta)
    replace_dir(tmp, final)
    return meta


def write_json(path: Path, obj: Any) -> None:
    """Strict JSON (a non-finite number is written as null; experiments.io), atomically."""
    atomic_write_json(path, obj, default=str)


def _run_episode_cell(payload: Mapping[str, Any], seed: int, out: Path) -> Dict[str, Any]:
    from experiments.config import parse_scenario
    from experiments.runner import run_episode

    scenario = parse_scenario(payload["doc"], payload["source"])
    res = run_episode(scenario, seed=seed, out_dir=out, video=payload.get("video", False),
                      rerun=payload.get("rerun", False), progress=False)
    return res.metrics


def _run_function_cell(payload: Mapping[str, Any], seed: int) -> Dict[str, Any]:
    fn = import_callable(payload["function"], payload["function"])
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


def clean_stale(cells_dir: Path) -> None:
    """Remove every hidden entry of ``cells/``: scratch folders (``.tmp-*``, an episode's own
    scratch and lock) of cells whose worker died.  Only called while no worker runs."""
    for p in cells_dir.glob(".*"):
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
