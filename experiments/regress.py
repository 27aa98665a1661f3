"""Statistical regression gates: a suite of scenarios × seeds compared with a committed baseline.

``qolo regress [SUITE] [--baseline FILE] [--update] [--resume] [--out DIR] [--workers N] [--set KEY=VALUE]``

Every run is computed afresh; ``--resume`` reuses the finished runs in ``--out`` whose fingerprint
(code, numerics libraries, configuration: :mod:`experiments.fingerprint`) is this one's.  The
baseline must be of the suite (its name, seeds and cases, every gated metric at every seed, each a
finite number or null) and a suite's ``baseline`` must lie in the suite's folder; a gate names a
metric episodes write.  Suite files are code, like a Makefile: their scenarios are run.

Suite file (TOML; shipped ones in ``experiments/suites/``, resolvable by name)::

    name = "default"
    description = "thesis, crowd and fault scenarios"
    seeds = 5                          # or a list [0, 3, 7]; every case runs every seed
    baseline = "default.baseline.json" # beside the suite file, unless --baseline

    [[cases]]
    scenario = "thesis_ch6_static_ellipses"   # a shipped name or a path (relative to this file)
    set = { duration_s = 15.0 }               # overrides, as ``qolo run --set``

    [gates."target.mean_error_m"]      # optional: replaces/extends the default gates
    better = "lower"                   # "lower" or "higher" is better
    abs_margin = 0.05                  # practical margin δ = abs_margin + rel_margin·|baseline mean|
    rel_margin = 0.10

Statistics.  Runs are deterministic for a seed (the deadline is judged on modelled compute time),
so on the same code and the same library versions every value equals its baseline.  A change of
code or of a library's numerics moves the closed loop, and the seed-to-seed spread says how much
a mean moves by chance.  For each case and gated metric, with the baseline and the new values
paired by seed (``d_i = now_i − base_i``, signed so that ``d > 0`` is worse):

* **regression** when the mean worsening exceeds the practical margin δ *and* is significant:
  the one-sided paired t-test of ``mean(d) > 0`` has p < α = 0.05 (when every ``d_i`` is equal the
  test is exact: worse by more than δ is a regression);
* **improvement** symmetrically (better by more than δ, significant) — reported, never a failure;
* otherwise **pass** (the change is within δ or within the spread), or **n/a** when the metric does
  not apply to the scenario (e.g. no target) in either run.

The report gives, per row, the baseline and new means, the mean difference with its 95 % t
interval, δ, p and the verdict.  Exit code 1 when any row is a regression, else 0; bad input 2.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from experiments.fingerprint import library_versions
from experiments.schema import (
    ScenarioError,
    read_json,
    read_toml,
    resolve_named_file,
    shipped_files,
)
from experiments.sweep_spec import flatten_table, is_episode_metric
from sim.constants import SAFE_NAME, SAFE_NAME_RULE

__all__ = [
    "ALPHA",
    "DEFAULT_GATES",
    "Gate",
    "Row",
    "Suite",
    "SuiteCase",
    "compare",
    "load_suite",
    "run_regress",
]

log = logging.getLogger(__name__)

SUITE_DIR = Path(__file__).resolve().parent / "suites"
ALPHA = 0.05


@dataclass(frozen=True)
class Gate:
    """One gated metric: which direction is better and the practical margin δ."""

    metric: str
    better: str = "lower"
    abs_margin: float = 0.0
    rel_margin: float = 0.0

    def __post_init__(self) -> None:
        if self.better not in ("lower", "higher"):
            raise ValueError(f"gates.{self.metric}.better: expected 'lower' or 'higher'")
        for k in ("abs_margin", "rel_margin"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"gates.{self.metric}.{k}: expected a finite number >= 0, got {v!r}")
        if self.abs_margin == 0 and self.rel_margin == 0:
            raise ValueError(f"gates.{self.metric}: abs_margin or rel_margin must be > 0")

    def margin(self, baseline_mean: float) -> float:
        return self.abs_margin + self.rel_margin * abs(baseline_mean)


#: What the default suite gates, with margins that a real behavioural change exceeds and a
#: change of round-off does not (measured on the shipped suite: see docs/sweeps.md).
DEFAULT_GATES: Tuple[Gate, ...] = (
    Gate("success", "higher", abs_margin=0.2),
    Gate("collisions", "lower", abs_margin=1.0, rel_margin=0.25),
    Gate("min_clearance_m", "higher", abs_margin=0.05),
    Gate("target.mean_error_m", "lower", abs_margin=0.05, rel_margin=0.10),
    Gate("target.p95_error_m", "lower", abs_margin=0.10, rel_margin=0.10),
    Gate("goal.time_to_goal_s", "lower", abs_margin=0.5, rel_margin=0.05),
    Gate("motion.derivative_cost", "lower", abs_margin=1.0, rel_margin=0.15),
    Gate("solver_failures", "lower", abs_margin=2.0, rel_margin=0.25),
)


@dataclass(frozen=True)
class SuiteCase:
    """One scenario of a suite with its overrides (``qolo run --set`` semantics)."""

    case_id: str
    scenario: str  # resolved path
    overrides: Tuple[Tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class Suite:
    name: str
    source: str
    description: str = ""
    seeds: Tuple[int, ...] = (0, 1, 2, 3, 4)
    cases: Tuple[SuiteCase, ...] = ()
    gates: Tuple[Gate, ...] = DEFAULT_GATES
    baseline: Optional[str] = None  # resolved path


@dataclass(frozen=True)
class Row:
    """One line of the report: a case's gated metric, baseline vs now."""

    case: str
    metric: str
    baseline_mean: Optional[float]
    now_mean: Optional[float]
    diff_mean: Optional[float]
    diff_ci95: Optional[Tuple[float, float]]
    margin: Optional[float]
    p_value: Optional[float]
    n: int
    verdict: str  # pass | regression | improvement | n/a | missing


_SUITE_KEYS = {"name", "description", "seeds", "baseline", "cases", "gates"}
#: A suite's name and a case's id name folders (``runs/regress/<suite>``, ``OUT/runs/<id>``).
_SAFE = re.compile(SAFE_NAME)


def list_suites() -> Dict[str, Path]:
    return shipped_files(SUITE_DIR)


def _seeds(value: Any, source: str) -> Tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= 1000:
        return tuple(range(value))
    if (isinstance(value, list) and value and len(value) <= 1000
            and all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**32 for s in value)
            and len(set(value)) == len(value)):
        return tuple(value)
    raise ScenarioError(f"{source}: seeds: expected a count in [1, 1000] or a list of distinct "
                        f"integers in [0, 2^32), got {value!r}")


def load_suite(name_or_path: str) -> Suite:
    """Parse and validate a suite file, including every case's scenario with its overrides."""
    from experiments.config import load_scenario, resolve_scenario

    path = resolve_named_file(name_or_path, SUITE_DIR, "suite")
    source = str(path)
    data = read_toml(path, "suite")
    unknown = sorted(set(data) - _SUITE_KEYS)
    if unknown:
        raise ScenarioError(f"{source}: {unknown[0]}: unknown key; allowed: {', '.join(sorted(_SUITE_KEYS))}")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not _SAFE.fullmatch(name):
        raise ScenarioError(f"{source}: name: expected {SAFE_NAME_RULE}, got {name!r}")
    seeds = _seeds(data.get("seeds", 5), source)
    raw_cases = data.get("cases")
    if not isinstance(raw_cases, list) or not raw_cases:
        raise ScenarioError(f"{source}: cases: expected a non-empty array of tables ([[cases]])")
    cases: List[SuiteCase] = []
    for i, c in enumerate(raw_cases):
        where = f"cases[{i}]"
        if not isinstance(c, dict) or set(c) - {"scenario", "set", "id"}:
            raise ScenarioError(f"{source}: {where}: expected a table with scenario, set, id")
        if not isinstance(c.get("scenario"), str):
            raise ScenarioError(f"{source}: {where}.scenario: expected a scenario name or path")
        overrides = c.get("set", {})
        if not isinstance(overrides, dict):
            raise ScenarioError(f"{source}: {where}.set: expected a table of dotted keys")
        scen = c["scenario"]
        rel = path.parent / scen
        scen_path = resolve_scenario(str(rel) if rel.is_file() else scen)
        pairs = tuple(sorted(flatten_table(overrides, source, f"{where}.set").items()))
        try:
            sc = load_scenario(scen_path, list(pairs))
        except ScenarioError as exc:
            raise ScenarioError(f"{source}: {where}: {exc}") from None
        case_id = c.get("id", sc.name)
        # the id names the case's folder (OUT/runs/<id>) and its sweep: one safe path component
        if not isinstance(case_id, str) or not _SAFE.fullmatch(case_id):
            raise ScenarioError(f"{source}: {where}.id: expected {SAFE_NAME_RULE}, got {case_id!r}")
        if any(x.case_id == case_id for x in cases):
            raise ScenarioError(f"{source}: {where}.id: {case_id!r} is the id of an earlier case; "
                                "give each case a unique id")
        cases.append(SuiteCase(case_id, str(scen_path), pairs))
    gates = {g.metric: g for g in DEFAULT_GATES}
    raw_gates = data.get("gates", {})
    if not isinstance(raw_gates, dict):
        raise ScenarioError(f"{source}: gates: expected a table of metric tables")
    for metric, g in raw_gates.items():
        if not is_episode_metric(metric):
            raise ScenarioError(f"{source}: gates.{metric}: unknown metric (not in an episode's "
                                "metrics.json)")
        if not isinstance(g, dict) or set(g) - {"better", "abs_margin", "rel_margin"}:
            raise ScenarioError(f"{source}: gates.{metric}: expected better, abs_margin, rel_margin")
        try:
            gates[metric] = Gate(metric, **g)
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f"{source}: {exc}") from None
    baseline = data.get("baseline", f"{name}.baseline.json")
    if not isinstance(baseline, str) or not baseline.endswith(".json"):
        raise ScenarioError(f"{source}: baseline: expected a .json file name, got {baseline!r}")
    # --update writes it: it stays inside the suite's folder (another path: --baseline FILE)
    folder = path.parent.resolve()
    base_path = (folder / baseline).resolve()
    if not base_path.is_relative_to(folder) or base_path == folder:
        raise ScenarioError(f"{source}: baseline: {baseline!r} resolves outside the suite's folder "
                            f"{folder}; name a file in it (or give --baseline FILE)")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(f"{source}: description: expected a string")
    return Suite(name, source, description, seeds, tuple(cases), tuple(gates.values()),
                 str(base_path))


def _lookup(metrics: Mapping[str, Any], dotted: str) -> Optional[float]:
    node: Any = metrics
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    if isinstance(node, bool):
        return float(node)
    if isinstance(node, (int, float)) and math.isfinite(node):
        return float(node)
    return None


# ---------------------------------------------------------------------------------- running
def suite_sweeps(suite: Suite, extra: Sequence[Tuple[str, Any]] = ()) -> List[Tuple[SuiteCase, Any]]:
    """Every case's sweep spec, each expanded (so validated) before any case runs."""
    from experiments.sweep import expand_cells, parse_sweep

    out = []
    for case in suite.cases:
        overrides = dict(case.overrides)
        overrides.update(dict(extra))
        spec = parse_sweep({"name": f"{suite.name}-{case.case_id}"[:100], "scenarios": [case.scenario],
                            "seeds": list(suite.seeds), "set": overrides}, suite.source)
        expand_cells(spec)
        out.append((case, spec))
    return out


def run_suite(suite: Suite, out_dir: Path, workers: Optional[int] = None,
              extra: Sequence[Tuple[str, Any]] = (), progress: bool = False, resume: bool = False
              ) -> Dict[str, Dict[str, Dict[int, Optional[float]]]]:
    """Run every case × seed (as sweeps under ``out_dir/runs``) and return
    ``{case: {metric: {seed: value}}}`` for the gated metrics.

    Every run is computed afresh, unless ``resume``: then a finished run is reused when its
    fingerprint (code, libraries, configuration: :mod:`experiments.fingerprint`) is this one's.
    """
    from experiments.sweep import run_sweep

    values: Dict[str, Dict[str, Dict[int, Optional[float]]]] = {}
    for case, spec in suite_sweeps(suite, extra):
        res = run_sweep(spec, out_dir / "runs" / case.case_id, workers=workers, progress=progress,
                        aggregate=False, reuse=resume)
        if res.failed:
            raise RuntimeError(f"{case.case_id}: {len(res.failed)} run(s) failed; see "
                               f"{res.out_dir / 'cells'} (traceback.txt)")
        per_metric: Dict[str, Dict[int, Optional[float]]] = {g.metric: {} for g in suite.gates}
        for cell in res.cells:
            m = json.loads((res.out_dir / "cells" / cell.dirname / "metrics.json").read_text())
            for g in suite.gates:
                per_metric[g.metric][cell.seed] = _lookup(m, g.metric)
        values[case.case_id] = per_metric
    return values


# ------------------------------------------------------------------------------ statistics
def compare(gate: Gate, case: str, base: Mapping[int, Optional[float]],
            now: Mapping[int, Optional[float]], alpha: float = ALPHA) -> Row:
    """The verdict for one case's metric (module docstring: paired one-sided t-test + margin)."""
    seeds = sorted(set(base) & set(now))
    pairs = [(base[s], now[s]) for s in seeds if base[s] is not None and now[s] is not None]
    applies_base = any(base[s] is not None for s in base)
    applies_now = any(now[s] is not None for s in now)
    if not pairs:
        verdict = "n/a" if not applies_base and not applies_now else "missing"
        return Row(case, gate.metric, None, None, None, None, None, None, 0, verdict)
    b = np.array([p[0] for p in pairs])
    n_ = np.array([p[1] for p in pairs])
    sign = 1.0 if gate.better == "lower" else -1.0
    d = sign * (n_ - b)  # > 0: worse
    delta = gate.margin(float(b.mean()))
    mean = float(d.mean())
    if len(d) > 1 and float(d.std(ddof=1)) > 0:
        from scipy import stats  # seconds to import: not before a bad suite is reported

        se = float(d.std(ddof=1)) / math.sqrt(len(d))
        t = mean / se
        p_worse = float(stats.t.sf(t, len(d) - 1))
        p_better = float(stats.t.cdf(t, len(d) - 1))
        half = float(stats.t.ppf(0.975, len(d) - 1)) * se
    else:  # every pair moved by the same amount (often 0): the difference is exact
        p_worse = 0.0 if mean > 0 else 1.0
        p_better = 0.0 if mean < 0 else 1.0
        half = 0.0
    if mean > delta and p_worse < alpha:
        verdict = "regression"
    elif -mean > delta and p_better < alpha:
        verdict = "improvement"
    else:
        verdict = "pass"
    raw = sign * mean  # back in the metric's own direction: now − baseline
    return Row(case, gate.metric, float(b.mean()), float(n_.mean()), raw, (raw - half, raw + half),
               delta, p_worse if mean >= 0 else p_better, len(d), verdict)


# ------------------------------------------------------------------------------- baseline
def write_baseline(path: Path, suite: Suite, values: Mapping[str, Any]) -> None:
    from experiments.io import atomic_write_json

    doc = {
        "suite": suite.name,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "versions": library_versions(),
        "seeds": list(suite.seeds),
        "cases": {c: {m: {str(s): v for s, v in sorted(per.items())} for m, per in metrics.items()}
                  for c, metrics in values.items()},
    }
    atomic_write_json(Path(path), doc, indent=1)


def read_baseline(path: Path, suite: Suite) -> Dict[str, Dict[str, Dict[int, Optional[float]]]]:
    """The baseline's values, refused (``ScenarioError`` naming the entry) unless it is of this
    suite: its name, its seeds, its cases, and for each case every gated metric at every seed,
    each a finite number or null (the metric does not apply)."""
    p = Path(path)
    if not p.is_file():
        raise ScenarioError(f"{p}: no baseline file (create it deliberately with --update)")
    redo = "re-create it with --update"
    try:
        # NaN / Infinity kept as their names: refused below, naming the entry that holds one
        doc = read_json(p, "baseline", parse_constant=str)  # bounded size and depth
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ScenarioError(f"{p}: malformed baseline: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("cases"), dict):
        raise ScenarioError(f"{p}: cases: expected a table of cases; {redo}")
    if doc.get("suite") != suite.name:
        raise ScenarioError(f"{p}: suite: {doc.get('suite')!r} is not the suite {suite.name!r}; {redo}")
    if doc.get("seeds") != list(suite.seeds):
        raise ScenarioError(f"{p}: seeds: {doc.get('seeds')!r} differ from the suite's "
                            f"{list(suite.seeds)}; {redo}")
    want = {c.case_id for c in suite.cases}
    for c in sorted(set(doc["cases"]) ^ want):
        raise ScenarioError(f"{p}: cases.{c}: {'not a case of the suite' if c not in want else 'missing'}; {redo}")
    out: Dict[str, Dict[str, Dict[int, Optional[float]]]] = {}
    for case in suite.cases:
        metrics = doc["cases"][case.case_id]
        if not isinstance(metrics, dict):
            raise ScenarioError(f"{p}: cases.{case.case_id}: expected a table of metrics; {redo}")
        out[case.case_id] = {}
        for g in suite.gates:
            per = metrics.get(g.metric)
            where = f"{p}: cases.{case.case_id}.{g.metric}"
            if not isinstance(per, dict) or set(per) != {str(s) for s in suite.seeds}:
                raise ScenarioError(f"{where}: expected a value for each seed {list(suite.seeds)}; {redo}")
            vals: Dict[int, Optional[float]] = {}
            for s in suite.seeds:
                v = per[str(s)]
                if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                      or not math.isfinite(v)):
                    raise ScenarioError(f"{where}.{s}: expected a finite number or null, got {v!r}; {redo}")
                vals[s] = None if v is None else float(v)
            out[case.case_id][g.metric] = vals
    return out


# --------------------------------------------------------------------------------- report
def _fmt(x: Optional[float], digits: int = 3) -> str:
    return "—" if x is None else f"{x:.{digits}g}" if abs(x) < 1e-3 and x != 0 else f"{x:.{digits}f}"


def report_markdown(rows: Sequence[Row]) -> str:
    lines = ["| case | metric | baseline | now | difference (95 % CI) | δ | p | verdict |",
             "|---|---|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        ci = "" if r.diff_ci95 is None or r.diff_ci95[0] == r.diff_ci95[1] else \
            f" [{_fmt(r.diff_ci95[0])}, {_fmt(r.diff_ci95[1])}]"
        verdict = f"**{r.verdict}**" if r.verdict in ("regression", "missing") else r.verdict
        lines.append(f"| {r.case} | `{r.metric}` | {_fmt(r.baseline_mean)} | {_fmt(r.now_mean)} | "
                     f"{_fmt(r.diff_mean)}{ci} | {_fmt(r.margin)} | {_fmt(r.p_value, 2)} | {verdict} |")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class RegressResult:
    suite: Suite
    rows: Tuple[Row, ...] = ()
    updated: bool = False
    out_dir: Optional[Path] = None
    wall_time_s: float = 0.0
    failed: Tuple[str, ...] = field(default_factory=tuple)

    @property
    def regressions(self) -> Tuple[Row, ...]:
        return tuple(r for r in self.rows if r.verdict in ("regression", "missing"))


def run_regress(suite: Suite, out_dir: Path, baseline: Optional[Path] = None, update: bool = False,
                workers: Optional[int] = None, extra: Sequence[Tuple[str, Any]] = (),
                progress: bool = False, resume: bool = False) -> RegressResult:
    """Run the suite (afresh unless ``resume``: :func:`run_suite`); with ``update`` rewrite the
    baseline, else compare and write the report."""
    from experiments.io import atomic_write_json, atomic_write_text
    from experiments.sweep import check_workers

    check_workers(workers)
    base_path = Path(baseline or suite.baseline)
    base = None if update else read_baseline(base_path, suite)  # refused before anything runs
    suite_sweeps(suite, extra)  # every case valid before the output folder exists
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    values = run_suite(suite, out_dir, workers=workers, extra=extra, progress=progress,
                       resume=resume)
    wall = time.perf_counter() - t0
    if update:
        write_baseline(base_path, suite, values)
        return RegressResult(suite, (), True, out_dir, wall)
    rows = []
    for case in suite.cases:
        for g in suite.gates:
            rows.append(compare(g, case.case_id, base[case.case_id][g.metric],
                                values[case.case_id][g.metric]))
    rows = [r for r in rows if r.verdict != "n/a"]
    atomic_write_text(out_dir / "report.md", report_markdown(rows))
    atomic_write_json(out_dir / "report.json",
                      {"suite": suite.name, "baseline": str(base_path), "alpha": ALPHA,
                       "wall_time_s": wall, "versions": library_versions(),
                       "rows": [dataclasses.asdict(r) for r in rows]}, indent=1, sort_keys=False)
    return RegressResult(suite, tuple(rows), False, out_dir, wall)


def run_regress_cli(args: Any) -> int:
    """``qolo regress``: the only function here that prints."""
    from experiments.schema import parse_assignment

    suite = load_suite(args.suite)
    extra = [parse_assignment(s) for s in (args.set or [])]
    if extra:  # validate the overrides on every case before anything runs
        from experiments.config import load_scenario

        for case in suite.cases:
            try:
                load_scenario(Path(case.scenario), list(case.overrides) + extra)
            except ScenarioError as exc:
                raise ScenarioError(f"--set: {exc}") from None
    out = Path(args.out) if args.out else Path("runs") / "regress" / suite.name
    res = run_regress(suite, out, baseline=Path(args.baseline) if args.baseline else None,
                      update=args.update, workers=args.workers, extra=extra,
                      progress=not args.quiet, resume=args.resume)
    if res.updated:
        print(f"baseline written: {args.baseline or suite.baseline} "
              f"({len(suite.cases)} cases × {len(suite.seeds)} seeds, {res.wall_time_s:.0f} s)")
        return 0
    print(report_markdown(res.rows), end="")
    bad = res.regressions
    print(f"\n{suite.name}: {len(res.rows)} gates, {len(bad)} regression(s), "
          f"{sum(r.verdict == 'improvement' for r in res.rows)} improvement(s), "
          f"{res.wall_time_s:.0f} s; report in {out}/report.md")
    return 1 if bad else 0
