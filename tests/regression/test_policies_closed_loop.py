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


def _dense(governor: bool, seed: int, tmp_path):
    data = tomllib.loads(list_scenarios()["crowd_density_0.65"].read_text())
    data["duration_s"] = 20.0
    data["pipeline"]["deadline_ms"] = 1.0e4
    data["pipeline"]["policies"] = {"ds_mpc": {"speed_governor": governor}}
    sc = parse_scenario(data, "crowd_density_0.65")
    out = tmp_path / f"{governor}-{seed}"
    return run_episode(sc, seed=seed, out_dir=out, rerun=False).metrics


def test_footprint_governor_removes_the_thesis_stacks_at_fault_contacts_in_a_dense_crowd(tmp_path):
    # measured (20 s, seeds 0-2): without it 10 / 20 / 11 contacts, 9 / 16 / 10 at fault; with it
    # 1 / 1 / 0 contacts, none at fault, 4.1-5.7 m of path (baselines sweep, 10 seeds x 40 s:
    # 24.7 -> 0.2 at-fault contacts per run)
    seeds = (0, 1, 2)
    off = [_dense(False, s, tmp_path) for s in seeds]
    on = [_dense(True, s, tmp_path) for s in seeds]
    off_fault = sum(m["collisions_at_fault"] for m in off)
    on_fault = sum(m["collisions_at_fault"] for m in on)
    assert off_fault >= 15, [m["collisions_at_fault"] for m in off]  # the weakness it addresses
    assert on_fault <= 2, [m["collisions_at_fault"] for m in on]
    assert all(m["solver_failures"] == 0 for m in on)
    # it still moves through the crowd (not frozen in place): ≥ 2 m of path in 20 s on each seed
    assert all(m["motion"]["path_length_m"] >= 2.0 for m in on), [m["motion"] for m in on]
