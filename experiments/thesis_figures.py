"""Thesis figures that need more than one run's paths: Fig. 6.16 (the gain grid's costs in 3-D),
the ch. 8 snapshot sequences (Figs 8.4, 8.8, 8.12, 8.16, 8.18) and heading plots (Figs 8.1, 8.5, 8.9).

Each figure has a builder that returns the matplotlib ``Figure`` (its artists hold the plotted
data, which the tests read back) and a writer that saves it as a PNG.  The run figures read
``trajectory.npz`` (``heading_reference`` and ``obstacle_circles`` are the desired heading and the
enlarged obstacle circles the planner was given at each step); Fig. 6.16 reads a gain-grid sweep's
``results.csv``.
"""

from __future__ import annotations

import csv
import logging
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np

from experiments.io import atomic_savefig
from experiments.schema import ScenarioError
from pipeline.types import wrap_angle
from sim.constants import FOOTPRINT_RADIUS_M
from sim.robot import footprint_segment

__all__ = [
    "SNAPSHOT_PERIOD_S",
    "inside_walker_circle",
    "snapshot_times",
    "read_gain_grid",
    "gain_grid_figure",
    "snapshot_figure",
    "heading_figure",
    "write_gain_grid_figure",
    "write_run_thesis_figures",
    "is_gain_grid_sweep",
]

log = logging.getLogger(__name__)

#: The thesis's snapshot sequences show the scene every 0.75 s (Figs 8.4, 8.8, ...).
SNAPSHOT_PERIOD_S = 0.75
#: A perceived circle belongs to a walker whose true centre is at most this far from its centre.
WALKER_MATCH_M = 0.6
_GAIN_COLUMNS = ("k1", "k2", "k3", "distance_cost", "derivative_cost")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ---------------------------------------------------------------- analysis of a trajectory
def inside_walker_circle(traj: Mapping[str, np.ndarray]) -> np.ndarray:
    """Per step: the robot's centre lies inside an enlarged obstacle circle the planner was given
    (Eq. 8.4 / 8.11 on the perceived radius) that belongs to a walker, not to the target."""
    pose, peds = np.asarray(traj["pose"]), np.asarray(traj["peds"])
    circ = np.asarray(traj["obstacle_circles"])
    ti = int(traj["target_index"])
    walkers = np.array([i for i in range(peds.shape[1]) if i != ti], dtype=int)
    if circ.ndim != 3 or circ.shape[1] == 0 or walkers.size == 0:
        return np.zeros(len(pose), bool)
    d_robot = np.linalg.norm(circ[:, :, :2] - pose[:, None, :2], axis=2)
    d_walker = np.linalg.norm(circ[:, :, None, :2] - peds[:, None, walkers], axis=3)
    with np.errstate(invalid="ignore"):
        d_walker = np.nanmin(np.where(np.isfinite(d_walker), d_walker, np.inf), axis=2)
        hit = (d_robot < circ[:, :, 2]) & (d_walker < WALKER_MATCH_M)
    return hit.any(axis=1)


def snapshot_times(traj: Mapping[str, np.ndarray], n: int = 4,
                   period_s: float = SNAPSHOT_PERIOD_S) -> np.ndarray:
    """``n`` instants ``period_s`` apart around the run's obstacle event, as the thesis chose
    them: from one period before the first step with the robot's centre inside a walker's
    enlarged circle, else from one period before the closest approach to a walker (or the start)."""
    t = np.asarray(traj["t"], float)
    inside = inside_walker_circle(traj)
    if inside.any():
        t_event = t[int(np.argmax(inside))]
    else:
        peds, pose = np.asarray(traj["peds"]), np.asarray(traj["pose"])
        ti = int(traj["target_index"])
        others = [i for i in range(peds.shape[1]) if i != ti]
        if others:
            d = np.linalg.norm(peds[:, others] - pose[:, None, :2], axis=2)
            d = np.where(np.isfinite(d), d, np.inf).min(axis=1)
            t_event = t[int(np.argmin(d))] if np.isfinite(d).any() else t[0]
        else:
            t_event = t[0]
    t0 = max(t[0], t_event - period_s)
    t0 = min(t0, max(t[0], t[-1] - (n - 1) * period_s))
    return t0 + period_s * np.arange(n)


def _step_at(t: np.ndarray, when: float) -> int:
    return int(np.clip(np.searchsorted(t, when - 1e-9), 0, len(t) - 1))


# ---------------------------------------------------------------- Fig. 6.16
def read_gain_grid(results_csv: Path) -> Dict[str, np.ndarray]:
    """k1, k2, k3, distance_cost, derivative_cost of the finished cells of a gain-grid sweep."""
    with open(results_csv, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("status", "ok") == "ok"]
    missing = [c for c in _GAIN_COLUMNS if not rows or c not in rows[0]]
    if missing:
        raise ScenarioError(f"{results_csv}: not a gain-grid sweep (no column {missing[0]!r})")
    return {c: np.array([float(r[c]) for r in rows]) for c in _GAIN_COLUMNS}


def is_gain_grid_sweep(folder: Path) -> bool:
    p = Path(folder) / "results.csv"
    if not p.is_file():
        return False
    with open(p, newline="", encoding="utf-8") as fh:
        header = next(csv.reader(fh), [])
    return all(c in header for c in _GAIN_COLUMNS)


def gain_grid_figure(grid: Mapping[str, np.ndarray], title: str = "") -> Any:
    """Fig. 6.16: (a) distance cost and (b) derivative cost (Eq. 6.20-6.21) at every (k1, k2, k3)
    of the grid, as coloured points in 3-D."""
    plt = _plt()
    fig = plt.figure(figsize=(12, 5.2))
    for j, (key, label) in enumerate((("distance_cost", "(a) Distance Cost"),
                                      ("derivative_cost", "(b) Derivative Cost"))):
        ax = fig.add_subplot(1, 2, j + 1, projection="3d")
        sc = ax.scatter(grid["k1"], grid["k2"], grid["k3"], c=grid[key], cmap="viridis", s=18,
                        depthshade=False)
        ax.set_xlabel("k1")
        ax.set_ylabel("k2")
        ax.set_zlabel("k3")
        ax.set_title(label)
        fig.colorbar(sc, ax=ax, shrink=0.7, pad=0.1, label=key)
    n = len(grid["k1"])
    fig.suptitle(title or f"Stabilized feedback grid search ({n} cells)")
    return fig


def write_gain_grid_figure(sweep_dir: Path, out_dir: Optional[Path] = None) -> List[Path]:
    """Fig. 6.16 from ``sweep_dir/results.csv`` into ``out_dir`` (default ``sweep_dir/figures``)."""
    sweep_dir = Path(sweep_dir)
    grid = read_gain_grid(sweep_dir / "results.csv")
    out = Path(out_dir) if out_dir else sweep_dir / "figures"
    out.mkdir(parents=True, exist_ok=True)
    fig = gain_grid_figure(grid)
    path = out / "fig6_16_gain_grid.png"
    _save(fig, path)
    return [path]


# ---------------------------------------------------------------- ch. 8 run figures
def _capsule_outline(seg: np.ndarray, radius: float) -> np.ndarray:
    """Outline of the capsule around segment ``seg`` (2, 2): a half circle at each end."""
    a, b = np.asarray(seg[0], float), np.asarray(seg[1], float)
    ang = float(np.arctan2(*(a - b)[::-1]))
    half = np.linspace(-np.pi / 2, np.pi / 2, 16)
    front = a + radius * np.column_stack([np.cos(ang + half), np.sin(ang + half)])
    rear = b + radius * np.column_stack([np.cos(ang + np.pi + half), np.sin(ang + np.pi + half)])
    return np.vstack([front, rear, front[:1]])


def _draw_scene(ax, traj: Mapping[str, np.ndarray], k: int, view_m: float) -> None:
    """One snapshot panel at step ``k``, centred on the robot, ``view_m`` wide."""
    pose = np.asarray(traj["pose"])
    peds = np.asarray(traj["peds"])
    radii = np.asarray(traj["ped_radii"])
    ti = int(traj["target_index"])
    circ = np.asarray(traj["obstacle_circles"]) if "obstacle_circles" in traj else np.zeros((len(pose), 0, 3))
    e = np.linspace(0.0, 2.0 * np.pi, 48)
    ax.plot(pose[: k + 1, 0], pose[: k + 1, 1], color="tab:blue", lw=1.2)
    for c in circ[k] if circ.ndim == 3 and circ.shape[1] else ():
        if np.all(np.isfinite(c)):  # enlarged obstacle as the planner saw it
            ax.fill(c[0] + c[2] * np.cos(e), c[1] + c[2] * np.sin(e), color="tab:red", alpha=0.18)
            ax.plot(c[0] + c[2] * np.cos(e), c[1] + c[2] * np.sin(e), color="tab:red", lw=0.8)
    for i in range(peds.shape[1]):
        p = peds[k, i]
        if not np.all(np.isfinite(p)):
            continue
        color = "tab:green" if i == ti else "0.25"
        ax.fill(p[0] + radii[i] * np.cos(e), p[1] + radii[i] * np.sin(e), color=color, alpha=0.8)
        if i == ti:
            ax.plot(peds[: k + 1, i, 0], peds[: k + 1, i, 1], color="tab:green", lw=0.8, ls="--")
    outline = _capsule_outline(footprint_segment(pose[k]), FOOTPRINT_RADIUS_M)
    ax.fill(outline[:, 0], outline[:, 1], color="tab:blue", alpha=0.3)  # Qolo's footprint
    ax.plot(pose[k, 0], pose[k, 1], "o", color="tab:blue", ms=4)
    th = pose[k, 2]
    ax.arrow(pose[k, 0], pose[k, 1], 0.6 * np.cos(th), 0.6 * np.sin(th), color="tab:blue",
             width=0.03, length_includes_head=True)
    if "heading_reference" in traj and np.isfinite(traj["heading_reference"][k]):
        tr = float(traj["heading_reference"][k])
        ax.arrow(pose[k, 0], pose[k, 1], 0.6 * np.cos(tr), 0.6 * np.sin(tr), color="tab:orange",
                 width=0.015, length_includes_head=True)
    ax.set_xlim(pose[k, 0] - view_m / 2, pose[k, 0] + view_m / 2)
    ax.set_ylim(pose[k, 1] - view_m / 2, pose[k, 1] + view_m / 2)
    ax.set_aspect("equal")


def snapshot_figure(traj: Mapping[str, np.ndarray], times: Optional[Sequence[float]] = None,
                    title: str = "", view_m: float = 6.0) -> Any:
    """Figs 8.4, 8.8, 8.12, 8.16, 8.18: the scene at instants 0.75 s apart (robot footprint, its
    heading (blue) and the desired heading (orange), the walkers, the target and the enlarged
    obstacle circles the planner was given)."""
    plt = _plt()
    t = np.asarray(traj["t"], float)
    times = snapshot_times(traj) if times is None else np.asarray(times, float)
    fig, axes = plt.subplots(1, len(times), figsize=(3.6 * len(times), 3.9), squeeze=False)
    for j, (ax, when) in enumerate(zip(axes[0], times)):
        k = _step_at(t, when)
        _draw_scene(ax, traj, k, view_m)
        ax.set_title(f"({chr(97 + j)}) t = {t[k]:.2f} s")
        ax.set_xlabel("x [m]")
        if j == 0:
            ax.set_ylabel("y [m]")
    fig.suptitle(title or "Simulation (every 0.75 s)")
    return fig


def heading_figure(traj: Mapping[str, np.ndarray], title: str = "") -> Any:
    """Figs 8.1, 8.5, 8.9: the path, and the robot's heading against the desired heading the
    controller was given (Eq. 6.49-6.53), both unwrapped from the same start."""
    plt = _plt()
    t = np.asarray(traj["t"], float)
    pose = np.asarray(traj["pose"])
    ref = np.asarray(traj["heading_reference"], float)
    theta = np.unwrap(pose[:, 2])
    # the reference on the same branch as the heading at each step: θ + wrap(θ_ref − θ)
    desired = theta + wrap_angle(np.where(np.isfinite(ref), ref, pose[:, 2]) - pose[:, 2])
    desired = np.where(np.isfinite(ref), desired, np.nan)
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.6), gridspec_kw={"width_ratios": [1, 1.4]})
    peds = np.asarray(traj["peds"])
    ti = int(traj["target_index"])
    for i in range(peds.shape[1]):
        style = dict(color="tab:green", lw=1.5, label="target") if i == ti else dict(color="0.6", lw=0.8)
        a0.plot(peds[:, i, 0], peds[:, i, 1], **style)
    a0.plot(pose[:, 0], pose[:, 1], color="tab:blue", lw=2, label="robot")
    a0.set_aspect("equal")
    a0.set_xlabel("x [m]")
    a0.set_ylabel("y [m]")
    a0.legend(fontsize=8)
    a0.set_title("(a) Path")
    a1.plot(t, np.degrees(theta), color="tab:blue", lw=1.2, label="heading θ")
    a1.plot(t, np.degrees(desired), color="tab:orange", lw=1.2, ls="--", label="desired heading θ_ref")
    inside = inside_walker_circle(traj) if "obstacle_circles" in traj else np.zeros(len(t), bool)
    if inside.any():
        a1.fill_between(t, 0, 1, where=inside, color="tab:red", alpha=0.15,
                        transform=a1.get_xaxis_transform(), label="inside a walker's enlarged circle")
    a1.set_xlabel("t [s]")
    a1.set_ylabel("angle [deg]")
    a1.legend(fontsize=8)
    a1.set_title("(b) Heading vs desired heading")
    fig.suptitle(title or "Heading")
    fig.tight_layout()
    return fig


def write_run_thesis_figures(traj: Mapping[str, np.ndarray], out_dir: Path, name: str) -> List[Path]:
    """The heading plot and the snapshot sequence of one run (skipped, with a log line, for a
    trajectory written before the desired heading was stored)."""
    if "heading_reference" not in traj or "obstacle_circles" not in traj:
        log.info("%s: trajectory has no heading_reference/obstacle_circles; no ch. 8 figures", name)
        return []
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for fig, fname in ((heading_figure(traj, f"{name}: heading"), "run_heading.png"),
                       (snapshot_figure(traj, title=f"{name}: every {SNAPSHOT_PERIOD_S} s"),
                        "run_snapshots.png")):
        p = out_dir / fname
        _save(fig, p)
        paths.append(p)
    return paths


def _save(fig: Any, path: Path) -> None:
    atomic_savefig(fig, path, dpi=110)  # never through a link
    _plt().close(fig)
