"""Thesis-style figures: of one run (path, inputs, input derivatives, compute time, heading vs
desired heading, snapshots every 0.75 s; thesis ch. 6 and ch. 8 figure style), of a gain-grid
sweep (Fig. 6.16), or, without a run, the DS streamline figures 5.2–5.17 of chapter 5.

``qolo figures RUN`` reads ``trajectory.npz`` and ``config.toml`` from a run directory and writes
PNGs into ``RUN/figures/`` (or ``--out``); ``qolo figures SWEEP_DIR`` (a folder whose
``results.csv`` has k1, k2, k3 and the two costs) writes ``fig6_16_gain_grid.png``.
"""

from __future__ import annotations

import logging
import tomllib
from pathlib import Path
from typing import List, Optional

import numpy as np

from experiments.io import atomic_savefig
from experiments.schema import ScenarioError
from experiments.thesis_figures import (
    is_gain_grid_sweep,
    write_gain_grid_figure,
    write_run_thesis_figures,
)
from sim.config import PhysicsConfig

__all__ = ["write_figures", "plot_run"]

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
    d = np.load(traj_path)
    scenario = {}
    if (run_dir / "config.toml").is_file():
        scenario = tomllib.loads((run_dir / "config.toml").read_text(encoding="utf-8"))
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


def write_figures(run_dir: Optional[Path], out_dir: Optional[Path]) -> List[Path]:
    """Figures of a run, of a gain-grid sweep folder (Fig. 6.16), or (no run) the chapter-5 DS
    streamline figures."""
    if run_dir is not None:
        run_dir = Path(run_dir)
        if not run_dir.is_dir():
            raise ScenarioError(f"{run_dir}: no such run directory")
        if is_gain_grid_sweep(run_dir):
            return write_gain_grid_figure(run_dir, Path(out_dir) if out_dir else None)
        return plot_run(run_dir, Path(out_dir) if out_dir else run_dir / "figures")
    from experiments.tooling.planning_figures import plot_thesis_figures

    return plot_thesis_figures(Path(out_dir) if out_dir else Path("figures"))
