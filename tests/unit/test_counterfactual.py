"""The robot's impact on the crowd: the same seed without the robot, compared with the episode."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.config import parse_scenario
from experiments.counterfactual import compare_crowds
from experiments.episode import Episode
from sim.crowd import build_crowd
from sim.crowd.spawn import CrowdSpec
from sim.pedestrians import CrowdContext
from sim.world import PedestrianGoals
from tests.unit.test_social_metrics import ConstantCommand


def _crowd_episode(robot_start, goal, crowd: dict, duration_s=12.0, v_mps=0.0) -> dict:
    sc = parse_scenario(
        {
            "name": "impact",
            "duration_s": duration_s,
            "robot": {"start": list(robot_start)},
            "goal": {"position": list(goal)},
            "crowd": crowd,
            "metrics": {"counterfactual": True},
        },
        "<test>",
    )
    ep = Episode(sc, 4, policy=ConstantCommand(v_mps))
    ep.reset()
    ep.run()
    return json.loads(json.dumps(ep.summary(), allow_nan=False))


CROSSING = {
    "model": "social_force",
    "layout": "circle_crossing",
    "count": 4,
    "circle_radius_m": 3.0,
    "preferred_speed_mps": 1.0,
}


def test_without_interaction_the_counterfactual_delay_and_share_are_zero():
    m = _crowd_episode((40.0, 40.0, 0.0), (45.0, 40.0), CROSSING, v_mps=0.5)
    cf = m["counterfactual"]
    assert cf["reactive"] is True and cf["pedestrians"] == 4
    assert cf["pedestrian_delay_s"] == 0.0
    assert cf["pedestrian_path_deviation_m"] == 0.0
    assert cf["path_changed_share"] == 0.0


def test_a_robot_standing_in_the_crossing_delays_the_pedestrian():
    crowd = dict(CROSSING, count=1, robot_start=[0.0, 0.0])
    m = _crowd_episode((0.0, 0.0, 0.0), (5.0, 0.0), crowd)
    cf = m["counterfactual"]
    assert cf["pedestrian_delay_s"] > 0.0
    assert cf["pedestrian_path_deviation_m"] > 0.0
    assert cf["path_changed_share"] > 0.0


def test_a_replayed_crowd_is_marked_as_not_reacting_to_the_robot():
    m = _crowd_episode(
        (40.0, 40.0, 0.0),
        (45.0, 40.0),
        {"model": "replay", "dataset": "zara1", "max_pedestrians": 5},
        duration_s=2.0,
    )
    cf = m["counterfactual"]
    assert cf["reactive"] is False
    assert cf["pedestrian_path_deviation_m"] == 0.0
    assert cf["pedestrian_delay_s"] is None  # replayed people have no goal


def test_the_delay_of_a_pedestrian_who_never_arrives_is_its_lag_at_the_preferred_speed():
    dt = 1.0
    goals = PedestrianGoals(np.array([[4.0, 0.0]]), np.array([0.3]), np.array([1.0]))
    # Without the robot: arrives at t = 2 and stays; with it: held at x = 1, then reaches x = 3
    # at the end (t = 3), 1 m short of the goal.
    without = np.array([[[0.0, 0.0]], [[2.0, 0.0]], [[4.0, 0.0]], [[4.0, 0.0]]])
    with_robot = np.array([[[0.0, 0.0]], [[1.0, 0.0]], [[1.0, 0.0]], [[3.0, 0.0]]])
    cf = compare_crowds(with_robot, without, goals, dt, target_index=-1, changed_m=0.1)
    assert cf["pedestrian_delay_s"] == pytest.approx((3.0 + 1.0) - 2.0)
    assert cf["pedestrian_path_deviation_m"] == pytest.approx((0 + 1 + 3 + 1) / 4)
    assert cf["path_changed_share"] == 1.0


def test_new_goals_do_not_depend_on_other_draws_from_the_world_generator():
    spec = CrowdSpec(
        model="social_force",
        layout="circle_crossing",
        count=6,
        circle_radius_m=2.0,
        on_goal="new_goal",
        preferred_speed_mps=1.2,
    )

    def run(extra_draws: int) -> np.ndarray:
        rng = np.random.default_rng(11)
        model, radii = build_crowd(spec, 0, rng)
        model.reset(rng)
        pos, vel = model.initial_positions(), np.zeros((6, 2))
        seg = np.array([[1e3, 1e3], [1e3 - 0.5, 1e3]])
        out = []
        for k in range(300):
            rng.normal(size=extra_draws)  # the robot's sensors draw from the same generator
            ctx = CrowdContext(
                k * 0.05,
                0.05,
                pos,
                vel,
                radii,
                np.array([1e3, 1e3, 0.0]),
                np.zeros(2),
                seg,
                0.4,
                False,
            )
            pos, vel = model.step(ctx)
            out.append(pos)
        assert model.goals_reached.sum() > 0  # new goals were drawn
        return np.array(out)

    assert np.array_equal(run(0), run(7))
