"""Every policy of ``pipeline.policy`` runs a crowd scenario to the end in MuJoCo (LIDAR perception,
walls and counter-flows of the corridor), with finite commands inside the Table 6.1 limits and
no stage failure; metrics.json names the policy."""

import tomllib

import numpy as np
import pytest

from experiments.config import list_scenarios, parse_scenario
from experiments.runner import run_episode
from pipeline.policy import POLICIES

DURATION_S = 8.0


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_policy_runs_the_corridor_crowd_to_the_end(name, tmp_path):
    data = tomllib.loads(list_scenarios()["crowd_corridor"].read_text())
    data["duration_s"] = DURATION_S
    data.setdefault("pipeline", {})["policy"] = name
    data["pipeline"]["deadline_ms"] = 1.0e4  # a loaded machine must not change the trajectory
    sc = parse_scenario(data, "crowd_corridor")
    res = run_episode(sc, seed=0, out_dir=tmp_path, rerun=False)
    m = res.metrics
    assert m["pipeline"]["policy"] == name
    assert m["sim_time_s"] == pytest.approx(DURATION_S, abs=0.06)
    assert m["solver_failures"] == 0, m["command_status"]
    assert m["pipeline"]["fault_counts"] == {}
    traj = np.load(next(tmp_path.rglob("trajectory.npz")))
    cmd = traj["command"]
    lim = sc.robot.limits()
    assert np.all(np.isfinite(cmd))
    assert np.all(cmd[:, 0] <= lim.v_max_mps + 1e-9) and np.all(cmd[:, 0] >= lim.v_min_mps - 1e-9)
    assert np.all(np.abs(cmd[:, 1]) <= lim.omega_max_radps + 1e-9)
    # it drove (not frozen by the counter-flow): at least 1.5 m of path in 8 s
    assert m["motion"]["path_length_m"] > 1.5, m["motion"]
