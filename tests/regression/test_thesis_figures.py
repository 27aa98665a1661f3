"""`qolo figures` makes the thesis's Fig. 6.16 (gain grid in 3-D), the ch. 8 heading plots
(Figs 8.1, 8.5, 8.9) and snapshot sequences (Figs 8.4, 8.8, ...), and their artists hold the
run's (or the sweep's) own numbers."""

import textwrap
import tomllib

import numpy as np
import pytest

from experiments.cli import main
from experiments.config import list_scenarios, parse_scenario
from experiments.runner import run_episode
from experiments.sweep import load_sweep, run_sweep
from experiments.thesis_figures import (
    SNAPSHOT_PERIOD_S,
    gain_grid_figure,
    heading_figure,
    inside_walker_circle,
    read_gain_grid,
    snapshot_figure,
    snapshot_times,
)
from pipeline.types import wrap_angle


@pytest.fixture(scope="module")
def test4_run(tmp_path_factory):
    """§8.1 Test 4 cut at 10 s: the crossing walker's entry happens about 7 s in."""
    data = tomllib.loads(list_scenarios()["thesis_ch8_sim_target_test4"].read_text())
    data["duration_s"] = 10.0
    data.setdefault("pipeline", {})["deadline_ms"] = 1.0e4
    out = tmp_path_factory.mktemp("fig") / "run"
    res = run_episode(parse_scenario(data, "t4"), seed=0, out_dir=out, rerun=False)
    d = np.load(res.out_dir / "trajectory.npz")
    return res.out_dir, {k: d[k] for k in d.files}


def test_trajectory_stores_the_desired_heading_and_planner_circles(test4_run):
    _, traj = test4_run
    n = len(traj["t"])
    assert traj["heading_reference"].shape == (n,) and np.isfinite(traj["heading_reference"]).all()
    assert traj["obstacle_circles"].shape[0] == n and traj["obstacle_circles"].shape[2] == 3
    # Test 4 uses the target's heading (Eq. 6.50): the reference is the target velocity's angle
    v_t = np.diff(traj["peds"][:, int(traj["target_index"])], axis=0) / 0.05
    moving = np.hypot(*v_t.T) > 0.2
    err = wrap_angle(traj["heading_reference"][1:][moving] - np.arctan2(v_t[moving, 1], v_t[moving, 0]))
    assert np.median(np.abs(err)) < 0.1, np.median(np.abs(err))


def test_qolo_figures_writes_heading_and_snapshot_figures(test4_run, capsys):
    run_dir, _ = test4_run
    assert main(["figures", str(run_dir)]) == 0
    names = {p.rsplit("/", 1)[-1] for p in capsys.readouterr().out.split()}
    assert {"run_heading.png", "run_snapshots.png"} <= names
    for n in ("run_heading.png", "run_snapshots.png"):
        assert (run_dir / "figures" / n).stat().st_size > 10_000


def test_heading_figure_plots_the_heading_and_its_reference(test4_run):
    _, traj = test4_run
    fig = heading_figure(traj)
    lines = {ln.get_label(): ln for ln in fig.axes[1].get_lines()}
    theta = np.radians(lines["heading θ"].get_ydata())
    ref = np.radians(lines["desired heading θ_ref"].get_ydata())
    assert np.allclose(wrap_angle(theta - traj["pose"][:, 2]), 0.0, atol=1e-9)
    assert np.allclose(wrap_angle(ref - traj["heading_reference"]), 0.0, atol=1e-9)
    assert np.all(np.abs(ref - theta) <= np.pi + 1e-9)  # drawn on the heading's branch


def test_snapshots_are_075_s_apart_around_the_walker_entry(test4_run):
    _, traj = test4_run
    inside = inside_walker_circle(traj)
    assert inside.any()
    times = snapshot_times(traj)
    assert np.allclose(np.diff(times), SNAPSHOT_PERIOD_S)
    t_entry = traj["t"][int(np.argmax(inside))]
    assert times[0] <= t_entry <= times[-1]
    fig = snapshot_figure(traj, times)
    assert len(fig.axes) == 4
    for ax, when in zip(fig.axes, times):
        k = int(np.searchsorted(traj["t"], when - 1e-9))
        x, y = traj["pose"][k, :2]
        dots = [ln for ln in ax.get_lines() if ln.get_marker() == "o"]
        assert dots and np.allclose(dots[0].get_xydata()[0], (x, y))
        assert ax.get_title().endswith(f"t = {traj['t'][k]:.2f} s")


def test_fig_6_16_plots_every_grid_cell_with_its_costs(tmp_path, capsys):
    spec = tmp_path / "grid.toml"
    spec.write_text(textwrap.dedent("""
        name = "grid_small"
        kind = "function"
        function = "experiments.sweep:gain_grid_cell"
        seeds = [0]
        [set]
        ds = "modulated"
        noise = true
        duration_s = 5.0
        [grid]
        k1 = [1.5, 15.0]
        k2 = [1.8, 18.0]
        k3 = [2.5, 25.0]
    """))
    res = run_sweep(load_sweep(spec), tmp_path / "out", backend="local", workers=0)
    assert not res.failed
    assert main(["figures", str(res.out_dir)]) == 0
    written = capsys.readouterr().out.split()
    assert [p.rsplit("/", 1)[-1] for p in written] == ["fig6_16_gain_grid.png"]
    assert (res.out_dir / "figures" / "fig6_16_gain_grid.png").stat().st_size > 10_000
    grid = read_gain_grid(res.out_dir / "results.csv")
    assert len(grid["k1"]) == 8
    fig = gain_grid_figure(grid)
    axes3d = [ax for ax in fig.axes if ax.name == "3d"]
    assert len(axes3d) == 2
    for ax, key in zip(axes3d, ("distance_cost", "derivative_cost")):
        pts = ax.collections[0]
        xs, ys, zs = (np.asarray(a) for a in pts._offsets3d)
        got = sorted(zip(xs, ys, zs, pts.get_array()))
        want = sorted(zip(grid["k1"], grid["k2"], grid["k3"], grid[key]))
        assert np.allclose(got, want)
    # k3 has no effect in DS tracking (δ ≡ 0 mod 2π): the costs pair up over k3
    costs = {(a, b): [] for a, b in zip(grid["k1"], grid["k2"])}
    for a, b, d in zip(grid["k1"], grid["k2"], grid["distance_cost"]):
        costs[(a, b)].append(d)
    assert all(np.ptp(v) < 1e-6 * max(1.0, max(v)) for v in costs.values())


def test_figures_of_a_csv_that_is_not_a_gain_grid_exit_2(tmp_path):
    (tmp_path / "results.csv").write_text("id,status,k1\nx,ok,1.0\n")
    # a folder with a results.csv but no gain columns is neither a run nor a gain grid
    assert main(["figures", str(tmp_path)]) == 2
