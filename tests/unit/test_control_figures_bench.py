"""Figures (thesis Fig. 6.x style) are written; benchmark cases and the closed-loop helper run."""

import dataclasses

import numpy as np
import pytest

from pipeline.control import ControlConfig, make_controller
from experiments.tooling.control_cases import CASES, make_callable, run_case
from pipeline.control.closed_loop import moving_attractor_ds, run_closed_loop
from pipeline.control.stabilized_feedback import grid_search, simulate_to_pose


def test_plot_control_run_writes_thesis_style_figures(tmp_path):
    from experiments.tooling.control_figures import plot_control_run, plot_grid_search

    ctl = make_controller(ControlConfig(controller="bounded_mpc"))
    log = run_closed_loop(ctl, moving_attractor_ds(), duration_s=3.0,
                          rng=np.random.default_rng(0), state_noise_sigma=(0.03, 0.03, 0.04),
                          input_noise_fraction=0.05)
    assert {"v_ref", "omega_ref", "solve_ms", "measured_pose"} <= set(log)
    paths = plot_control_run(log, tmp_path, prefix="bmpc", obstacles=[((2.0, 0.0), (0.7, 0.3))],
                             goal=(10.0, 0.0))
    names = sorted(p.name for p in paths)
    assert names == ["bmpc_compute_time.png", "bmpc_input_derivatives.png", "bmpc_inputs.png",
                     "bmpc_path.png"]
    assert all(p.stat().st_size > 1000 for p in paths)
    sf = simulate_to_pose(duration_s=5.0)
    assert any("errors" in p.name for p in plot_control_run(sf, tmp_path, prefix="sf"))
    grid = plot_grid_search(grid_search(cells=[0, 7]), tmp_path)
    assert len(grid) == 2 and all(p.exists() for p in grid)


def test_bench_cases_include_thesis_baseline_and_run():
    assert "thesis_baseline_nmpc_velocity_N15" in CASES
    base = CASES["thesis_baseline_nmpc_velocity_N15"].config
    assert base.solver == "ipopt" and not base.warm_start and base.horizon == 15
    for h in (7, 15, 20, 40):
        assert f"nmpc_velocity_N{h}" in CASES and f"nmpc_position_N{h}" in CASES
    # behaviour, not timing: the 50 ms deadline is lifted so that a loaded machine cannot turn a
    # slow first (cold) solve into a fallback
    case = CASES["nmpc_velocity_N7"]
    r = run_case(dataclasses.replace(case, config=dataclasses.replace(case.config, deadline_ms=1e4)),
                 n_steps=20)
    assert r["n"] == 20 and r["failures"] == 0 and r["median_ms"] > 0.0
    assert make_callable("bounded_mpc_N20", n_steps=10)()["n"] == 10


def test_figures_module_does_not_import_matplotlib_eagerly():
    import subprocess
    import sys

    code = ("import sys, pipeline.control, experiments.tooling.control_figures, experiments.tooling.control_cases;"
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
