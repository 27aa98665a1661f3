"""Thesis-style figures of a control run (Fig. 6.1–6.44): path, inputs, input derivatives, compute
time, errors; and the grid-search cost plot (Fig. 6.16).

matplotlib is imported inside the functions (Agg backend), so importing this module is cheap and
the rest of the pipeline never depends on matplotlib.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from pipeline.types import RobotLimits

__all__ = ["plot_control_run", "plot_grid_search"]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_control_run(
    log: Dict[str, np.ndarray],
    out_dir,
    prefix: str = "control",
    obstacles: Optional[Iterable[Tuple[Sequence[float], Sequence[float]]]] = None,
    goal: Optional[Sequence[float]] = None,
    limits: RobotLimits = RobotLimits(),
    deadline_ms: float = 50.0,
    title: str = "",
) -> List[Path]:
    """Write PNGs for one run; return their paths.

    ``log``: arrays keyed t_s, pose (T × 3); optional measured_pose, v, omega, v_ref, omega_ref
    (bounded MPC reference, Fig. 6.36a), solve_ms, error (T × 3), dt_s.  ``obstacles``: (centre,
    semi-axes) of axis-aligned ellipses to draw.  Missing keys skip the corresponding figure.
    """
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: List[Path] = []
    t = np.asarray(log["t_s"], dtype=float)
    pose = np.asarray(log["pose"], dtype=float)
    dt = float(log["dt_s"]) if "dt_s" in log else (float(t[1] - t[0]) if len(t) > 1 else 0.05)

    def save(fig, name):
        p = out / f"{prefix}_{name}.png"
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    # path (Fig. 6.17a, 6.25, 6.35a …)
    fig, ax = plt.subplots(figsize=(7, 4))
    if "measured_pose" in log:
        mp = np.asarray(log["measured_pose"])
        ax.plot(mp[:, 0], mp[:, 1], ".", ms=2, color="0.6", label="perceived")
    ax.plot(pose[:, 0], pose[:, 1], "-", lw=1.5, label="robot")
    ax.plot(pose[0, 0], pose[0, 1], "go", label="start")
    if goal is not None:
        ax.plot(goal[0], goal[1], "r*", ms=12, label="goal")
    for centre, axes in obstacles or ():
        th = np.linspace(0, 2 * np.pi, 100)
        ax.fill(centre[0] + axes[0] * np.cos(th), centre[1] + axes[1] * np.sin(th),
                color="tab:red", alpha=0.35)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or "Path")
    ax.legend(loc="best", fontsize=8)
    save(fig, "path")

    if "v" in log and "omega" in log:
        v, w = np.asarray(log["v"]), np.asarray(log["omega"])
        # inputs (Fig. 6.19, 6.27a …)
        fig, axs = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        for a, sig, ref_key, lim_lo, lim_hi, lab in (
            (axs[0], v, "v_ref", limits.v_min_mps, limits.v_max_mps, "v [m/s]"),
            (axs[1], w, "omega_ref", -limits.omega_max_radps, limits.omega_max_radps, "ω [rad/s]"),
        ):
            if ref_key in log:
                a.plot(t, np.asarray(log[ref_key]), color="0.6", lw=1, label="reference")
            a.plot(t, sig, lw=1.2, label="command")
            a.axhline(lim_lo, color="r", ls="--", lw=0.8)
            a.axhline(lim_hi, color="r", ls="--", lw=0.8)
            a.set_ylabel(lab)
            a.legend(loc="best", fontsize=8)
        axs[1].set_xlabel("t [s]")
        axs[0].set_title("Control inputs")
        save(fig, "inputs")
        # derivatives (Eq. 6.20; Fig. 6.27b …)
        fig, axs = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        for a, sig, lim, lab in ((axs[0], v, limits.accel_max_mps2, "dv/dt [m/s²]"),
                                 (axs[1], w, limits.ang_accel_max_radps2, "dω/dt [rad/s²]")):
            a.plot(t[1:], np.diff(sig) / dt, lw=1)
            a.axhline(lim, color="r", ls="--", lw=0.8)
            a.axhline(-lim, color="r", ls="--", lw=0.8)
            a.set_ylabel(lab)
        axs[1].set_xlabel("t [s]")
        axs[0].set_title("Control input derivatives")
        save(fig, "input_derivatives")

    if "solve_ms" in log:
        ms = np.asarray(log["solve_ms"], dtype=float)
        fig, ax = plt.subplots(figsize=(7, 3))
        ax.plot(t, ms, lw=0.8)
        ax.axhline(deadline_ms, color="r", ls="--", lw=0.8, label=f"deadline {deadline_ms:g} ms")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("compute time [ms]")
        ax.set_title(f"Computation time (median {np.median(ms):.2f} ms, max {ms.max():.2f} ms)")
        ax.legend(loc="best", fontsize=8)
        save(fig, "compute_time")

    if "error" in log:
        err = np.asarray(log["error"], dtype=float)
        fig, ax = plt.subplots(figsize=(7, 3))
        for i, lab in enumerate(("e_x [m]", "e_y [m]", "e_θ [rad]")):
            ax.plot(t, err[:, i], label=lab)
        ax.set_xlabel("t [s]")
        ax.set_title("Errors")
        ax.legend(loc="best", fontsize=8)
        save(fig, "errors")
    return paths


def plot_grid_search(rows: Sequence[Dict[str, float]], out_dir, prefix: str = "grid") -> List[Path]:
    """Fig. 6.16: distance and derivative cost over (k1, k2, k3), one 3-D scatter each."""
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    k = np.array([[r["k1"], r["k2"], r["k3"]] for r in rows])
    paths = []
    for key, title in (("distance_cost", "Distance cost"), ("derivative_cost", "Derivative cost")):
        c = np.array([r[key] for r in rows])
        fig = plt.figure(figsize=(6, 5))
        ax = fig.add_subplot(projection="3d")
        sc = ax.scatter(k[:, 0], k[:, 1], k[:, 2], c=c, cmap="viridis", s=18)
        fig.colorbar(sc, ax=ax, shrink=0.7, pad=0.12)
        ax.set_xlabel("k1")
        ax.set_ylabel("k2")
        ax.set_zlabel("k3")
        ax.set_title(title)
        p = out / f"{prefix}_{key}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
