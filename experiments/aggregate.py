"""Aggregation of a sweep's cells: one table, per-group statistics, the best cell, a figure.

Written into the sweep's output folder (see :mod:`experiments.sweep`):

- ``results.csv`` (and ``results.parquet`` when pyarrow is importable): one row per cell, columns
  ``id, dir, scenario, seed, status, error``, the cell's parameters as ``param.<dotted key>`` and
  every metric flattened to dotted names (``motion.distance_cost``, ``compute.step_ms.p99`` ...).
- ``groups.csv`` (and ``.parquet``): one row per group = all parameters except the seed
  (scenario + overrides): ``n`` (finished cells: the seeds each mean is over), ``n_expected``
  (the sweep's seeds), ``complete`` (n = n_expected; an incomplete group is named in the summary
  and left out of the best group and the Pareto front), ``n_failed``, and for every numeric metric
  ``<m>.mean``, ``<m>.std`` (ddof 1) and ``<m>.ci95`` = t₀.₉₇₅,ₙ₋₁ · std / √n (scipy.stats;
  NaN when n < 2).  Booleans count as 0/1 (``success.mean`` is the success rate).
- ``best.json`` / ``pareto.csv`` when the sweep has an ``[objective]``: the group minimising
  Σ wᵢ · meanᵢ (each mean divided by the median over groups of |meanᵢ| when ``normalize``, so the
  weights are unit-free: λ = 1 weighs a doubling of either cost equally), and the non-dominated
  groups over the objective's terms (each minimised for w > 0, maximised for w < 0).
- ``summary.txt`` (the printed summary), ``summary.md`` (one Markdown row per group: the
  varying parameters, n, and mean ± 95 % CI of every summary metric) and ``summary.png``
  (matplotlib, Agg): one panel per summary metric (group means with 95 % CI bars — grouped by
  scenario, one colour per value, when one parameter varies besides the scenario — or a histogram
  of group means when there are many groups) and, with ≥ 2 objective terms, their scatter with
  the Pareto front and the best.

Summary metrics may be glob patterns over the flattened metric names (``social.*``): they expand
to the metrics the cells wrote, sorted, so metrics added to metrics.json appear without editing
the sweep; a plain name no cell wrote is left out of the table and the figure.
"""

from __future__ import annotations

import csv
import fnmatch
import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from experiments.io import atomic_path, atomic_write_json, atomic_write_text
from experiments.sweep_cells import verify_cell

__all__ = ["Aggregate", "aggregate_sweep", "flatten_metrics", "summary_lines", "write_table",
           "read_csv_table", "group_stats", "expand_metrics", "markdown_table"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Aggregate:
    results: Tuple[Dict[str, Any], ...]
    groups: Tuple[Dict[str, Any], ...]
    summary_metrics: Tuple[str, ...]
    best: Optional[Dict[str, Any]]
    pareto: Tuple[Dict[str, Any], ...]
    files: Tuple[Path, ...]


def flatten_metrics(m: Mapping[str, Any], prefix: str = "") -> Dict[str, Any]:
    """Nested metrics dict → {dotted key: scalar}; lists are JSON-encoded strings."""
    out: Dict[str, Any] = {}
    for k, v in m.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_metrics(v, key + "."))
        elif isinstance(v, (list, tuple)):
            out[key] = json.dumps(v)
        else:
            out[key] = v.item() if isinstance(v, np.generic) else v
    return out


def _num(v: Any) -> Optional[float]:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    return None


def group_stats(values: Sequence[float]) -> Tuple[float, float, float]:
    """(mean, std (ddof 1), 95 % CI half-width with Student's t); NaN where undefined."""
    from scipy import stats

    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    n = a.size
    if n == 0:
        return math.nan, math.nan, math.nan
    mean = float(a.mean())
    if n < 2:
        return mean, math.nan, math.nan
    std = float(a.std(ddof=1))
    return mean, std, float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n))


def expand_metrics(patterns: Sequence[str], groups: Sequence[Mapping[str, Any]]) -> Tuple[str, ...]:
    """Summary metrics with glob patterns (``*?[``) expanded to the group means present, sorted;
    plain names kept as given (in order, without duplicates)."""
    present = sorted({k[:-5] for g in groups for k in g if k.endswith(".mean")})
    out: Dict[str, None] = {}
    for p in patterns:
        if any(ch in p for ch in "*?["):
            out.update(dict.fromkeys(m for m in present if fnmatch.fnmatchcase(m, p)))
        else:
            out[p] = None
    return tuple(out)


def _columns(rows: Sequence[Mapping[str, Any]], first: Sequence[str]) -> List[str]:
    seen = dict.fromkeys(first)
    rest = sorted({k for r in rows for k in r} - set(seen))
    params = [k for k in rest if k.startswith("param.")]
    return list(seen) + params + [k for k in rest if not k.startswith("param.")]


def _cell_str(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


_INT64 = (-(2**63), 2**63 - 1)


def write_table(rows: Sequence[Mapping[str, Any]], path_csv: Path, first: Sequence[str]) -> List[Path]:
    """CSV (stdlib) and, when pyarrow imports, Parquet next to it; both written atomically."""
    cols = _columns(rows, first)
    with atomic_path(path_csv) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell_str(r.get(c)) for c in cols])
    written = [path_csv]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    # Every column has a type that holds all its values (an integer beyond int64 makes the
    # column a string one), so a Parquet table is never skipped; a write error is an error.
    arrays = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        present = [v for v in vals if v is not None]
        if present and all(isinstance(v, bool) for v in present):
            arrays[c] = pa.array(vals, pa.bool_())
        elif present and all(isinstance(v, int) and not isinstance(v, bool)
                             and _INT64[0] <= v <= _INT64[1] for v in present):
            arrays[c] = pa.array(vals, pa.int64())
        elif present and all(_num(v) is not None and not isinstance(v, int) for v in present):
            arrays[c] = pa.array([None if v is None else float(v) for v in vals], pa.float64())
        elif present and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                             and abs(v) < 2**53 for v in present):  # ints and floats: exact as float
            arrays[c] = pa.array([None if v is None else float(v) for v in vals], pa.float64())
        else:
            arrays[c] = pa.array([None if v is None else _cell_str(v) for v in vals], pa.string())
    pq_path = path_csv.with_suffix(".parquet")
    with atomic_path(pq_path) as tmpq:
        pq.write_table(pa.table(arrays), tmpq)
    written.append(pq_path)
    return written


def read_csv_table(path: Path) -> List[Dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _objective(groups: List[Dict[str, Any]], terms, normalize: bool):
    """Scores each group in place; returns (best group, Pareto front)."""
    if not terms:
        return None, []
    means = {k: np.array([g.get(f"{k}.mean", math.nan) for g in groups], float) for k, _ in terms}
    scale = {}
    for k, _ in terms:
        finite = np.abs(means[k][np.isfinite(means[k])])
        med = float(np.median(finite)) if finite.size else 1.0
        scale[k] = med if (normalize and med > 0) else 1.0
    score = np.zeros(len(groups))
    with np.errstate(over="ignore", invalid="ignore"):  # extreme means: inf → no objective, below
        for k, w in terms:
            score += w * means[k] / scale[k]
    for g, s in zip(groups, score):
        g["objective"] = float(s) if math.isfinite(s) else None
    ok = np.isfinite(score)
    if not ok.any():
        return None, []
    best = groups[int(np.nanargmin(np.where(ok, score, np.nan)))]
    pareto = []
    if len(terms) >= 2:
        pts = np.stack([np.sign(w) * means[k] for k, w in terms], axis=1)
        idx = np.nonzero(ok & np.all(np.isfinite(pts), axis=1))[0]
        for i in idx:
            dominated = np.any(np.all(pts[idx] <= pts[i], axis=1) & np.any(pts[idx] < pts[i], axis=1))
            if not dominated:
                groups[i]["pareto"] = True
                pareto.append(groups[i])
        pareto.sort(key=lambda g: g.get(f"{terms[0][0]}.mean", math.inf))
    return best, pareto


def check_threshold_profiles(rows: Sequence[Mapping[str, Any]], source: str) -> None:
    """``ScenarioError`` naming the thresholds (``thresholds.*`` of metrics.json,
    ``experiments.navmetrics``) whose values differ between the finished cells of one table: their
    metrics measure different things and are not averaged or ranked together.  A threshold the
    sweep varies on purpose (a ``param.<key>`` column of the same name) is a group key, not a mix;
    a metrics.json without a profile differs from one with it."""
    from experiments.schema import ScenarioError  # the CLI's one-line, exit-2 error

    ok = [r for r in rows if r.get("status") == "ok"]
    if len({r.get("threshold_profile") for r in ok}) <= 1:
        return
    swept = {k[len("param."):] for r in rows for k in r if k.startswith("param.")}
    names = sorted({k[len("thresholds."):] for r in ok for k in r if k.startswith("thresholds.")})
    differ = []
    for name in names:
        values = sorted({json.dumps(r.get(f"thresholds.{name}")) for r in ok})
        if len(values) > 1 and name not in swept:
            differ.append(f"{name} ({' vs '.join(values)})")
    if differ or not names:
        hashes = sorted(str(r.get("threshold_profile")) for r in ok)
        raise ScenarioError(
            f"{source}: thresholds: the cells were measured with different threshold profiles "
            f"({', '.join(dict.fromkeys(hashes))}), refusing to aggregate them: "
            + ("; ".join(differ) if differ else "no threshold table in metrics.json"))


def aggregate_sweep(spec: Any, cells: Sequence[Any], out_dir: Path) -> Aggregate:
    """Read every cell's cell.json / metrics.json and write the tables, best, summary and figure."""
    out_dir = Path(out_dir)
    cells_dir = out_dir / "cells"
    rows: List[Dict[str, Any]] = []
    gkeys: Dict[str, Dict[str, Any]] = {}
    members: Dict[str, List[Dict[str, Any]]] = {}
    for c in cells:
        d = cells_dir / c.dirname
        row: Dict[str, Any] = {"id": c.cell_id, "dir": c.dirname, "scenario": c.scenario,
                               "seed": c.seed, "status": "missing", "error": None}
        for k, v in c.params.items():
            row[f"param.{k}"] = json.dumps(v) if isinstance(v, (list, dict)) else v
        try:
            meta = json.loads((d / "cell.json").read_text(encoding="utf-8"))
            row["status"], row["error"] = meta.get("status", "missing"), meta.get("error")
        except (OSError, ValueError, AttributeError):
            pass
        if row["status"] == "ok":
            reason = verify_cell(cells_dir, c)
            if reason is not None:  # changed after it finished: not averaged
                row["status"], row["error"] = "corrupt", reason
        if row["status"] == "ok":
            try:
                m = json.loads((d / "metrics.json").read_text(encoding="utf-8"))
                for k, v in flatten_metrics(m).items():
                    if k in ("scenario", "seed"):
                        continue
                    row[k] = v
            except (OSError, ValueError) as exc:
                row["status"], row["error"] = "failed", f"unreadable metrics.json: {exc}"
        rows.append(row)
        gk = json.dumps([c.scenario, c.params_json])
        gkeys.setdefault(gk, {"scenario": c.scenario,
                              **{k: v for k, v in row.items() if k.startswith("param.")}})
        members.setdefault(gk, []).append(row)
    check_threshold_profiles(rows, str(getattr(spec, "source", out_dir)))
    meta_cols = {"id", "dir", "scenario", "seed", "status", "error"}
    groups: List[Dict[str, Any]] = []
    for gk, g in gkeys.items():
        ok = [r for r in members[gk] if r["status"] == "ok"]
        grp = dict(g)
        grp.update(n=len(ok), n_expected=len(members[gk]), n_failed=len(members[gk]) - len(ok),
                   complete=len(ok) == len(members[gk]),
                   seeds=" ".join(str(r["seed"]) for r in ok))
        metric_keys = sorted({k for r in ok for k in r} - meta_cols - set(g))
        for k in metric_keys:
            vals = [_num(r.get(k)) for r in ok]
            if all(v is None for v in vals):
                continue
            mean, std, ci = group_stats([v for v in vals if v is not None])
            grp[f"{k}.mean"], grp[f"{k}.std"], grp[f"{k}.ci95"] = mean, std, ci
        groups.append(grp)
    best, pareto = _objective([g for g in groups if g["complete"]], spec.objective.terms,
                              spec.objective.normalize)
    files: List[Path] = []
    files += write_table(rows, out_dir / "results.csv", ["id", "dir", "scenario", "seed", "status", "error"])
    files += write_table(groups, out_dir / "groups.csv",
                         ["scenario", "n", "n_expected", "complete", "n_failed", "seeds"])
    if spec.objective.terms:
        best_doc = {"objective": {"terms": dict(spec.objective.terms),
                                  "normalize": spec.objective.normalize,
                                  "definition": "argmin over groups of sum(w * mean / median(|mean|))"
                                  if spec.objective.normalize else "argmin over groups of sum(w * mean)"},
                    "best": best, "pareto_size": len(pareto)}
        atomic_write_json(out_dir / "best.json", best_doc, sort_keys=False, default=str)
        files.append(out_dir / "best.json")
        if pareto:
            files += write_table(pareto, out_dir / "pareto.csv", ["scenario", "n", "objective"])[:1]
    metrics = expand_metrics(spec.summary_metrics, groups)
    agg = Aggregate(tuple(rows), tuple(groups), metrics, best, tuple(pareto), ())
    atomic_write_text(out_dir / "summary.txt", "\n".join(summary_lines(agg)) + "\n")
    files.append(out_dir / "summary.txt")
    atomic_write_text(out_dir / "summary.md", markdown_table(agg))
    files.append(out_dir / "summary.md")
    try:
        files.append(plot_summary(agg, spec.objective.terms, out_dir / "summary.png", spec.name))
    except Exception as exc:  # noqa: BLE001 - a figure never fails the sweep
        log.warning("summary.png not written: %s", exc)
    return Aggregate(agg.results, agg.groups, agg.summary_metrics, best, tuple(pareto), tuple(files))


def _varying(groups: Sequence[Mapping[str, Any]]) -> List[str]:
    """Keys (scenario, param.*) whose value differs between groups: what labels show."""
    keys = sorted({k for g in groups for k in g if k == "scenario" or k.startswith("param.")})
    out = [k for k in keys if len({json.dumps(g.get(k), default=str) for g in groups}) > 1]
    return out or ["scenario"]


def _label(g: Mapping[str, Any], varying: Sequence[str] = ()) -> str:
    keys = varying or ["scenario"] + sorted(k for k in g if k.startswith("param."))
    parts = []
    for k in keys:
        if k == "scenario":
            parts.append(str(g["scenario"]))
        else:
            v = g.get(k)
            parts.append(f"{k[6:].split('.')[-1]}={v:.4g}" if isinstance(v, float) else
                         f"{k[6:].split('.')[-1]}={v}")
    return " ".join(parts)


def _fmt(mean: Any, ci: Any) -> str:
    if mean is None or not isinstance(mean, float) or not math.isfinite(mean):
        return "n/a"
    s = f"{mean:.4g}"
    if isinstance(ci, float) and math.isfinite(ci):
        # rounding noise of identical seeds (a replayed crowd) is shown as 0
        s += f" ± {ci:.2g}" if ci > 1e-9 * max(1.0, abs(mean)) else " ± 0"
    return s


def markdown_table(agg: Aggregate) -> str:
    """One row per group (scenario, the varying parameters, n), a column per summary metric that
    some group has: mean ± 95 % CI (t over seeds), ``n/a`` where no cell of the group has it."""
    groups = [g for g in agg.groups if g["n"] > 0]
    varying = _varying(groups) if groups else ["scenario"]
    keys = ["scenario"] + [k for k in varying if k != "scenario"]
    metrics = [m for m in agg.summary_metrics if any(f"{m}.mean" in g for g in groups)]
    head = [k if k == "scenario" else k[6:].split(".")[-1] for k in keys] + ["n"] + [f"`{m}`" for m in metrics]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(keys) + "---:|" * (1 + len(metrics))]
    for g in groups:
        cells = [str(g.get(k)) for k in keys] + [str(g["n"])]
        cells += [_fmt(g.get(f"{m}.mean"), g.get(f"{m}.ci95")) for m in metrics]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summary_lines(agg: Optional[Aggregate], max_groups: int = 20) -> List[str]:
    """Human-readable summary: per group n and mean ± 95 % CI of the summary metrics, the best."""
    if agg is None:
        return []
    groups = list(agg.groups)
    varying = _varying(groups)
    if any(g.get("objective") is not None for g in groups):
        groups.sort(key=lambda g: (g.get("objective") is None, g.get("objective") or 0.0))
    ok = sum(1 for r in agg.results if r["status"] == "ok")
    lines = [f"groups             {len(groups)} ({ok} finished cells; mean ± 95 % CI over the "
             "n seeds of each group)"]
    incomplete = [g for g in groups if not g["complete"]]
    if incomplete:
        lines.append(f"incomplete         {len(incomplete)} groups have fewer finished seeds than "
                     "the sweep asked for: their means are over fewer seeds, and they are left "
                     "out of the best group and the Pareto front")
    for g in groups[:max_groups]:
        vals = ", ".join(f"{m} {_fmt(g.get(f'{m}.mean'), g.get(f'{m}.ci95'))}" for m in agg.summary_metrics)
        fail = f", {g['n_failed']} failed: INCOMPLETE" if g["n_failed"] else ""
        lines.append(f"  {_label(g, varying)} [n={g['n']} of {g['n_expected']} seeds{fail}]: {vals}")
    if len(groups) > max_groups:
        lines.append(f"  ... {len(groups) - max_groups} more groups in groups.csv")
    n_distinct = _distinct_results(groups, agg.summary_metrics)
    if n_distinct is not None and n_distinct < len(groups):
        lines.append(f"distinct results   {n_distinct} of {len(groups)} groups give different "
                     f"({', '.join(agg.summary_metrics)}) means (6 significant digits): some "
                     "parameters have no effect there")
    failed = [r for r in agg.results if r["status"] != "ok"]
    for r in failed[:10]:
        lines.append(f"  FAILED {r['dir']}: {r['error']} (see cells/{r['dir']}/traceback.txt)")
    if len(failed) > 10:
        lines.append(f"  ... {len(failed) - 10} more failed cells in results.csv")
    if agg.best is not None:
        b = agg.best
        lines.append(f"best               {_label(b, varying)}: objective {b['objective']:.4g}; "
                     + ", ".join(f"{m} {_fmt(b.get(f'{m}.mean'), b.get(f'{m}.ci95'))}"
                                 for m in agg.summary_metrics))
        lines.append(f"pareto front       {len(agg.pareto)} groups (pareto.csv)")
    return lines


def _distinct_results(groups: Sequence[Mapping[str, Any]], metrics: Sequence[str]) -> Optional[int]:
    """How many groups differ in their summary-metric means (to 6 significant digits); None
    when a mean is missing."""
    seen = set()
    for g in groups:
        vals = [g.get(f"{m}.mean") for m in metrics]
        if any(not isinstance(v, (int, float)) or not math.isfinite(v) for v in vals):
            return None
        seen.add(tuple(float(f"{float(v):.6g}") for v in vals))
    return len(seen)


def _series_label(g: Mapping[str, Any], keys: Sequence[str]) -> str:
    """:func:`_label` of the keys this group sets (a case that leaves a key unset shows without it)."""
    return _label(g, [k for k in keys if g.get(k) is not None]) or "(defaults)"


def _grouped_bars(ax, groups, metric: str, scenarios, keys: Sequence[str], series) -> None:
    """Mean ± 95 % CI of ``metric``: one cluster per scenario, one bar (colour) per combination of
    the other varying parameters ``keys`` (``series``: their labels, in order)."""
    width = 0.8 / max(1, len(series))
    for j, name in enumerate(series):
        mean, ci = [], []
        for sc in scenarios:
            g = next((g for g in groups if g["scenario"] == sc and _series_label(g, keys) == name),
                     {})
            mean.append(g.get(f"{metric}.mean", math.nan))
            ci.append(g.get(f"{metric}.ci95", math.nan))
        x = np.arange(len(scenarios)) + (j - (len(series) - 1) / 2) * width
        c = np.asarray(ci, float)
        ax.bar(x, np.asarray(mean, float), width, yerr=np.where(np.isfinite(c), c, 0.0), capsize=2,
               label=name)
    ax.set_xticks(np.arange(len(scenarios)))
    ax.set_xticklabels(scenarios, rotation=30, ha="right", fontsize=6)


def plot_summary(agg: Aggregate, terms, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [g for g in agg.groups if g["n"] > 0]
    metrics = [m for m in agg.summary_metrics if any(f"{m}.mean" in g for g in groups)]
    scatter = len(terms) >= 2 and groups
    n_pan = len(metrics) + (1 if scatter else 0)
    ncols = min(3, max(1, n_pan))
    nrows = max(1, math.ceil(n_pan / ncols))
    many = len(groups) > 30
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.0 * ncols, 3.6 * nrows + (0 if many else 1.0)),
                             squeeze=False)
    flat = list(axes.ravel())
    varying = _varying(groups)
    labels = [_label(g, varying) for g in groups]
    series = None  # (scenarios, the other varying keys, their combinations): bars by scenario
    others = [k for k in varying if k != "scenario"]
    if "scenario" in varying and others:
        combos = list(dict.fromkeys(_series_label(g, others) for g in groups))
        if len(combos) <= 8:  # more bars per cluster than that are unreadable: one bar per group
            series = (list(dict.fromkeys(g["scenario"] for g in groups)), others, combos)
    for ax, m in zip(flat, metrics):
        mean = np.array([g.get(f"{m}.mean", math.nan) for g in groups], float)
        if many:
            ax.hist(mean[np.isfinite(mean)], bins=30, color="tab:blue")
            ax.set_xlabel(f"{m} (group mean)")
            ax.set_ylabel("groups")
        elif series is not None:
            _grouped_bars(ax, groups, m, *series)
            ax.set_ylabel(m)
        else:
            ci = np.array([g.get(f"{m}.ci95", math.nan) for g in groups], float)
            x = np.arange(len(groups))
            ax.bar(x, mean, yerr=np.where(np.isfinite(ci), ci, 0.0), capsize=3, color="tab:blue")
            ax.set_xticks(x)
            ax.set_xticklabels(labels, rotation=60, ha="right", fontsize=6)
            ax.set_ylabel(m)
        ax.set_title(m, fontsize=9)
    if scatter:
        ax = flat[len(metrics)]
        (kx, _), (ky, _) = terms[0], terms[1]
        xs = np.array([g.get(f"{kx}.mean", math.nan) for g in groups], float)
        ys = np.array([g.get(f"{ky}.mean", math.nan) for g in groups], float)
        sc = np.array([g.get("objective") if g.get("objective") is not None else math.nan for g in groups])
        pts = ax.scatter(xs, ys, c=sc, s=10, cmap="viridis")
        fig.colorbar(pts, ax=ax, label="objective")
        par = [g for g in groups if g.get("pareto")]
        if par:
            par.sort(key=lambda g: g[f"{kx}.mean"])
            ax.plot([g[f"{kx}.mean"] for g in par], [g[f"{ky}.mean"] for g in par], "r.-", lw=1,
                    label="Pareto front")
        if agg.best is not None:
            ax.plot(agg.best.get(f"{kx}.mean"), agg.best.get(f"{ky}.mean"), "r*", ms=14, label="best")
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
        ax.legend(fontsize=7)
        ax.set_title(f"{kx} vs {ky}", fontsize=9)
    for ax in flat[n_pan:]:
        ax.axis("off")
    if series is not None:  # one legend for every panel: the same colours throughout
        handles, names = flat[0].get_legend_handles_labels()
        fig.legend(handles, names, loc="upper center", ncol=min(len(names), 5), fontsize=8,
                   bbox_to_anchor=(0.5, 1.0 - 0.35 / fig.get_figheight()))
    fig.suptitle(f"sweep {title}: group means ± 95 % CI", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 1.0 - (0.8 if series is not None else 0.0) / fig.get_figheight()))
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path
