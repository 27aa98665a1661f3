"""The MuJoCo robot reproduces the ideal unicycle (Eq. 3.2) and respects Table 6.1 limits."""

import numpy as np
import pytest

from sim.config import WorldSpec
from sim.world import World


def _drive(v, w, duration_s=10.0):
    world = World(WorldSpec(), np.random.default_rng(0))
    world.set_command(v, w)
    dt = world.spec.physics.control_dt_s
    poses, applied, twists = [world.robot_truth().pose], [], []
    for _ in range(int(round(duration_s / dt))):
        applied.append(world.drive.applied)
        world.advance()
        st = world.robot_truth()
        poses.append(st.pose)
        twists.append(st.twist)
    return world, np.array(poses), np.array(twists)


def _ideal(v, w, duration_s, spec):
    """The ideal unicycle driven by the same rate-limited command profile (fine Euler)."""
    dt = 1e-4
    x = y = th = 0.0
    va = wa = 0.0
    for _ in range(int(round(duration_s / dt))):
        va += np.clip(v - va, -spec.accel_max_mps2 * dt, spec.accel_max_mps2 * dt)
        wa += np.clip(w - wa, -spec.ang_accel_max_radps2 * dt, spec.ang_accel_max_radps2 * dt)
        x += va * np.cos(th) * dt
        y += va * np.sin(th) * dt
        th += wa * dt
    return np.array([x, y, th])


@pytest.mark.parametrize("v,w", [(0.5, 0.0), (0.5, 0.5)])
def test_physics_matches_ideal_unicycle_within_two_percent(v, w):
    world, poses, _ = _drive(v, w)
    ideal = _ideal(v, w, 10.0, world.spec.robot)
    path = float(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1).sum())
    err = float(np.linalg.norm(poses[-1, :2] - ideal[:2]))
    heading = abs((poses[-1, 2] - ideal[2] + np.pi) % (2 * np.pi) - np.pi)
    assert err <= 0.02 * path, (err, path)
    assert heading <= 0.05


@pytest.mark.parametrize("v,w", [(1.5, 0.0), (0.0, 3.0), (1.0, 1.0)])
def test_acceleration_limits_hold_on_a_step_command(v, w):
    world, poses, twists = _drive(v, w, duration_s=2.0)
    dt = world.spec.physics.control_dt_s
    acc = np.diff(twists, axis=0) / dt
    spec = world.spec.robot
    assert np.abs(acc[:, 0]).max() <= spec.accel_max_mps2 * 1.1
    assert np.abs(acc[:, 1]).max() <= spec.ang_accel_max_radps2 * 1.1


def test_speed_limits_clip_commands():
    world, _, twists = _drive(5.0, 0.0, duration_s=3.0)
    assert twists[:, 0].max() <= world.spec.robot.v_max_mps * 1.02


def test_nan_command_stops_the_robot():
    world = World(WorldSpec(), np.random.default_rng(0))
    world.set_command(float("nan"), float("inf"))
    world.advance(1.0)
    st = world.robot_truth()
    assert np.all(np.isfinite(st.pose)) and abs(st.twist[0]) < 1e-3
