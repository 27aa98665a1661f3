"""Who is at fault in a contact, proxemic zones and path irregularity, on constructed cases."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.config import parse_scenario
from experiments.episode import Episode
from experiments.social_metrics import approach_speed, path_irregularity, zone_summary
from pipeline.types import Command


class ConstantCommand:
    """A policy that always commands the same (v, ω)."""

    stack = None

    def __init__(self, v_mps: float, omega_radps: float = 0.0) -> None:
        self.command = Command(v_mps, omega_radps)

    def reset(self) -> None:
        pass

    def step(self, obs, with_field=False):
        return self.command, {}

    def describe(self):
        return {"policy": "constant"}

    def make_evaluator(self):
        return None


def _episode_summary(pedestrian: dict, v_mps: float, duration_s: float = 4.0) -> dict:
    sc = parse_scenario(
        {
            "name": "contact",
            "duration_s": duration_s,
            "robot": {"start": [0.0, 0.0, 0.0]},
            "goal": {"position": [8.0, 0.0]},
            "pedestrians": [pedestrian],
        },
        "<test>",
    )
    ep = Episode(sc, 0, policy=ConstantCommand(v_mps))
    ep.reset()
    ep.run()
    return ep.summary()


def test_a_robot_driving_into_a_standing_person_is_at_fault():
    m = _episode_summary({"start": [1.5, 0.0], "radius_m": 0.25}, v_mps=0.5)
    assert m["collisions_pedestrians"] >= 1
    assert m["collisions_at_fault"] == m["collisions"]
    assert m["collisions_not_at_fault"] == 0


def test_a_person_walking_into_a_stopped_robot_is_not_at_fault():
    ped = {
        "start": [2.0, 0.0],
        "radius_m": 0.25,
        "motion": "constant_velocity",
        "velocity": [-0.5, 0.0],
    }
    m = _episode_summary(ped, v_mps=0.0)
    assert m["collisions_pedestrians"] >= 1
    assert m["collisions_not_at_fault"] == m["collisions"]
    assert m["collisions_at_fault"] == 0


def test_a_turning_robot_sweeping_its_rear_into_a_person_approaches_it():
    # Rear disc at x = -0.5; turning left (ω > 0) the rear swings to -y.
    pose, twist = np.zeros(3), np.array([0.0, 1.0])
    speeds = approach_speed(pose, twist, np.array([[-0.5, -0.8], [-0.5, 0.8], [2.0, 0.0]]))
    assert speeds == pytest.approx([0.5, -0.5, 0.0], abs=1e-9)
    # Driving forward approaches what is ahead at v, what is behind at -v.
    ahead_behind = approach_speed(pose, np.array([0.4, 0.0]), np.array([[2.0, 0.0], [-2.0, 0.0]]))
    assert ahead_behind == pytest.approx([0.4, -0.4])


def test_zone_time_counts_steps_with_anyone_inside_and_intrusions_count_entries():
    inf = np.inf
    # Two people and the target (column 2, left out); dt = 0.5 s.
    surface = np.array(
        [
            [2.0, 0.3, 0.1],  # person 1 inside the intimate zone from the first step: one entry
            [1.0, 0.3, 0.1],  # person 0 enters the personal zone
            [0.4, 0.3, 0.1],  # person 0 enters the intimate zone
            [2.0, 1.0, 0.1],  # both leave the intimate zone, person 0 the personal one
            [1.0, inf, 0.1],  # person 0 re-enters the personal zone; person 1 absent
        ]
    )
    z = zone_summary(surface, 0.5, target_index=2, intimate_m=0.45, personal_m=1.2)
    assert z["time_intimate_s"] == pytest.approx(1.5)
    assert z["time_personal_s"] == pytest.approx(2.5)
    assert z["intrusions_intimate"] == 2
    assert z["intrusions_personal"] == 3


def test_path_irregularity_is_the_mean_angle_between_heading_and_the_line_to_the_goal():
    goal = np.array([10.0, 0.0])
    xs = np.linspace(0.0, 5.0, 11)
    straight = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    assert path_irregularity(straight, goal, 0.3) == pytest.approx(0.0)
    sideways = straight.copy()
    sideways[:, 2] = np.pi / 2
    assert path_irregularity(sideways, goal, 0.3) == pytest.approx(np.pi / 2)
    reversing = straight.copy()
    reversing[:, 2] = -np.pi
    assert path_irregularity(reversing, goal, 0.3) == pytest.approx(np.pi)
    assert path_irregularity(straight, None, 0.3) is None


def test_the_social_metrics_are_strict_json():
    m = _episode_summary({"start": [3.0, 3.0]}, v_mps=0.3, duration_s=1.0)
    text = json.dumps(m, allow_nan=False)
    social = json.loads(text)["social"]
    assert set(social) == {
        "time_intimate_s",
        "time_personal_s",
        "intrusions_intimate",
        "intrusions_personal",
        "path_irregularity_rad",
        "group_intrusion_s",
        "group_intrusions",
    }
    assert social["path_irregularity_rad"] == pytest.approx(0.0, abs=1e-9)
