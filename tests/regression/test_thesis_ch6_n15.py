"""§6.5.1 Test 4: the moving target followed with the velocity nMPC at N = 15, forwards."""

import numpy as np

from experiments.config import load_scenario, resolve_scenario
from experiments.runner import run_episode


def test_shipped_n15_moving_target_follows_forwards_without_contact(tmp_path):
    sc = load_scenario(resolve_scenario("thesis_ch6_moving_target_n15"),
                       [("pipeline.deadline_ms", 1e4)])
    res = run_episode(sc, seed=0, out_dir=tmp_path, rerun=False)
    v = np.load(res.out_dir / "trajectory.npz")["command"][:, 0]
    assert (v < 0).mean() < 0.02  # the thesis cost alone reversed in 99 % of the steps
    assert res.metrics["success"] and res.metrics["collisions"] == 0
