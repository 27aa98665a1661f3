"""Bench report: the performance goals judged, the Markdown table of the manual and
docs/performance.md, the terminal table, the finiteness check.
"""

from __future__ import annotations

import logging
import math
from typing import Any, Dict, List, Optional, Sequence

log = logging.getLogger(__name__)


RESULT_KEYS = ("median_ms", "p99_ms", "max_ms", "n", "baseline_median_ms", "ratio")


#: performance goals: name → (where the value is, "<=" or ">=", target); a value is a result's
#: field ("results", figure, field) or a rate ("rates", key); ``_CPU`` the thread-CPU counterpart
GOALS = {
    "step.full.median_ms": (("results", "step.full", "median_ms"), "<=", 2.0),
    "step.full.p99_ms": (("results", "step.full", "p99_ms"), "<=", 5.0),
    "step.full.ratio": (("results", "step.full", "ratio"), ">=", 10.0),
    "control.nmpc_velocity.N20.ratio": (("results", "control.nmpc_velocity.N20", "ratio"), ">=", 8.0),
    "control.nmpc_position.N20.ratio": (("results", "control.nmpc_position.N20", "ratio"), ">=", 8.0),
    "closed_loop.realtime_factor.20peds": (("rates", "closed_loop.realtime_factor.20peds"), ">=", 20.0),
    "closed_loop.floor_ratio.20peds": (("rates", "closed_loop.floor_ratio.20peds"), "<=", 4.0),
    "closed_loop.floor_ratio.20peds.simple": (("rates", "closed_loop.floor_ratio.20peds.simple"), "<=", 2.0),
    "crowd.social_force.20peds.vs_physics": (("results", "crowd.social_force.20peds", "vs_physics"), "<=", 1.0),
    "crowd.orca.20peds.vs_physics": (("results", "crowd.orca.20peds", "vs_physics"), "<=", 1.0),
    "sim.people_detector.20peds.vs_physics": (("results", "sim.people_detector.20peds", "vs_physics"), "<=", 1.0),
    "evaluation.perception_scorer.20peds.vs_physics": (
        ("results", "evaluation.perception_scorer.20peds", "vs_physics"), "<=", 1.0),
    "render.realtime_factor.composite": (("rates", "render.realtime_factor.composite"), ">=", 3.0),
    # CPU time of a fresh `qolo config` / `import numpy, mujoco` (experiments.bench_startup)
    "cli.startup.ratio": (("rates", "cli.startup.ratio"), "<=", 2.0),
}
_CPU = {"median_ms": "cpu_median_ms", "p99_ms": "cpu_p99_ms", "vs_physics": "vs_physics_cpu"}


def _lookup(results: Dict[str, Any], rates: Dict[str, Any], where: tuple, cpu: bool) -> Optional[float]:
    if where[0] == "rates":
        return rates.get(where[1] + ".cpu" if cpu else where[1])
    field = _CPU.get(where[2]) if cpu else where[2]
    return None if field is None else results.get(where[1], {}).get(field)


def goal_report(results: Dict[str, Any], rates: Dict[str, Any]) -> Dict[str, Any]:
    """Each performance goal (``GOALS``) with the measured value and whether it is met."""
    out = {}
    for k, (where, op, goal) in GOALS.items():
        v = _lookup(results, rates, where, False)
        met = v is not None and (v <= goal if op == "<=" else v >= goal)
        out[k] = {"value": v, "goal": f"{op} {goal:g}", "met": bool(met),
                  "cpu_value": _lookup(results, rates, where, True)}
    return out


# ------------------------------------------------------------------------------------ reporting
def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        if abs(v) >= 100:
            return f"{v:.0f}"
        if abs(v) >= 10:
            return f"{v:.1f}"
        return f"{v:.{digits}f}"
    return str(v)


README_RESULTS = (
    "step.full", "step.full.2x720", "step.full.vs_thesis_gmm_lof",
    "perception.default.2x360", "perception.default.2x720", "perception.kmeans.2x360",
    "perception.gmm.2x360", "perception.tracker.2x360",
    "planning.modulation.1", "planning.modulation.20", "planning.modulation.50",
    "planning.reference_points.10", "planning.reference_points.20",
    "control.nmpc_velocity.N15", "control.nmpc_velocity.N20", "control.nmpc_position.N20",
    "control.nmpc_velocity.N20.rti", "control.nmpc_velocity.N20.fatrop",
    "control.nmpc_position.N20.rti", "control.nmpc_position.N20.fatrop", "step.full.fatrop",
    "control.bounded_mpc.N20",
    "sim.physics_step.20peds", "sim.control_period.20peds", "sim.lidar_scan.2x360", "sim.lidar_scan.2x720",
    "sim.floor.20peds", "closed_loop.period.20peds", "closed_loop.period.20peds.simple",
    "closed_loop.period.20peds.rti", "crowd.social_force.20peds", "crowd.orca.20peds", "sim.people_detector.20peds",
    "evaluation.perception_scorer.20peds",
)


def _rows(doc: Dict[str, Any], names: Optional[Sequence[str]] = None) -> List[List[str]]:
    rows = []
    res = doc["results"]
    for name in (names if names is not None else list(res)):
        if name not in res:
            continue
        r = res[name]
        ratio = r.get("ratio")
        rows.append([name, _fmt(r["median_ms"]), _fmt(r["p99_ms"]), _fmt(r["max_ms"]), str(r["n"]),
                     _fmt(r.get("baseline_median_ms")), "—" if ratio is None else f"{ratio:.1f}×"])
    return rows


_HEADER = ["figure", "median ms", "p99 ms", "max ms", "n", "thesis-config median ms", "ratio (thesis / ours)"]


def to_markdown(doc: Dict[str, Any]) -> str:
    """A short Markdown section: environment line, goals, the table and the rates."""
    env = doc["environment"]
    lines = [
        "## Performance",
        "",
        f"Generated by `qolo bench{' --quick' if env['mode'] == 'quick' else ''} --markdown` on "
        f"{env['date']} ({env['mode']} mode, {env.get('bench_wall_s', '?')} s): {env['cpu_model']}, "
        f"{env['logical_cores']} logical cores, load average {env['load_average_start']} → "
        f"{env['load_average_end']} (machine shared with other work: figures are noisy); one BLAS "
        f"thread (threadpoolctl); Python {env['python']}, numpy {env['numpy']}, MuJoCo {env['mujoco']}, "
        f"CasADi {env['casadi']}, scikit-learn {env['scikit-learn']}; commit {env.get('git_commit')}.",
        "",
        "Wall-clock milliseconds per call after warm-up; *ratio* = thesis-configuration median / ours "
        "(> 1: ours is faster), both measured in the same process on the same inputs.",
        "",
        "| " + " | ".join(_HEADER) + " |",
        "|" + "|".join(["---"] + ["---:"] * (len(_HEADER) - 1)) + "|",
    ]
    def table(names):
        out = ["| " + " | ".join(_HEADER) + " |", "|" + "|".join(["---"] + ["---:"] * (len(_HEADER) - 1)) + "|"]
        for row in _rows(doc, names):
            out.append("| `" + row[0] + "` | " + " | ".join(row[1:]) + " |")
        return out

    lines = lines[:-2] + table(README_RESULTS)
    lines += ["", "| rate | value |", "|---|---:|"]
    for k, v in doc["rates"].items():
        txt = _fmt(v, 1) if v is not None else f"skipped ({doc['skipped'].get(k, '')})"
        lines.append(f"| `{k}` | {txt} |")
    lines += ["", "| goal (2 cores, one thread) | target | measured (wall) | met | thread-CPU time |",
              "|---|---|---:|---|---:|"]
    for k, g in doc.get("goals", {}).items():
        lines.append(f"| `{k}` | {g['goal']} | {_fmt(g['value'])} | {'yes' if g['met'] else '**no**'} | "
                     f"{_fmt(g.get('cpu_value'))} |")
    lines += ["", "Goals are judged on wall-clock figures; the thread-CPU column (time this thread ran, "
              "which preemption by other processes does not inflate) shows what an idle machine would give."]
    st = doc["results"].get("step.full", {})
    if st.get("perception_median_ms") is not None:
        b = st.get("baseline_stages_median_ms") or {}
        lines += ["", "Full step by stage (median ms, ours / thesis configuration): " + ", ".join(
            f"{k} {_fmt(st.get(k + '_median_ms'))} / {_fmt(b.get(k))}" for k in ("perception", "planning", "control"))
            + "."]
    bd = doc.get("closed_loop_breakdown_ms")
    if bd:
        lines += ["", "Closed loop per control step (thread-CPU ms, 20 people): " + ", ".join(
            f"{k} {_fmt(v)}" for k, v in bd.items()) + "."]
    lines += ["", '<details markdown="1"><summary>All figures</summary>', ""] + table(None) + ["", "</details>"]
    lines += [
        "",
        "Baselines: perception = LOF + GMM(15) + fusion with the linear-weight filter; modulation = "
        "Alg. 2/3 as a per-obstacle Python loop; reference points = library-style iterative "
        "(pairwise Nelder–Mead) update; controllers = IPOPT, no warm start, N = 15; full step = "
        "K-means + loop modulation + IPOPT cold N = 15 (`experiments/bench.py` docstring). "
        "Inputs: frames recorded from the seeded `demo_crowd_follow` world (2 LIDARs, 10 people); "
        "simulator figures with 20 people.",
        "",
    ]
    return "\n".join(lines)


def format_table(doc: Dict[str, Any]) -> str:
    """Plain-text table for the terminal."""
    rows = [_HEADER] + _rows(doc)
    widths = [max(len(r[i]) for r in rows) for i in range(len(_HEADER))]
    out = []
    for j, r in enumerate(rows):
        out.append("  ".join(c.ljust(widths[i]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(r)))
        if j == 0:
            out.append("  ".join("-" * w for w in widths))
    env = doc["environment"]
    out.append("")
    for k, v in doc["rates"].items():
        out.append(f"{k}: {_fmt(v, 1) if v is not None else 'skipped: ' + doc['skipped'].get(k, '')}")
    for k, g in doc.get("goals", {}).items():
        out.append(f"goal {k} {g['goal']}: {_fmt(g['value'])} -> {'met' if g['met'] else 'MISSED'}"
                   f" (thread CPU: {_fmt(g.get('cpu_value'))})")
    out.append(f"{env['mode']} mode, {env['date']}, {env['cpu_model']}, {env['logical_cores']} cores, "
               f"load {env['load_average_start']} -> {env['load_average_end']}, one BLAS thread, "
               f"{env.get('bench_wall_s')} s")
    return "\n".join(out)


# ------------------------------------------------------------------------------------------- CLI
def check_finite(doc: Dict[str, Any]) -> List[str]:
    bad = []
    for name, r in doc["results"].items():
        for k in ("median_ms", "p99_ms", "max_ms"):
            v = r.get(k)
            if v is None or not math.isfinite(v) or v <= 0:
                bad.append(f"{name}.{k}")
    return bad
