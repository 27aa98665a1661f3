"""Switches that put back what the thesis did, measured in closed loop (docs/thesis.md):
the walkers static to the ch. 8 planner (``planning.use_obstacle_velocities = false``) and the
bounded MPC's DS modulated at P (``bounded_mpc.modulate_at = "look_ahead"``, §6.6)."""

import numpy as np
import pytest

from experiments.config import load_scenario, resolve_scenario
from experiments.runner import run_episode


def _run(name, tmp_path, *overrides):
    sc = load_scenario(resolve_scenario(name), [("pipeline.deadline_ms", 1e4), *overrides])
    res = run_episode(sc, seed=0, out_dir=tmp_path, rerun=False)
    return res.metrics, dict(np.load(res.out_dir / "trajectory.npz"))


@pytest.mark.slow
def test_ch8_test3_with_static_walkers_passes_the_crossing_walker_closer(tmp_path):
    """§8.1 Test 3 without the walkers' velocities: no contact, but the clearance falls from
    0.24 m (with them) to 0.11 m (measured, seed 0)."""
    key = "pipeline.planning.use_obstacle_velocities"
    with_v, _ = _run("thesis_ch8_sim_target_test3", tmp_path / "on", ("duration_s", 12.0))
    static, _ = _run("thesis_ch8_sim_target_test3", tmp_path / "off", ("duration_s", 12.0),
                     (key, False))
    assert with_v["collisions"] == 0 and static["collisions"] == 0
    assert static["min_clearance_m"] < with_v["min_clearance_m"] - 0.05


def test_bounded_mpc_modulated_at_p_passes_the_obstacles_closer(tmp_path):
    """§6.6.1 Test 2 (N = 20): at P the clearance is 0.18 m, at the centre 0.28 m (35 s runs)."""
    common = (("pipeline.control.controller", "bounded_mpc"), ("pipeline.control.horizon", 20),
              ("duration_s", 20.0))
    centre, _ = _run("thesis_ch6_moving_target", tmp_path / "c", *common)
    at_p, traj = _run("thesis_ch6_moving_target", tmp_path / "p", *common,
                      ("pipeline.control.bounded_mpc.modulate_at", "look_ahead"))
    assert at_p["collisions"] == 0
    assert at_p["min_clearance_m"] < centre["min_clearance_m"] - 0.05
    assert np.mean(traj["command"][:, 0] < -0.05) == 0.0
