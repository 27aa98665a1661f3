"""Learning-environment interfaces: gymnasium + dm_env over the same scenarios.

Kept cheap (few pedestrians, short episodes, no video): the whole file runs in well under 90 s
on 2 shared cores.  Skips when the optional ``envs`` extra (gymnasium, dm-env) is missing.
"""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

from experiments.envs import ENV_ID, EnvConfig, RewardConfig, register_envs
from experiments.envs.core import QoloCore

try:  # dm_env's contract tests are a unittest mixin: the class exists only with dm-env installed
    from absl.testing import absltest
    from dm_env import test_utils
except ImportError:  # pragma: no cover - optional extra missing
    absltest = test_utils = None

SCENARIO = "demo_crowd_follow"
CHEAP = dict(scenario=SCENARIO, crowd_count=3)


@pytest.fixture()
def gymnasium():
    return pytest.importorskip("gymnasium")


@pytest.fixture()
def dm_env():
    return pytest.importorskip("dm_env")


def _gym(**kw):
    pytest.importorskip("gymnasium")
    from experiments.envs.gym import QoloGymEnv

    return QoloGymEnv(**{**CHEAP, **kw})


# ---------------------------------------------------------------------------- gymnasium
def test_registered_and_made_by_id(gymnasium):
    assert register_envs()
    assert register_envs()  # idempotent
    env = gymnasium.make(ENV_ID, max_episode_s=0.5, **CHEAP)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert set(obs) == {"lidar", "twist", "target", "obstacles", "obstacles_mask", "ds_velocity"}
    assert obs["lidar"].shape == (720,) and obs["lidar"].max() <= 6.0
    assert info["episode_seed"] == 3
    env.close()


def test_gymnasium_check_env_direct(gymnasium):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(ENV_ID, max_episode_s=1.0, **CHEAP)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # the only advice gymnasium gives is to normalise the physical (v, ω) action box
    others = [w for w in caught if "symmetric and normalized" not in str(w.message)]
    assert not others, [str(w.message) for w in others]
    env.close()


def test_gymnasium_check_env_residual_normalized_no_warnings(gymnasium):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(
        ENV_ID, max_episode_s=1.0, action_mode="residual", normalize_actions=True,
        observations=("lidar", "twist", "target", "obstacles", "ds_velocity", "pipeline_command",
                      "goal"),
        lidar_bins=32, target_source="ground_truth", obstacle_source="ground_truth", **CHEAP,
    ).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert not caught, [str(w.message) for w in caught]
    obs, _ = env.reset(seed=0)
    assert obs["lidar"].shape == (64,)
    assert obs["target"][4] == 1.0  # ground-truth target is known
    assert obs["obstacles_mask"].sum() >= 1
    env.close()


def test_residual_zero_action_is_the_pipeline_command():
    env = _gym(max_episode_s=1.0, action_mode="residual", observations=("twist",))
    env.reset(seed=1)
    _, _, _, _, info = env.step(np.zeros(2, np.float32))
    for _ in range(5):
        expected = info["pipeline_command"].copy()
        _, _, _, _, info = env.step(np.zeros(2, np.float32))
        np.testing.assert_allclose(info["command"], expected)
    env.close()


def test_reset_seed_determinism_and_runner_equivalence():
    env = _gym(max_episode_s=1.0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(env.action_space.low, env.action_space.high, (8, 2)).astype(np.float32)

    def roll(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions:
            out.append(env.step(a))
        return out

    a, b, c = roll(7), roll(7), roll(8)
    np.testing.assert_array_equal(a[-1][0]["lidar"], b[-1][0]["lidar"])
    assert [s[1] for s in a[1:]] == [s[1] for s in b[1:]]
    assert not np.array_equal(a[0]["lidar"], c[0]["lidar"])
    # the world of episode seed s is the runner's world of seed s (same crowd)
    from sim.world import World

    w = World(env.core.scenario.world_spec(), np.random.default_rng(7))
    env.reset(seed=7)
    np.testing.assert_array_equal(w.pedestrians().positions, env.core.world.pedestrians().positions)
    env.close()


def test_scenario_by_path_goal_scenario():
    from experiments.config import resolve_scenario

    path = resolve_scenario("thesis_ch6_static_ellipses")
    env = _gym(scenario=str(path), crowd_count=None, observations=("twist", "goal", "obstacles"),
               obstacle_source="ground_truth", max_episode_s=0.5)
    obs, _ = env.reset(seed=0)
    assert obs["goal"][2] == 1.0 and obs["goal"][0] > 5.0  # goal ahead of the robot
    assert obs["obstacles_mask"].sum() == 3  # three static ellipses
    _, r, *_ = env.step(np.array([1.0, 0.0], np.float32))
    assert np.isfinite(r)
    env.close()


def test_config_validation():
    with pytest.raises(ValueError):
        EnvConfig(action_mode="torque")
    with pytest.raises(ValueError):
        EnvConfig(observations=("lidar", "sonar"))
    with pytest.raises(TypeError, match="unknown environment option"):
        _gym(lidar_beams=3)
    with pytest.raises(ValueError):
        RewardConfig(w_band=-1.0)
    env = _gym(rewards={"w_band": 2.0}, observations=("twist",))
    assert env.config.rewards.w_band == 2.0
    env.close()


# ---------------------------------------------------------------------------- rollouts
def _rollout(env, n_steps, agent, seed):
    obs, info = env.reset(seed=seed)
    rewards, errors, episodes = [], [], 0
    for _ in range(n_steps):
        obs, r, term, trunc, info = env.step(agent(obs, info))
        rewards.append(r)
        errors.append(info["follow_error_m"])
        if term or trunc:
            episodes += 1
            obs, info = env.reset()
    return np.asarray(rewards), np.asarray(errors), episodes


def test_random_vs_pipeline_1000_steps():
    """Random policy and the full stack as the agent, 1000 steps each, on the same reward."""
    env_r = _gym(observations=("lidar", "twist", "target"), target_source="ground_truth",
                 lidar_bins=60)
    env_r.action_space.seed(0)
    r_rand, e_rand, ep_rand = _rollout(env_r, 1000, lambda o, i: env_r.action_space.sample(), 0)
    env_r.close()
    # the full stack as the agent: the action is the pipeline's command for this observation
    env_p = _gym(observations=("lidar", "twist", "target"), lidar_bins=60, run_pipeline=True)
    r_pipe, e_pipe, _ = _rollout(env_p, 1000, lambda o, i: i["pipeline_command"], 0)
    env_p.close()
    assert len(r_rand) == len(r_pipe) == 1000
    assert np.all(np.isfinite(r_rand)) and np.all(np.isfinite(r_pipe))
    # measured: pipeline ≈ +0.27 / step (mean error ≈ 0.9 m), random ≈ −0.38 (≈ 3.5 m)
    assert r_pipe.mean() > r_rand.mean() + 0.3, (r_pipe.mean(), r_rand.mean())
    assert np.nanmean(e_pipe) < np.nanmean(e_rand)
    assert ep_rand >= 1  # the random agent loses the target (or times out) at least once


# ---------------------------------------------------------------------------- vector envs
@pytest.mark.parametrize("kind", ["sync", "async"])
def test_vector_env(kind, gymnasium):
    from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv

    register_envs()
    fns = [lambda: gymnasium.make(ENV_ID, max_episode_s=0.3, lidar_bins=30, **CHEAP)] * 2
    venv = (SyncVectorEnv if kind == "sync" else AsyncVectorEnv)(fns)
    try:
        obs, _ = venv.reset(seed=[11, 12])
        assert obs["lidar"].shape == (2, 60)
        assert not np.array_equal(obs["lidar"][0], obs["lidar"][1])
        venv.action_space.seed(0)
        dones = 0
        for _ in range(8):  # 6 steps per episode: autoreset happens inside
            obs, rew, term, trunc, info = venv.step(venv.action_space.sample())
            assert rew.shape == (2,) and np.all(np.isfinite(rew))
            assert venv.observation_space.contains(obs)
            dones += int(np.sum(term | trunc))
        assert dones >= 2
    finally:
        venv.close()


# ---------------------------------------------------------------------------- dm_env
if test_utils is not None:

    class TestQoloDmEnv(test_utils.EnvironmentTestMixin, absltest.TestCase):
        """dm_env's own contract tests; the action sequence reaches the end of an episode."""

        def make_object_under_test(self):
            from experiments.envs.dm import QoloEnv

            return QoloEnv(seed=0, max_episode_s=0.5, lidar_bins=30, **CHEAP)

        def make_action_sequence(self):
            spec = self.environment.action_spec()
            rng = np.random.default_rng(0)
            for _ in range(25):  # 10 steps per episode: two episode ends
                yield rng.uniform(spec.minimum, spec.maximum).astype(np.float32)


def test_dm_env_mixin_available(dm_env):
    assert test_utils is not None, "dm_env.test_utils needs absl-py"


def test_dm_env_seed_and_discount(dm_env):
    from experiments.envs.dm import QoloEnv

    env = QoloEnv(seed=0, max_episode_s=0.2, observations=("twist", "target"),
                  target_source="ground_truth", **CHEAP)
    ts = env.reset(seed=4)
    assert ts.first() and env.core.episode_seed == 4
    steps = [env.step(np.array([0.5, 0.0], np.float32)) for _ in range(4)]
    assert steps[-1].last() and steps[-1].discount == 1.0  # truncation keeps the discount
    assert env.step(np.zeros(2, np.float32)).first()  # next episode starts, action ignored
    env.close()


def test_lost_target_terminates_with_discount_zero(dm_env):
    from experiments.envs.dm import QoloEnv

    env = QoloEnv(seed=0, observations=("twist",), rewards={"lost_error_m": 0.5,
                  "lost_patience_s": 0.1}, **CHEAP)
    env.reset(seed=0)
    for _ in range(200):
        ts = env.step(np.array([-1.5, 3.0], np.float32))  # drive away, spinning
        if ts.last():
            break
    assert ts.last() and ts.discount == 0.0
    assert env.last_info["termination"] == "target_lost"
    env.close()


# ---------------------------------------------------------------------------- rendering
def test_render_rgb_array():
    from sim.render import RenderUnavailable

    env = _gym(render_mode="rgb_array", render_width=64, render_height=48, max_episode_s=0.2,
               observations=("twist",))
    env.reset(seed=0)
    try:
        frame = env.render()
    except RenderUnavailable as exc:
        pytest.skip(str(exc))
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 0
    env.step(np.zeros(2, np.float32))
    assert env.render().shape == (48, 64, 3)
    env.close()


def test_package_imports_without_the_optional_dependencies():
    code = (
        "import sys; sys.modules['gymnasium'] = None; sys.modules['dm_env'] = None\n"
        "import experiments.envs as E\n"
        "assert E.register_envs() is False\n"
        "from experiments.envs.core import QoloCore\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr


def test_core_without_adapters():
    core = QoloCore(EnvConfig(observations=("twist", "target"), target_source="ground_truth",
                              **CHEAP))
    assert not core.needs_stack
    obs = core.reset(0)
    assert obs["target"][4] == 1.0
    obs, r, term, trunc, info = core.step([0.2, 0.0])
    assert np.isfinite(r) and set(info) >= {"follow_error_m", "collisions", "command"}
    core.close()
