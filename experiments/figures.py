"""Thesis-style figures: of one run (path, inputs, input derivatives, compute time, heading vs
desired heading, snapshots every 0.75 s; thesis ch. 6 and ch. 8 figure style), of a gain-grid
sweep (Fig. 6.16), or, without a run, the DS streamline figures 5.2–5.17 of chapter 5.

``qolo figures RUN`` reads ``trajectory.npz`` and ``config.toml`` from a run directory (a run,
a soak, or one cell of a sweep) and writes PNGs into ``RUN/figures/`` (or ``--out``);
``qolo figures SWEEP_DIR`` writes ``fig6_16_gain_grid.png`` for a gain-grid sweep (``results.csv``
has k1, k2, k3 and the two costs) and, for any other sweep, ``summary.png`` (the figure of
``experiments.aggregate``, drawn again from ``groups.csv``); a regress folder gets one summary
per case.  A folder that is none of these, or one left incomplete, is refused naming what is
missing and what makes it (``ScenarioError``: exit 2).
"""

from __future__ import annotations

import json
import logging
import tomllib
import zipfile
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from experiments.io import atomic_savefig
from experiments.schema import ScenarioError
from experiments.thesis_figures import (
    is_gain_grid_sweep,
    write_gain_grid_figure,
    write_run_thesis_figures,
)
from sim.config import PhysicsConfig

__all__ = ["write_figures", "plot_run", "plot_sweep"]

#: The arrays of trajectory.npz the run figures read.
_TRAJ_KEYS = ("t", "pose", "pose_estimate", "command", "peds", "target_estimate")

log = logging.getLogger(__name__)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_run(run_dir: Path, out_dir: Path) -> List[Path]:
    """Figures of one run: scene path, inputs and derivatives, compute time per stage."""
    from experiments.tooling.control_figures import plot_control_run

    traj_path = run_dir / "trajectory.npz"
    if not traj_path.is_file():
        raise ScenarioError(f"{run_dir}: not a run directory (no trajectory.npz)")
    try:
        d = np.load(traj_path)
        missing = [k for k in _TRAJ_KEYS if k not in d.files]
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ScenarioError(f"{traj_path}: unreadable ({exc}); run it again to write it") from None
    if missing:
        raise ScenarioError(f"{traj_path}: no array {missing[0]!r} (an incomplete run)")
    scenario: Dict[str, Any] = {}
    if (run_dir / "config.toml").is_file():
        try:
            scenario = tomllib.loads((run_dir / "config.toml").read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise ScenarioError(f"{run_dir / 'config.toml'}: unreadable ({exc})") from None
    elif (run_dir / "cell.json").is_file():  # a sweep's cell: its scenario is in cell.json
        scenario = {"name": _read_json(run_dir / "cell.json").get("scenario", run_dir.name)}
    out_dir.mkdir(parents=True, exist_ok=True)
    t = d["t"]
    cmd = d["command"]
    timings = d["timings_ms"] if "timings_ms" in d.files else None
    ctrl_log = {"t_s": t, "pose": d["pose"], "measured_pose": d["pose_estimate"],
                "v": cmd[:, 0], "omega": cmd[:, 1], "dt_s": np.array(scenario.get("sim", {}).get("physics", {}).get(
                    "control_dt_s", PhysicsConfig().control_dt_s))}
    if timings is not None:
        ctrl_log["solve_ms"] = timings[:, 2]
    ellipses = [(ob["center"], ob["semi_axes"] if ob["shape"] == "ellipse" else (ob["radius_m"],) * 2)
                for ob in scenario.get("obstacles", []) if ob["shape"] in ("ellipse", "circle")]
    goal = (scenario.get("goal") or {}).get("position")
    name = scenario.get("name", run_dir.parent.name)
    paths = plot_control_run(ctrl_log, out_dir, prefix="run", obstacles=ellipses or None,
                             goal=goal, title=name)

    plt = _plt()
    # Scene: robot path, pedestrians' paths, the target and its estimate.
    fig, ax = plt.subplots(figsize=(7, 6))
    peds = d["peds"]
    ti = int(d["target_index"]) if "target_index" in d.files else -1
    for i in range(peds.shape[1]):
        style = dict(color="tab:green", lw=2.0, label="target") if i == ti else dict(color="0.7", lw=0.8)
        ax.plot(peds[:, i, 0], peds[:, i, 1], **style)
    te = d["target_estimate"]
    if np.isfinite(te).any():
        ax.plot(te[:, 0], te[:, 1], ".", color="tab:olive", ms=2, label="target estimate")
    ax.plot(d["pose"][:, 0], d["pose"][:, 1], color="tab:blue", lw=2, label="Qolo")
    for c, ab in ellipses:
        e = np.linspace(0, 2 * np.pi, 64)
        ax.fill(c[0] + ab[0] * np.cos(e), c[1] + ab[1] * np.sin(e), color="tab:brown", alpha=0.5)
    if goal:
        ax.plot(*goal, "r*", ms=12, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{name}: paths")
    ax.legend(loc="best", fontsize=8)
    p = out_dir / "run_scene.png"
    fig.tight_layout()
    atomic_savefig(fig, p, dpi=110)
    plt.close(fig)
    paths.append(p)

    if timings is not None:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for j, lab in enumerate(("perception", "planning", "control", "step")):
            ax.plot(t, timings[:, j], lw=0.8, label=lab)
        ax.axhline(50.0, color="r", ls="--", lw=0.8, label="50 ms budget")
        ax.set_yscale("log")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("ms")
        ax.set_title(f"{name}: compute time per control step")
        ax.legend(fontsize=8, ncol=5)
        p = out_dir / "run_stage_times.png"
        fig.tight_layout()
        atomic_savefig(fig, p, dpi=110)
        plt.close(fig)
        paths.append(p)
    paths += write_run_thesis_figures({k: d[k] for k in d.files}, out_dir, name)
    return paths


def _read_json(path: Path) -> Dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ScenarioError(f"{path}: unreadable ({exc})") from None
    if not isinstance(doc, dict):
        raise ScenarioError(f"{path}: expected a JSON object")
    return doc


def _number(text: str) -> Any:
    """A CSV cell as the value it was written from: int, float, bool, None or the string."""
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def plot_sweep(sweep_dir: Path, out_dir: Path, name: Optional[str] = None) -> Path:
    """``summary.png`` of a sweep (``experiments.aggregate.plot_summary``: group means ± 95 % CI
    per summary metric, the objective's scatter and Pareto front) from the sweep folder's files."""
    from experiments.aggregate import Aggregate, expand_metrics, plot_summary, read_csv_table

    sweep_dir = Path(sweep_dir)
    meta = _read_json(sweep_dir / "sweep.json") if (sweep_dir / "sweep.json").is_file() else {}
    spec = meta.get("spec") if isinstance(meta.get("spec"), dict) else {}
    if not (sweep_dir / "groups.csv").is_file():
        raise ScenarioError(f"{sweep_dir}: a sweep whose aggregation did not finish (no groups.csv); "
                            f"`qolo sweep {meta.get('source', 'SPEC')} --out {sweep_dir}` finishes it")
    try:
        groups = [{k: _number(v) for k, v in row.items()}
                  for row in read_csv_table(sweep_dir / "groups.csv")]
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ScenarioError(f"{sweep_dir / 'groups.csv'}: unreadable ({exc})") from None
    if not any(isinstance(g.get("n"), int) and g["n"] > 0 for g in groups):
        raise ScenarioError(f"{sweep_dir}: no finished cell to draw (groups.csv: every n is 0)")
    patterns = spec.get("summary_metrics") or sorted({k[:-5] for g in groups for k in g
                                                       if k.endswith(".mean")})
    terms = [tuple(t) for t in (spec.get("objective") or {}).get("terms", ())]
    best = None
    if (sweep_dir / "best.json").is_file():
        best = _read_json(sweep_dir / "best.json").get("best")
    agg = Aggregate((), tuple(groups), expand_metrics(patterns, groups), best, (), ())
    out_dir.mkdir(parents=True, exist_ok=True)
    return plot_summary(agg, terms, out_dir / "summary.png",
                        name or str(meta.get("name", sweep_dir.name)))


def _kind(folder: Path) -> Optional[str]:
    if (folder / "trajectory.npz").is_file():
        return "run"
    if (folder / "results.csv").is_file():
        return "gain_grid" if is_gain_grid_sweep(folder) else "sweep"
    if (folder / "report.json").is_file() and (folder / "runs").is_dir():
        return "regress"
    return None


def _refusal(folder: Path) -> ScenarioError:
    """Why ``folder`` has no figures, and what would make them."""
    if (folder / "sweep.json").is_file():
        source = _read_json(folder / "sweep.json").get("source", "SPEC")
        return ScenarioError(f"{folder}: a sweep not aggregated yet (no results.csv); "
                             f"`qolo sweep {source} --out {folder}` finishes it")
    if (folder / "cell.json").is_file():
        status = _read_json(folder / "cell.json").get("status", "unknown")
        return ScenarioError(f"{folder}: a sweep cell without trajectory.npz (status {status}); "
                             "`qolo sweep` on its sweep computes it again")
    if (folder / "config.toml").is_file() or (folder / "metrics.json").is_file():
        return ScenarioError(f"{folder}: an incomplete run folder (no trajectory.npz); "
                             f"`qolo run {folder / 'config.toml'}` runs it again")
    inside = sorted(d.name for d in folder.iterdir() if d.is_dir() and _kind(d) is not None)
    if inside:
        shown = ", ".join(inside[:4]) + (", ..." if len(inside) > 4 else "")
        return ScenarioError(f"{folder}: a folder of {len(inside)} runs or sweeps ({shown}); "
                             "give one of them")
    return ScenarioError(f"{folder}: not a run or sweep folder (no trajectory.npz, results.csv "
                         "or sweep.json)")


def write_figures(run_dir: Optional[Path], out_dir: Optional[Path]) -> List[Path]:
    """Figures of a run, of a sweep (Fig. 6.16 for a gain grid, the summary figure otherwise), of
    each case of a regress folder, or (no run) the chapter-5 DS streamline figures."""
    if run_dir is not None:
        run_dir = Path(run_dir)
        if not run_dir.is_dir():
            raise ScenarioError(f"{run_dir}: no such run or sweep folder")
        out = Path(out_dir) if out_dir else run_dir / "figures"
        kind = _kind(run_dir)
        if kind == "run":
            return plot_run(run_dir, out)
        if kind == "gain_grid":
            return write_gain_grid_figure(run_dir, out)
        if kind == "sweep":
            return [plot_sweep(run_dir, out)]
        if kind == "regress":
            cases = sorted(d for d in (run_dir / "runs").iterdir() if _kind(d) == "sweep")
            if not cases:
                raise ScenarioError(f"{run_dir}: a regress folder with no aggregated case in runs/")
            return [plot_sweep(d, out / d.name, f"{run_dir.name} {d.name}") for d in cases]
        raise _refusal(run_dir)
    from experiments.tooling.planning_figures import plot_thesis_figures

    return plot_thesis_figures(Path(out_dir) if out_dir else Path("figures"))
