"""docs/thesis.md's MuJoCo rows (experiments.thesis_rows): every row loads, and the quoted
quantities are computed from a run's files as the document defines them."""

import numpy as np
import pytest

from experiments.config import load_scenario, resolve_scenario
from experiments.thesis_rows import ROWS, row_numbers


def test_every_row_is_a_shipped_scenario_with_valid_overrides():
    for row in ROWS.values():
        sc = load_scenario(resolve_scenario(row.scenario), list(row.overrides))
        assert sc.name == row.scenario and row.seeds


def test_row_numbers_backwards_share_and_path_from_the_trajectory():
    t = np.arange(5) * 0.05
    traj = {
        "t": t,
        "command": np.array([[0.3, 0], [-0.1, 0], [-0.04, 0], [-0.3, 0], [0.2, 0]], float),
        "pose": np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [1, 1, 0], [2, 1, 0]], float),
        "target_index": np.array(-1),
    }
    metrics = {"collisions": 0, "min_clearance_m": 0.4, "solver_failures": 0,
               "motion": {"max_accel": 1.0, "max_jerk": 2.0, "distance_cost": 3.0},
               "target": {"mean_error_m": 0.5, "p95_error_m": 0.9}, "goal": {}}
    out = row_numbers(metrics, traj)
    assert out["backwards_share"] == pytest.approx(2 / 5)  # v < −0.05 m/s
    assert out["min_v_mps"] == pytest.approx(-0.3)
    assert out["path_m"] == pytest.approx(3.0)
    assert out["mean_error_m"] == 0.5 and "entry_steps" not in out
