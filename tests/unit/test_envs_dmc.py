"""Qolo as a dm_control domain: one model, named physics, one episode loop, dm_env's contract."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from absl.testing import absltest
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_env import test_utils

from experiments.config import MetricsConfig
from experiments.envs import dmc
from experiments.envs.options import make_config
from experiments.envs.rewards import RewardConfig, RewardTracker
from experiments.metrics import StepMeter
from sim import constants as C
from sim.robot import yaw_from_quat

CHEAP = dict(scenario="demo_crowd_follow", crowd_count=3)

_OBJECTS = (
    (mujoco.mjtObj.mjOBJ_BODY, "nbody", "xpos"),
    (mujoco.mjtObj.mjOBJ_JOINT, "njnt", None),
    (mujoco.mjtObj.mjOBJ_GEOM, "ngeom", "geom_xpos"),
    (mujoco.mjtObj.mjOBJ_SITE, "nsite", "site_xpos"),
    (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu", "ctrl"),
    (mujoco.mjtObj.mjOBJ_SENSOR, "nsensor", None),
    (mujoco.mjtObj.mjOBJ_CAMERA, "ncam", "cam_xpos"),
)


@pytest.fixture(scope="module")
def env():
    e = dmc.load(seed=0, max_episode_s=1.0, lidar_bins=30, **CHEAP)
    yield e
    e.close()


def test_load_returns_a_control_environment_over_the_simulators_own_model(env):
    assert isinstance(env, control.Environment)
    assert isinstance(env.physics, dm_mujoco.Physics) and isinstance(env.physics, dmc.QoloPhysics)
    for seed in (3, 4):  # every episode compiles its world; the physics wraps that one, no copy
        env.reset(seed=seed)
        world = env.core.world
        assert env.physics.model.ptr is world.model
        assert env.physics.data.ptr is world.data
    assert env.control_timestep() == pytest.approx(env.core.dt_s)


def test_named_access_with_the_element_names_of_qolo_xml(env):
    """Every named element of assets/qolo.xml survives the MjSpec world build, by its name."""
    env.reset(seed=1)
    robot = mujoco.MjModel.from_xml_path(str(C.ROBOT_XML))
    named = env.physics.named
    model = env.physics.model.ptr
    for obj, count, field in _OBJECTS:
        names = [mujoco.mj_id2name(robot, obj, i) for i in range(getattr(robot, count))]
        names = [n for n in names if n and n != "world"]
        assert names, obj
        for name in names:
            assert mujoco.mj_name2id(model, obj, name) >= 0, (obj, name)
            if field is not None:
                assert np.all(np.isfinite(getattr(named.data, field)[name])), (field, name)
    qpos = named.data.qpos[C.ROOT_JOINT]
    np.testing.assert_allclose(named.data.xpos[C.BASE_BODY], qpos[:3])
    np.testing.assert_allclose(named.data.sensordata["base_pos"], qpos[:3], atol=1e-9)
    # the world's pedestrian bodies are named too: pedestrian_000 is the target
    np.testing.assert_allclose(named.data.xpos["pedestrian_000"][:2], env.physics.target_position())


def test_named_accessors_agree_with_the_raw_mujoco_state(env):
    env.reset(seed=2)
    for _ in range(6):
        env.step(np.array([0.8, 0.5], np.float32))
    p = env.physics
    q = p.named.data.qpos[C.ROOT_JOINT]
    pose = p.robot_pose()
    np.testing.assert_allclose(pose, [q[0], q[1], yaw_from_quat(q[3:7])])
    v, w = p.robot_twist()
    assert v > 0.05 and w > 0.05  # driving forward and turning left under (0.8, 0.5)
    np.testing.assert_array_equal(p.wheel_speeds(), p.data.qvel[[
        p.model.jnt_dofadr[p.model.name2id(C.LEFT_WHEEL_JOINT, "joint")],
        p.model.jnt_dofadr[p.model.name2id(C.RIGHT_WHEEL_JOINT, "joint")]]])
    wl, wr = p.wheel_speeds()
    assert wr > wl  # turning left: the right wheel runs faster
    lidar = p.lidar_ranges()
    beams = env.core.scenario.sim.lidar.beams
    assert set(lidar) == {"front", "rear"} and all(r.shape == (beams,) for r in lidar.values())
    peds = p.pedestrian_positions()
    active = np.all(np.isfinite(peds), axis=1)
    assert peds.shape == (env.core.world.n_peds, 2) and active.any()
    for i in np.nonzero(active)[0]:  # the mocap bodies are drawn where the ground truth is
        np.testing.assert_allclose(p.named.data.xpos[f"pedestrian_{i:03d}"][:2], peds[i])
    assert np.all(np.isnan(p.goal_position()))  # a following scenario has no goal


def test_one_environment_step_is_one_control_period_simulated_once(env):
    env.reset(seed=5)
    p = env.physics
    t0 = p.time()
    env.step(np.zeros(2, np.float32))
    assert p.time() == pytest.approx(t0 + env.control_timestep(), abs=1e-9)
    assert p.time() == env.core.world.time_s == env.last_info["sim_time_s"]
    # stepping the physics directly advances the world by whole crowd periods, never mj_step alone
    t1 = p.time()
    p.step(p.steps_per_control)
    assert p.time() == pytest.approx(t1 + env.control_timestep(), abs=1e-9)
    with pytest.raises(ValueError, match="multiple"):
        p.step(1)


def test_physics_reset_resets_the_world_consistently(env):
    env.reset(seed=6)
    start = env.physics.robot_pose()
    for _ in range(5):
        env.step(np.array([1.0, 1.0], np.float32))
    assert not np.allclose(env.physics.robot_pose(), start)
    env.physics.reset()
    assert env.physics.time() == 0.0 == env.core.world.time_s
    np.testing.assert_allclose(env.physics.robot_pose(), start, atol=1e-9)
    np.testing.assert_allclose(env.physics.robot_twist(), 0.0, atol=1e-9)
    with pytest.raises(ValueError, match="keyframes"):
        env.physics.reset(keyframe_id=0)


def test_dm_control_and_gymnasium_run_the_same_episode():
    """Same seed, same actions: identical observations and rewards through both APIs."""
    from experiments.envs.gym import QoloGymEnv

    kw = dict(max_episode_s=0.6, action_mode="residual", lidar_bins=40,
              observations=("lidar", "twist", "target", "obstacles", "ds_velocity"), **CHEAP)
    d, g = dmc.load(seed=0, **kw), QoloGymEnv(**kw)
    ts, (obs, _) = d.reset(seed=9), g.reset(seed=9)
    rng = np.random.default_rng(2)
    n = 0
    while True:
        a = rng.uniform(-0.5, 0.5, 2).astype(np.float32)
        ts = d.step(a)
        obs, r, term, trunc, _ = g.step(a)
        n += 1
        assert set(ts.observation) == set(obs)
        for key in obs:
            np.testing.assert_array_equal(ts.observation[key], obs[key], err_msg=f"{key} step {n}")
        assert ts.reward == r
        assert ts.last() == (term or trunc)
        if ts.last():
            break
    assert n == 12 and ts.discount == 1.0  # 0.6 s at 20 Hz, a truncation
    d.close()
    g.close()


def test_dm_control_renders_the_world_by_camera_name():
    """dm_control's own renderer draws the wrapped model (cameras of qolo.xml by name); close()
    frees its context before sim.render's, so both renderers coexist in one process."""
    env = dmc.load(seed=0, observations=("twist",), max_episode_s=0.2, render_width=64,
                   render_height=48, **CHEAP)
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    frame = env.physics.render(height=48, width=64, camera_id=C.FOLLOW_CAMERA)
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0
    assert env.render().shape == (48, 64, 3)
    env.close()
    assert not env.physics.contexts_in_use()


def test_dm_control_suite_wrappers_take_it():
    """The suite's pixel and action-scale wrappers work on the environment unchanged."""
    from dm_control.suite.wrappers import action_scale, pixels

    env = dmc.load(seed=0, observations=("twist",), max_episode_s=0.2, **CHEAP)
    wrapped = pixels.Wrapper(
        action_scale.Wrapper(env, minimum=-np.ones(2), maximum=np.ones(2)), pixels_only=False,
        render_kwargs=dict(height=32, width=48, camera_id=C.FOLLOW_CAMERA))
    assert wrapped.observation_spec()["pixels"].shape == (32, 48, 3)
    ts = wrapped.reset()
    for _ in range(3):
        ts = wrapped.step(np.array([1.0, 0.0]))  # scaled onto v_max, ω = 0
    assert ts.observation["pixels"].shape == (32, 48, 3) and ts.observation["pixels"].std() > 0
    np.testing.assert_allclose(env.last_info["command"], [env.core.v_limits[1], 0.0])
    env.close()


def test_termination_discount_zero_and_next_step_restarts():
    env = dmc.load(seed=0, observations=("twist",),
                   rewards={"lost_error_m": 0.5, "lost_patience_s": 0.1}, **CHEAP)
    env.reset(seed=0)
    for _ in range(200):
        ts = env.step(np.array([-1.5, 3.0], np.float32))  # drive away, spinning
        if ts.last():
            break
    assert ts.last() and ts.discount == 0.0 and env.last_info["termination"] == "target_lost"
    assert env.step(np.zeros(2, np.float32)).first()
    env.close()


def test_episode_seeds_drawn_from_the_task_random_state():
    a = dmc.load(seed=7, observations=("twist",), **CHEAP)
    b = dmc.load(seed=7, observations=("twist",), **CHEAP)
    seeds_a, seeds_b = [], []
    for env, out in ((a, seeds_a), (b, seeds_b)):
        for _ in range(2):
            env.reset()
            out.append(env.core.episode_seed)
        env.close()
    assert seeds_a == seeds_b and seeds_a[0] != seeds_a[1]


def test_unknown_option_is_rejected():
    with pytest.raises(TypeError, match="unknown environment option"):
        dmc.load(lidar_beams=3, **CHEAP)


@pytest.mark.parametrize("options,message", [
    (dict(crowd_count=2.7), "environment options: crowd_count: expected an integer, got 2.7"),
    (dict(lidar_bins=True), "environment options: lidar_bins: expected an integer, got True"),
    (dict(action_mode="residual", residual_scale=(1e308, 1.0)),
     "environment options: residual_scale: expected a value in (0, 10]"),
    (dict(rewards={"w_collision": float("inf")}),
     "environment options: rewards.w_collision: expected a finite number, got inf"),
])
def test_bad_option_is_rejected_before_anything_is_built(options, message):
    with pytest.raises(ValueError) as err:
        dmc.load(seed=0, **{**CHEAP, **options})
    assert str(err.value).startswith(message), str(err.value)


def test_action_spec_is_normalized_unless_raw():
    """[-1, 1]² by default (mapped onto the robot's limits); the physical box with ``raw``."""
    env = dmc.load(seed=0, observations=("twist",), max_episode_s=0.2, **CHEAP)
    spec = env.action_spec()
    np.testing.assert_array_equal(spec.minimum, [-1.0, -1.0])
    np.testing.assert_array_equal(spec.maximum, [1.0, 1.0])
    env.reset(seed=0)
    env.step(np.array([1.0, -1.0], np.float32))
    np.testing.assert_allclose(env.last_info["command"], [env.core.v_limits[1], -env.core.omega_max])
    env.close()
    raw = dmc.load(seed=0, observations=("twist",), max_episode_s=0.2, action_space="raw", **CHEAP)
    np.testing.assert_array_equal(raw.action_spec().maximum,
                                  np.float32([raw.core.v_limits[1], raw.core.omega_max]))
    raw.close()


def test_band_reward_is_dm_control_tolerance():
    """margin 0: exactly the band indicator 1[e <= band]; margin > 0: dm_control's Gaussian
    falloff, 0.1 at ``band_margin_m`` beyond the band."""
    metrics = MetricsConfig()
    band = metrics.band_m

    def band_term(margin, error):
        tracker = RewardTracker(RewardConfig(band_margin_m=margin), 0.05, 0.3, (3.0, 6.0), band)
        tracker.reset(None)
        # a static target at the origin: its following point is (0, follow_offset_m) (left side)
        pose = np.array([0.0, metrics.follow_offset_m + error, 0.0])
        m = StepMeter(metrics).measure(pose, np.zeros((1, 2)), np.array([0.3]), np.array([True]),
                                       0, np.zeros(2), np.zeros(0, int), np.zeros(0, int))
        out = tracker.step(m, (0.0, 0.0))
        assert out.follow_error_m == pytest.approx(error)
        return out.terms["band"]

    assert band_term(0.0, band - 0.01) == 1.0
    assert band_term(0.0, band + 0.01) == 0.0
    assert band_term(0.5, band - 0.01) == 1.0
    assert band_term(0.5, band + 0.5) == pytest.approx(0.1)
    assert 0.1 < band_term(0.5, band + 0.25) < 1.0
    with pytest.raises(ValueError, match="rewards.band_margin_m"):
        make_config(rewards={"band_margin_m": -1.0})


class TestQoloDmControlEnv(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's contract tests on ``dmc.load`` (residual, normalised actions, every observation)."""

    def make_object_under_test(self):
        return dmc.load(seed=1, max_episode_s=0.4, lidar_bins=16, action_mode="residual",
                        observations=("lidar", "twist", "target", "obstacles", "ds_velocity",
                                      "pipeline_command", "goal"), **CHEAP)

    def make_action_sequence(self):
        spec = self.environment.action_spec()
        rng = np.random.default_rng(1)
        for _ in range(20):  # 8 steps per episode: two episode ends
            yield rng.uniform(spec.minimum, spec.maximum).astype(np.float32)
