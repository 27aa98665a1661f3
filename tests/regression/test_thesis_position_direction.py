"""The position nMPC (§6.4) on §6.5.1's moving target: with the velocity form's direction-of-travel
rule (``nmpc_position.travel_direction``) it follows forwards from N = 10 on; with the literal
cost it reverses (docs/thesis.md, "The position nMPC's direction of travel")."""

import numpy as np
import pytest

from experiments.config import load_scenario, resolve_scenario
from experiments.runner import run_episode


def _run(tmp_path, horizon, travel_direction):
    sc = load_scenario(resolve_scenario("thesis_ch6_moving_target"), [
        ("pipeline.deadline_ms", 1e4), ("duration_s", 15.0),
        ("pipeline.control.controller", "nmpc_position"), ("pipeline.control.horizon", horizon),
        ("pipeline.control.nmpc_position.travel_direction", travel_direction)])
    res = run_episode(sc, seed=0, out_dir=tmp_path, rerun=False)
    traj = dict(np.load(res.out_dir / "trajectory.npz"))
    settled = traj["t"] >= 3.0
    return res.metrics, float(np.mean(traj["command"][settled, 0] < -0.05))


@pytest.mark.parametrize("horizon", [10, 20, 30])
def test_position_nmpc_with_direction_rule_follows_the_moving_target_forwards(horizon, tmp_path):
    """Measured over 35 s: 0.3-0.6 % of the steps backwards at N = 10-30, no contact."""
    m, backwards = _run(tmp_path, horizon, True)
    assert backwards <= 0.02, f"reversing in {backwards:.0%} of the steps after 3 s"
    assert m["collisions"] == 0 and m["solver_failures"] == 0


def test_position_nmpc_without_direction_rule_reverses_on_the_moving_target(tmp_path):
    """Measured over 35 s: 98.9 % of the steps backwards at N = 20."""
    _, backwards = _run(tmp_path, 20, False)
    assert backwards > 0.9
