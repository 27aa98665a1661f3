"""§6.5.1 Tests 2–4: the moving target followed with the velocity nMPC, forwards, at every horizon
of the default configuration (N = 20 is the default horizon)."""

import numpy as np
import pytest

from experiments.config import load_scenario, resolve_scenario
from experiments.runner import run_episode


def _run(name, tmp_path, *overrides):
    sc = load_scenario(resolve_scenario(name), [("pipeline.deadline_ms", 1e4), *overrides])
    res = run_episode(sc, seed=0, out_dir=tmp_path, rerun=False)
    return res.metrics, dict(np.load(res.out_dir / "trajectory.npz"))


def test_shipped_n15_moving_target_follows_forwards_without_contact(tmp_path):
    m, traj = _run("thesis_ch6_moving_target_n15", tmp_path)
    v = traj["command"][:, 0]
    assert (v < 0).mean() < 0.02  # the thesis cost alone reversed in 99 % of the steps
    assert m["success"] and m["collisions"] == 0


@pytest.mark.parametrize("horizon", [7, 10, 15, 20, 40])
def test_moving_target_is_followed_forwards_at_every_horizon(horizon, tmp_path):
    """Defaults apart from the horizon: after the 3 s start manoeuvre the robot drives forwards,
    facing the target's heading (+x), and keeps up (measured: 0 % backwards at every N)."""
    m, traj = _run("thesis_ch6_moving_target", tmp_path, ("duration_s", 15.0),
                   ("pipeline.control.horizon", horizon))
    t, v = traj["t"], traj["command"][:, 0]
    settled = t >= 3.0
    assert np.mean(v[settled] < -0.05) <= 0.02
    heading_error = np.abs(np.angle(np.exp(1j * traj["pose"][settled, 2])))
    assert np.degrees(heading_error.mean()) < 45.0  # reversing with the heading π off: ≈150°
    assert m["collisions"] == 0 and m["solver_failures"] == 0
