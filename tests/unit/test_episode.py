"""The one episode loop: hooks at defined points, edits of the observation reach the policy, the
runner and a bare Episode measure the same episode, the environment shares its world and measures."""

import dataclasses
import json

import numpy as np

from experiments.config import parse_scenario
from experiments.episode import Episode, Hook
from experiments.runner import run_episode

SCENARIO = {
    "name": "episode",
    "duration_s": 1.0,
    "robot": {"start": [0.0, 0.0, 0.0]},
    "goal": {"position": [4.0, 0.5]},
    "pedestrians": [{"start": [2.0, 1.5], "motion": "constant_velocity", "velocity": [0.0, -0.3]}],
    "pipeline": {"control": {"controller": "go_to_goal"}, "planning": {"attractor": "goal"}},
}
WALL_CLOCK = {"compute", "realtime_factor", "wall_time_s"}


class _Calls(Hook):
    def __init__(self):
        self.calls = []

    def on_observation(self, obs):
        self.calls.append(("observation", obs.k))
        return obs

    def on_decision(self, obs, decision):
        self.calls.append(("decision", obs.k))

    def on_step(self, record):
        self.calls.append(("step", record.obs.k))


class _Blind(Hook):
    """Removes every scan: the policy must see the edited observation."""

    def on_observation(self, obs):
        return dataclasses.replace(obs, scans=())

    def on_decision(self, obs, decision):
        assert decision.info["perception_status"] == "empty_scan"


def test_hooks_are_called_at_each_point_of_every_step_in_order():
    sc = parse_scenario(SCENARIO, "<test>")
    calls = _Calls()
    ep = Episode(sc, 0, hooks=[calls])
    ep.reset()
    ep.run()
    n = ep.n_steps
    assert ep.k == n and len(ep.metrics.t) == n
    assert calls.calls == [(p, k) for k in range(n) for p in ("observation", "decision", "step")]


def test_an_observation_edited_by_a_hook_is_what_the_policy_sees():
    sc = parse_scenario(SCENARIO, "<test>")
    ep = Episode(sc, 0, hooks=[_Blind()])
    ep.reset()
    for _ in range(3):
        rec = ep.step()
        assert rec.obs.scans == ()


def test_the_runner_writes_the_metrics_of_its_episode(tmp_path):
    sc = parse_scenario(SCENARIO, "<test>")
    res = run_episode(sc, seed=3, out_dir=tmp_path / "run", rerun=False)
    ep = Episode(sc, 3)
    ep.reset()
    ep.run()
    on_disk = json.loads((res.out_dir / "metrics.json").read_text())
    mine = json.loads(json.dumps(ep.summary(), sort_keys=True))
    assert {k: v for k, v in on_disk.items() if k not in WALL_CLOCK} == \
        {k: v for k, v in mine.items() if k not in WALL_CLOCK}


def test_the_environment_rewards_read_the_episode_measures():
    from experiments.envs.core import EnvConfig, QoloCore

    sc = parse_scenario(SCENARIO, "<test>")
    core = QoloCore(EnvConfig(scenario=sc, observations=("twist",)))
    core.reset(0)
    for _ in range(5):
        _, _, _, _, info = core.step(np.array([0.5, 0.0]))
    ep = core.episode
    assert core.world is ep.world and ep.k == 5
    # the clearance reported by the environment is the episode meter's (target excluded)
    truth, peds = ep.world.robot_truth(), ep.world.pedestrians()
    m = ep.meter.measure(truth.pose, peds.positions, peds.radii, peds.active,
                         peds.target_index, None, np.zeros(0), np.zeros(0))
    assert info["min_clearance_m"] == m.clearance_pedestrians_m
    core.close()
