"""Streamline figures of the DS fields of thesis ch. 5 (Figures 5.2-5.17).

matplotlib is imported inside :func:`plot_thesis_figures` only (Agg backend), so importing this
module costs nothing and ``pipeline`` stays importable without a display.  The fields are
computed with :func:`pipeline.planning.modulation.modulated_field` in "thesis settings" (no
saturation, no influence radius, tail effect on, no velocity decay) unless a figure says
otherwise; points inside obstacles are blanked, as in the thesis's plots.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Callable, Dict, Iterable, List, Optional

import numpy as np

from pipeline.planning.config import ModulationConfig
from pipeline.planning.modulation import ellipse_gamma, linear_ds, modulated_field
from pipeline.planning.reference_points import cluster_reference_points

__all__ = ["plot_thesis_figures", "figure_specs"]

_log = logging.getLogger(__name__)

THESIS = ModulationConfig(
    max_speed_mps=1e9, influence_radius_m=np.inf, tail_effect=True, obstacle_velocity_decay=False
)
# the thesis's standard ellipse (§5.5): r_x = 0.5, r_y = 2, C = (1, 3), θ = π/6
_C, _AX, _TH = np.array([1.0, 3.0]), np.array([0.5, 2.0]), np.pi / 6


def _grid(xlim, ylim, n=80):
    xs = np.linspace(*xlim, n)
    ys = np.linspace(*ylim, n)
    X, Y = np.meshgrid(xs, ys)
    return X, Y, np.stack([X.ravel(), Y.ravel()], 1)


def _draw_ellipses(ax, centers, axes, angles, refs=None, color="0.35"):
    from matplotlib.patches import Ellipse

    for k in range(len(centers)):
        ax.add_patch(Ellipse(centers[k], 2 * axes[k][0], 2 * axes[k][1], angle=np.degrees(angles[k]),
                             facecolor=color, edgecolor="k", alpha=0.8, zorder=3))
        if refs is not None:
            ax.plot(*refs[k], "w+", ms=7, zorder=4)


def _stream(ax, xlim, ylim, centers, axes, angles, attractor, att_vel=(0.0, 0.0), gain=1.0,
            refs=None, vel=None, om=None, cfg=THESIS, n=80):
    X, Y, pts = _grid(xlim, ylim, n)
    f = linear_ds(pts, attractor, att_vel, gain)
    centers = np.asarray(centers, float).reshape(-1, 2)
    if len(centers):
        res = modulated_field(pts, f, centers, axes, angles, refs, vel, om, cfg)
        v = res.velocity.copy()
        v[res.inside] = np.nan
    else:
        v = f
    U, V = v[:, 0].reshape(X.shape), v[:, 1].reshape(X.shape)
    speed = np.hypot(U, V)
    ax.streamplot(X, Y, U, V, color=np.nan_to_num(speed), cmap="viridis", density=1.3, linewidth=0.8,
                  arrowsize=0.8)
    if len(centers):
        _draw_ellipses(ax, centers, axes, angles, refs)
    ax.plot(*attractor, "r*", ms=12, zorder=5)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _potential(ax, xlim, ylim, attractor, att_vel=(0.0, 0.0), gain=1.0):
    X, Y, pts = _grid(xlim, ylim, 120)
    d = pts - np.asarray(attractor)
    U = 0.5 * gain * np.sum(d * d, 1) - d @ np.asarray(att_vel, float)  # Eq. 5.26 / 5.28
    cs = ax.contourf(X, Y, U.reshape(X.shape), 30, cmap="magma")
    ax.figure.colorbar(cs, ax=ax, shrink=0.8)
    ax.set_aspect("equal")
    ax.set_title("potential U")


def _fig_ds(attractor, gain=1.0, att_vel=(0.0, 0.0), title=""):
    def make(plt):
        fig, axs = plt.subplots(1, 2, figsize=(11, 4.6))
        _potential(axs[0], (-5, 5), (-5, 5), attractor, att_vel, gain)
        _stream(axs[1], (-5, 5), (-5, 5), np.zeros((0, 2)), [], [], attractor, att_vel, gain)
        axs[1].set_title(title)
        return fig
    return make


def _fig_single(ref=None, att_vel=(1.0, 0.0), title=""):
    def make(plt):
        fig, ax = plt.subplots(figsize=(6, 6))
        refs = None if ref is None else np.asarray(ref, float)[None]
        _stream(ax, (-2, 4), (-1, 7), _C[None], _AX[None], [_TH], [0.0, 0.0], att_vel, refs=refs)
        ax.set_title(title)
        return fig
    return make


def _fig_gamma_c(c):
    def make(plt):
        cfg = ModulationConfig(max_speed_mps=1e9, influence_radius_m=np.inf, tail_effect=True,
                               obstacle_velocity_decay=False, gamma_c=c)
        fig, axs = plt.subplots(1, 3, figsize=(15, 5))
        X, Y, pts = _grid((-2, 4), (-1, 7), 120)
        g, _, _ = ellipse_gamma(pts, _C[None], _AX[None], [_TH], c=c)
        g = np.maximum(g[:, 0], 1.0)  # Γ := 1 inside (§5.6)
        for ax, val, name in ((axs[0], g, "Γ"), (axs[1], 1.0 / g, "1/Γ")):
            cs = ax.contourf(X, Y, val.reshape(X.shape), 30, cmap="viridis")
            fig.colorbar(cs, ax=ax, shrink=0.8)
            _draw_ellipses(ax, _C[None], _AX[None], [_TH])
            ax.set_aspect("equal")
            ax.set_title(f"{name}, c = {c:g} (Eq. 5.30)")
        _stream(axs[2], (-2, 4), (-1, 7), _C[None], _AX[None], [_TH], [0.0, 0.0], (1.0, 0.0), cfg=cfg)
        axs[2].set_title(f"streamlines, c = {c:g}")
        return fig
    return make


def _fig_moving_obstacle(att_vel):
    def make(plt):
        fig, axs = plt.subplots(1, 3, figsize=(15, 5.5))
        for ax, ry in zip(axs, (2.0, 1.0, 0.5)):
            _stream(ax, (-2, 4), (-1, 7), _C[None], [[0.5, ry]], [_TH], [0.0, 0.0], att_vel,
                    vel=[[-0.5, -0.5]], om=[-np.pi / 3])
            ax.set_title(f"r_y = {ry:g}, v = (-0.5, -0.5), ω = -π/3")
        return fig
    return make


_SIX = (
    np.array([[2.0, 1.5], [5.0, -1.0], [7.5, 2.0], [3.5, -3.0], [8.0, -2.5], [5.5, 3.5]]),
    np.array([[0.6, 0.3], [0.4, 0.8], [0.5, 0.5], [0.7, 0.4], [0.3, 0.6], [0.5, 0.3]]),
    np.array([0.3, -0.4, 0.0, 1.0, 0.2, -0.8]),
)


def _fig_multi(plt):
    fig, ax = plt.subplots(figsize=(8, 6))
    _stream(ax, (-1, 11), (-5, 5), *_SIX, [10.0, 0.0])
    ax.set_title("Multiple obstacles (Alg. 3)")
    return fig


def _fig_overlap(plt):
    centers = np.array([[4.0, 2.0], [5.0, 2.5], [4.0, -2.0], [5.0, -2.5]])
    axes = np.array([[1.0, 0.4], [0.4, 1.2], [1.0, 0.4], [0.4, 1.2]])
    angles = np.zeros(4)
    refs = centers.copy()
    shared, _ = cluster_reference_points(centers[:2], axes[:2], angles[:2])
    refs[:2] = shared  # top pair: shared reference point; bottom pair: own centres
    fig, ax = plt.subplots(figsize=(8, 6))
    _stream(ax, (-1, 11), (-5, 5), centers, axes, angles, [10.0, 0.0], refs=refs)
    ax.set_title("Overlapping obstacles: shared reference (top) vs own centres (bottom)")
    return fig


def _fig_attractor_inside(plt):
    fig, axs = plt.subplots(2, 2, figsize=(11, 10))
    cases = (("a", [0.1, 0.1]), ("b", [1.1, 0.1]), ("c", [0.5, 0.1]), ("d", [1.0, 0.0]))
    for ax, (name, c) in zip(axs.ravel(), cases):
        _stream(ax, (-3, 3), (-3, 3), [c], [[0.6, 0.6]], [0.0], [0.0, 0.0], (1.0, 0.0))
        ax.set_title(f"({name}) C = ξr = {tuple(c)}, ξa = (0, 0), ξ̇a = (1, 0)")
    return fig


def _fig_robot_shape(plt):
    from matplotlib.patches import Circle, FancyBboxPatch

    fig, ax = plt.subplots(figsize=(5, 5))
    # Qolo footprint (sim/constants.py: capsule front +0.05 m, rear −0.50 m, radius 0.40 m)
    ax.add_patch(FancyBboxPatch((-0.5, -0.3), 0.55, 0.6, boxstyle="round,pad=0.05", fc="0.8", ec="k"))
    ax.add_patch(Circle((-0.225, 0.0), 0.4 + 0.2, fill=False, ls="--", ec="b", label="r_robot (Eq. 5.31)"))
    ax.plot(0, 0, "k+")
    ax.set_xlim(-1.2, 0.8)
    ax.set_ylim(-1.0, 1.0)
    ax.set_aspect("equal")
    ax.legend(loc="upper right")
    ax.set_title("Qolo shape and robot radius")
    return fig


def _fig_side_attractor(plt):
    from pipeline.planning.attractor import side_attractor

    r_t = 0.3 + 0.4 + 0.2  # Fig. 5.17: r_robot = 0.4, ε_safe = 0.2 (Eq. 5.32, enlarged obstacle axes)
    xt, vt = np.array([2.0, 0.0]), np.array([0.3, 0.0])
    xa = side_attractor(xt, vt / np.hypot(*vt), "right", r_t)
    fig, ax = plt.subplots(figsize=(7, 6))
    _stream(ax, (-2, 5), (-3, 3), xt[None], [[r_t, r_t]], [0.0], xa, vt)
    ax.plot(*xt, "bo")
    ax.set_title("Target and fixed moving attractor on its right (Alg. 4)")
    return fig


def figure_specs() -> Dict[str, Callable]:
    """Name → figure builder (a fresh dict each call; no module-level registry)."""
    return {
        "fig5_02_ds_attractor_origin": _fig_ds([0.0, 0.0], 1.0, title="A = 1, ξa = (0, 0)"),
        "fig5_03_ds_attractor_3_3": _fig_ds([3.0, 3.0], 1.0, title="A = 1, ξa = (3, 3)"),
        "fig5_04a_ds_gain_3": _fig_ds([0.0, 0.0], 3.0, title="A = 3"),
        "fig5_04b_ds_gain_10": _fig_ds([0.0, 0.0], 10.0, title="A = 10"),
        "fig5_05_moving_attractor": _fig_ds([0.0, 0.0], 1.0, (1.0, 0.0), title="ξ̇a = (1, 0) (Eq. 5.29)"),
        "fig5_06_single_obstacle": _fig_single(None, title="single obstacle, ξr = C"),
        "fig5_07_single_obstacle_ref_offset": _fig_single([1.5, 2.0], title="single obstacle, ξr = (1.5, 2)"),
        "fig5_08_gamma_c1": _fig_gamma_c(1.0),
        "fig5_09_gamma_c3": _fig_gamma_c(3.0),
        "fig5_10_gamma_c10": _fig_gamma_c(10.0),
        "fig5_11_moving_obstacle_fixed_target": _fig_moving_obstacle((0.0, 0.0)),
        "fig5_12_moving_obstacle_moving_target": _fig_moving_obstacle((1.0, 0.0)),
        "fig5_13_multiple_obstacles": _fig_multi,
        "fig5_14_overlapping_obstacles": _fig_overlap,
        "fig5_15_attractor_inside_obstacle": _fig_attractor_inside,
        "fig5_16_robot_shape": _fig_robot_shape,
        "fig5_17_side_attractor": _fig_side_attractor,
    }


def plot_thesis_figures(out_dir, only: Optional[Iterable[str]] = None, dpi: int = 90) -> List[Path]:
    """Render the ch. 5 figures as PNG files in ``out_dir``; returns their paths.

    ``only``: names (keys of :func:`figure_specs`, or prefixes such as ``"fig5_06"``) to render.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    specs = figure_specs()
    names = list(specs)
    if only is not None:
        wanted = list(only)
        names = [n for n in names if any(n.startswith(w) for w in wanted)]
    paths: List[Path] = []
    for name in names:
        fig = specs[name](plt)
        path = out / f"{name}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        paths.append(path)
        _log.info("wrote %s", path)
    return paths
