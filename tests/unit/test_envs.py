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

from experiments.envs import ENV_ID, EnvConfig, RewardConfig, make_config, register_envs
from experiments.envs.core import NO_FOLLOW_ERROR, QoloCore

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


def test_spec_max_episode_steps_is_the_episode_length(gymnasium):
    """0.5 s at the 20 Hz control rate: 10 steps, through make and direct construction, and the
    environment truncates on exactly that step."""
    made = gymnasium.make(ENV_ID, max_episode_s=0.5, observations=("twist",), **CHEAP)
    assert made.spec.max_episode_steps == 10
    assert made.unwrapped.spec.max_episode_steps == 10
    made.close()
    env = _gym(observations=("twist",))  # the scenario's own duration_s
    assert env.spec.max_episode_steps == round(env.core.scenario.duration_s / env.core.dt_s)
    env.close()
    env = _gym(max_episode_s=0.5, observations=("twist",))
    assert env.spec.max_episode_steps == 10 and env.spec.id == ENV_ID
    env.reset(seed=0)
    ends = [env.step(np.zeros(2, np.float32))[3] for _ in range(10)]
    assert ends == [False] * 9 + [True]
    env.close()


# One scenario of each shipped kind; the episodes are short (check_env steps a few times).
CHECK_SCENARIOS = {
    "goal": dict(scenario="thesis_ch6_static_ellipses"),
    "following": dict(scenario="thesis_ch6_moving_target"),
    "crowd": dict(scenario="crowd_corridor", crowd_count=3),
}


@pytest.mark.parametrize("kind", sorted(CHECK_SCENARIOS))
def test_gymnasium_check_env_passes_without_warnings(kind, gymnasium):
    """gymnasium's own checker, every warning an error: normalised action box, infos comparable
    across resets (no NaN), and (for one scenario) the rgb_array render of a re-made env."""
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(ENV_ID, max_episode_s=0.5, lidar_bins=32,
                         **CHECK_SCENARIOS[kind]).unwrapped
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env, skip_render_check=kind != "following")
    except Exception as exc:
        from sim.render import RenderUnavailable

        if isinstance(exc, RenderUnavailable):
            pytest.skip(str(exc))
        raise
    finally:
        env.close()


def test_gymnasium_check_env_residual_every_observation_no_warnings(gymnasium):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(
        ENV_ID, max_episode_s=1.0, action_mode="residual",
        observations=("lidar", "twist", "target", "obstacles", "ds_velocity", "pipeline_command",
                      "goal"),
        lidar_bins=32, target_source="ground_truth", obstacle_source="ground_truth", **CHEAP,
    ).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs["lidar"].shape == (64,)
    assert obs["target"][4] == 1.0  # ground-truth target is known
    assert obs["obstacles_mask"].sum() >= 1
    env.close()


def test_goal_scenario_info_has_no_nan():
    """No target, so no following error: the documented sentinel, the same keys every step."""
    env = _gym(scenario="thesis_ch6_static_ellipses", crowd_count=None, observations=("twist",),
               max_episode_s=0.3)
    _, info0 = env.reset(seed=0)
    infos = [info0] + [env.step(np.array([0.5, 0.0], np.float32))[4] for _ in range(6)]
    for info in infos:
        assert set(info) == set(info0)
        assert info["follow_error_m"] == NO_FOLLOW_ERROR
        numbers = {k: v for k, v in info.items() if not isinstance(v, str)}
        for key, v in numbers.items():
            assert not np.isnan(np.asarray(v, float)).any(), key
    env.close()


def test_following_error_is_reported_while_the_target_is_present():
    env = _gym(observations=("twist",), max_episode_s=0.3)
    _, info = env.reset(seed=0)
    assert info["follow_error_m"] == NO_FOLLOW_ERROR  # nothing measured before the first step
    _, _, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["follow_error_m"] >= 0.0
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


# ---------------------------------------------------------------------------- options
BAD_OPTIONS = [
    # (options, the option the message must name, what it must say was expected)
    (dict(action_mode="residual", residual_scale=(1e308, 1.0)), "residual_scale", "(0, 10]"),
    (dict(residual_scale=(0.5, float("nan"))), "residual_scale[1]", "finite"),
    (dict(residual_scale=(0.5,)), "residual_scale", "a list of 2 values"),
    (dict(rewards={"w_band": float("inf")}), "rewards.w_band", "finite"),
    (dict(rewards={"w_goal": 1e6}), "rewards.w_goal", "[0, 1000]"),
    (dict(rewards={"w_smooth": -0.1}), "rewards.w_smooth", "[0, 1000]"),
    (dict(rewards={"lost_patience_s": True}), "rewards.lost_patience_s", "a number"),
    (dict(rewards={"w_nope": 1.0}), "rewards.w_nope", "unknown key"),
    (dict(crowd_count=True), "crowd_count", "an integer"),
    (dict(crowd_count=2.7), "crowd_count", "an integer"),
    (dict(crowd_count=-1), "crowd_count", "[0, 1000]"),
    (dict(max_obstacles=2.5), "max_obstacles", "an integer"),
    (dict(max_obstacles=0), "max_obstacles", "[1, 256]"),
    (dict(lidar_bins=True), "lidar_bins", "an integer"),
    (dict(max_episode_s=float("nan")), "max_episode_s", "finite"),
    (dict(max_episode_s=0.0), "max_episode_s", "(0, 86400]"),
    (dict(pipeline_seed=-1), "pipeline_seed", ">= 0"),
    (dict(position_bound_m=float("inf")), "position_bound_m", "finite"),
    (dict(velocity_bound_mps=0.0), "velocity_bound_mps", "(0, 100]"),
    (dict(run_pipeline=1), "run_pipeline", "true or false"),
    (dict(action_mode="torque"), "action_mode", "direct, residual"),
    (dict(action_space="unit"), "action_space", "normalized, raw"),
    (dict(observations="lidar"), "observations", "a list of"),
    (dict(observations=("lidar", "sonar")), "observations", "distinct keys from"),
    (dict(observations=("twist", "twist")), "observations", "distinct keys from"),
    (dict(render_width=8), "render_width", "[16, 4096]"),
    (dict(render_height=360.0), "render_height", "an integer"),
    (dict(render_camera="bird"), "render_camera", "high_chase"),
]


@pytest.mark.parametrize("options,key,expected", BAD_OPTIONS,
                         ids=[f"{k}-{i}" for i, (_, k, _) in enumerate(BAD_OPTIONS)])
def test_bad_option_is_one_line_naming_the_option(options, key, expected):
    with pytest.raises(ValueError) as err:
        make_config(**options)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"environment options: {key}: "), msg
    assert expected in msg, msg


@pytest.mark.parametrize("options,key", [
    (dict(lidar_beams=3), "unknown environment option"),
    (dict(scenario=3), "scenario: expected"),
    (dict(rewards=3), "rewards: expected"),
])
def test_wrong_kind_of_option_is_a_type_error(options, key):
    with pytest.raises(TypeError, match=key):
        make_config(**options)


def test_every_environment_validates_its_options(dm_env):
    """The adapters and the core validate, however the config was built (a directly built
    ``EnvConfig`` is not checked until an environment is made from it)."""
    from experiments.envs.dm import QoloEnv

    with pytest.raises(ValueError, match="crowd_count: expected an integer, got True"):
        _gym(crowd_count=True)
    with pytest.raises(ValueError, match="rewards.w_band: expected a finite number"):
        QoloEnv(rewards={"w_band": float("inf")}, **CHEAP)
    with pytest.raises(ValueError, match="max_obstacles: expected an integer, got 2.5"):
        QoloCore(EnvConfig(max_obstacles=2.5))
    with pytest.raises(ValueError, match="rewards.w_lost"):
        _gym(rewards=RewardConfig(w_lost=float("nan")))
    with pytest.raises(ValueError, match="rewards.w_band: expected a finite number"):
        QoloCore(EnvConfig(rewards={"w_band": float("inf")}))
    with pytest.raises(TypeError, match="observations: expected a list"):
        EnvConfig(observations=None)
    with pytest.raises(ValueError, match="^environment options: render_mode: expected None or "):
        _gym(render_mode="human")
    with pytest.raises(ValueError, match="^environment options: crowd_count: scenario "):
        _gym(scenario="thesis_ch6_static_ellipses", crowd_count=3)
    with pytest.raises(TypeError, match="config: expected an EnvConfig"):
        make_config({"crowd_count": 3})


def test_options_accept_numpy_scalars_and_merge_rewards():
    cfg = make_config(crowd_count=np.int64(3), residual_scale=np.array([0.2, 0.4]),
                      max_episode_s=np.float32(0.5), rewards={"w_band": 2})
    assert cfg.crowd_count == 3 and type(cfg.crowd_count) is int
    assert cfg.residual_scale == (0.2, 0.4) and cfg.max_episode_s == 0.5
    assert cfg.rewards.w_band == 2.0 and cfg.rewards.w_goal == RewardConfig().w_goal
    again = make_config(cfg, rewards={"w_goal": 1.0})
    assert again.rewards.w_band == 2.0 and again.rewards.w_goal == 1.0 and again.crowd_count == 3


def test_normalized_actions_map_onto_the_robot_limits():
    core = QoloCore(EnvConfig(observations=("twist",), **CHEAP))
    spec = core.action_spec()
    np.testing.assert_array_equal(spec.low, [-1.0, -1.0])
    np.testing.assert_array_equal(spec.high, [1.0, 1.0])
    (v0, v1), w = core.v_limits, core.omega_max
    np.testing.assert_allclose(core.command_from_action([-1.0, -1.0]), [v0, -w])
    np.testing.assert_allclose(core.command_from_action([1.0, 1.0]), [v1, w])
    np.testing.assert_allclose(core.command_from_action([0.0, 0.5]), [(v0 + v1) / 2, w / 2])
    np.testing.assert_allclose(core.command_from_action([7.0, np.nan]), [v1, 0.0])
    core.close()


def test_raw_action_space_is_the_physical_box():
    core = QoloCore(EnvConfig(observations=("twist",), action_space="raw", **CHEAP))
    spec = core.action_spec()
    np.testing.assert_array_equal(spec.low, [core.v_limits[0], -core.omega_max])
    np.testing.assert_array_equal(spec.high, [core.v_limits[1], core.omega_max])
    np.testing.assert_allclose(core.command_from_action([0.3, -0.2]), [0.3, -0.2])
    core.close()
    res = QoloCore(EnvConfig(observations=("twist",), action_space="raw", action_mode="residual",
                             residual_scale=(0.2, 0.4), **CHEAP))
    np.testing.assert_array_equal(res.action_spec().high, np.float32([0.2, 0.4]))
    res.close()


def test_largest_residual_scale_gives_a_finite_command_and_reward():
    env = _gym(action_mode="residual", residual_scale=(10.0, 10.0), observations=("twist",),
               max_episode_s=0.2)
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.ones(2, np.float32))
    np.testing.assert_allclose(info["command"], [env.core.v_limits[1], env.core.omega_max])
    assert np.isfinite(r)
    env.close()


# ---------------------------------------------------------------------------- rollouts
def _rollout(env, n_steps, agent, seed):
    obs, info = env.reset(seed=seed)
    rewards, errors, episodes = [], [], 0
    for _ in range(n_steps):
        obs, r, term, trunc, info = env.step(agent(obs, info))
        rewards.append(r)
        e = info["follow_error_m"]
        errors.append(e if e != NO_FOLLOW_ERROR else np.nan)
        if term or trunc:
            episodes += 1
            obs, info = env.reset()
    return np.asarray(rewards), np.asarray(errors), episodes


@pytest.mark.slow
def test_random_vs_pipeline_1000_steps():
    """Random policy and the full stack as the agent, 1000 steps each, on the same reward."""
    env_r = _gym(observations=("lidar", "twist", "target"), target_source="ground_truth",
                 lidar_bins=60)
    env_r.action_space.seed(0)
    r_rand, e_rand, ep_rand = _rollout(env_r, 1000, lambda o, i: env_r.action_space.sample(), 0)
    env_r.close()
    # the full stack as the agent: the action is the pipeline's command for this observation
    env_p = _gym(observations=("lidar", "twist", "target"), lidar_bins=60, run_pipeline=True,
                 action_space="raw")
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
def test_render_rgb_array_size_is_an_option():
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


def test_render_default_size_is_640_by_360():
    """The default frame is 640 × 360 whatever the scenario's video size."""
    from sim.render import RenderUnavailable

    env = _gym(render_mode="rgb_array", max_episode_s=0.2, observations=("twist",))
    assert (env.core.scenario.render.width, env.core.scenario.render.height) == (640, 360)
    env.reset(seed=0)
    try:
        frame = env.render()
    except RenderUnavailable as exc:
        pytest.skip(str(exc))
    assert frame.shape == (360, 640, 3)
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
