"""Thesis §8.1 Tests 1, 3, 4, 5 in closed loop: the robot's centre enters a walker's enlarged
circle (Eq. 8.4 / 8.11, as the planner saw it), is pushed out and recovers without contact.

The stories (thesis §8.1): Test 1 is pushed out facing backwards and reverses; Test 3 reverses;
Test 4 brakes and backs up a bit, then follows again; Test 5 crosses the border and is pushed out.
Each scenario makes a walker cross just ahead of the robot (see the scenario files).  The LIDAR
clustering (K-means initialisation) makes the runs seed-dependent, so every gate holds on every
seed of ``SEEDS``.  The runs are cut at 15 s: the entry happens 6-9 s in.

Test 1 against its own layout with ``update_reference_points = false``: the crossing walker's
enlarged circle overlaps the target's; with one shared reference point the two form one obstacle
and the robot backs off; with a reference point each, the robot squeezes between them and touches
the walker (measured: seeds 1, 2, 3 touch, seed 0 does not).
"""

import tomllib

import numpy as np
import pytest

from experiments.config import list_scenarios, parse_scenario
from experiments.runner import run_episode
from experiments.thesis_figures import inside_walker_circle

SEEDS = (0, 1, 2)
DURATION_S = 15.0


def _run(name, seed, tmp_path, **planning):
    data = tomllib.loads(list_scenarios()[name].read_text())
    data["duration_s"] = DURATION_S
    pipe = data.setdefault("pipeline", {})
    pipe["deadline_ms"] = 1.0e4  # no load-dependent fallbacks
    pipe.setdefault("planning", {}).update(planning)
    res = run_episode(parse_scenario(data, name), seed=seed, out_dir=tmp_path / f"{name}-{seed}",
                      rerun=False)
    return res.metrics, dict(np.load(res.out_dir / "trajectory.npz"))


def _entry_story(m, traj):
    """Common gates; returns (first entry index, last entry index, commanded v)."""
    inside = inside_walker_circle(traj)
    t, v = traj["t"], traj["command"][:, 0]
    assert inside.sum() >= 3, "the robot's centre never entered a walker's enlarged circle"
    k0, k1 = int(np.argmax(inside)), int(len(inside) - 1 - np.argmax(inside[::-1]))
    assert m["collisions"] == 0 and m["min_clearance_m"] > 0.1, (m["collisions"], m["min_clearance_m"])
    assert t[-1] - t[k1] >= 3.0, f"still inside a walker's circle at {t[k1]:.2f} s"
    # recovered: following again at the end (distance to the target's true position)
    ti = int(traj["target_index"])
    d_end = np.linalg.norm(traj["pose"][-20:, :2] - traj["peds"][-20:, ti], axis=1)
    # measured: at most 2.50 m (Test 3, seed 1: its long reversal ends in a turn round, after
    # which the robot is still closing the gap at the end of the run)
    assert d_end.max() < 2.75, d_end.max()
    return k0, k1, v


@pytest.mark.parametrize("seed", SEEDS)
def test_ch8_test1_enters_a_walker_and_is_pushed_out_backwards(seed, tmp_path):
    m, traj = _run("thesis_ch8_sim_target_test1", seed, tmp_path)
    k0, _, v = _entry_story(m, traj)
    assert v[k0:].min() < -0.2, v[k0:].min()  # measured −0.33 to −0.35


@pytest.mark.parametrize("seed", SEEDS)
def test_ch8_test3_enters_a_walker_and_reverses(seed, tmp_path):
    m, traj = _run("thesis_ch8_sim_target_test3", seed, tmp_path)
    k0, _, v = _entry_story(m, traj)
    assert v[k0:].min() < -0.15, v[k0:].min()  # measured −0.24 to −0.5


@pytest.mark.parametrize("seed", SEEDS)
def test_ch8_test4_brakes_in_a_walker_then_backs_up_and_follows(seed, tmp_path):
    m, traj = _run("thesis_ch8_sim_target_test4", seed, tmp_path)
    k0, k1, v = _entry_story(m, traj)
    window = slice(max(k0 - 10, 0), k1 + 20)
    assert v[window].max() > 0.3 and v[window].min() < -0.1, (v[window].max(), v[window].min())
    decel = -np.diff(v[window]) / 0.05
    assert decel.max() > 1.0, decel.max()  # a steep deceleration (limit 1.5 m/s²)
    assert v[k1 + 20:].max() > 0.3  # drives forwards again


@pytest.mark.parametrize("seed", SEEDS)
def test_ch8_test5_crosses_a_walker_border_and_is_pushed_out(seed, tmp_path):
    m, traj = _run("thesis_ch8_sim_target_test5", seed, tmp_path)
    k0, k1, v = _entry_story(m, traj)
    assert v[k0:k1 + 20].min() < 0.1, v[k0:k1 + 20].min()  # brakes to a stop or reverses (−0.22 to −0.35)
    assert traj["t"][k1] - traj["t"][k0] < 2.5  # pushed out within 2.5 s (measured 0.6-0.8 s)


def test_ch8_test1_shared_reference_points_keep_the_robot_off_the_walker(tmp_path):
    """Without update_reference_points the same crossing touches the walker."""
    touched = []
    for seed in (1, 2):
        m, _ = _run("thesis_ch8_sim_target_test1", seed, tmp_path, update_reference_points=False)
        touched.append(m["collisions"] > 0)
    assert any(touched), "update_reference_points = false no longer changes Test 1"
