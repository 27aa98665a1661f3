"""Compiled crowd kernels (numba) give the numpy reference path's results: social force and ORCA
on seeded random scenes with every kind of neighbour (own people, other models' people, the robot,
walls, static circles); the QOLO_KERNELS switch; the compile cache's writable location."""

from __future__ import annotations

import numpy as np
import pytest

from sim.crowd.goal_seeking import use_compiled_kernels
from sim.crowd.orca import OrcaConfig, OrcaMotion
from sim.crowd.social_force import SocialForceConfig, SocialForceMotion
from sim.pedestrians import CrowdContext

DT = 0.05


def _scene(seed, n):
    rng = np.random.default_rng(seed)
    # Dense enough for contacts and overlaps in the first steps (people spawned overlapping).
    half = 0.5 * np.sqrt(n) + 0.5
    starts = rng.uniform(-half, half, (n, 2))
    goals = rng.uniform(-half - 2.0, half + 2.0, (n, 2))
    others = rng.uniform(-half, half, (int(rng.integers(0, 4)), 2))
    robot = rng.uniform(-half, half, 2)
    heading = rng.uniform(-np.pi, np.pi)
    seg = np.array([robot + 0.05 * np.r_[np.cos(heading), np.sin(heading)],
                    robot - 0.5 * np.r_[np.cos(heading), np.sin(heading)]])
    walls = np.array([[[-half - 1.0, half + 0.6], [half + 1.0, half + 0.6]],
                      [[half + 0.6, -half], [half + 0.6, half]]])
    circles = np.array([[rng.uniform(-half, half), rng.uniform(-half, half), 0.4]])
    return starts, goals, others, seg, walls, circles


def _rollout(cls, cfg, seed, n, steps, monkeypatch, kernels):
    monkeypatch.setenv("QOLO_KERNELS", kernels)
    starts, goals, others, seg, walls, circles = _scene(seed, n)
    model = cls(np.arange(n), starts, goals, cfg, np.full(n, 0.3), rng=np.random.default_rng(seed))
    assert model.compiled == (kernels == "numba")
    k = others.shape[0]
    o_vel = np.tile([0.2, -0.1], (k, 1))
    radii = np.full(n + k, 0.3)
    pos = np.vstack([model.initial_positions(), others])
    vel = np.zeros_like(pos)
    traj = []
    for step in range(steps):
        ctx = CrowdContext(
            t_s=step * DT, dt_s=DT, positions=pos, velocities=vel, radii=radii,
            robot_pose=np.r_[seg.mean(axis=0), 0.0], robot_velocity=np.array([0.3, 0.1, 0.2]),
            robot_segment=seg, robot_radius_m=0.4, robot_visible=True, walls=walls, circles=circles,
        )
        p, v = model.step(ctx)
        others = others + o_vel * DT
        pos = np.vstack([p, others])
        vel = np.vstack([v, o_vel])
        traj.append(np.hstack([p, v]))
    return np.array(traj), model


@pytest.mark.parametrize("on_goal", ["stop", "swap", "new_goal"])
@pytest.mark.parametrize("seed", range(4))
def test_social_force_kernel_equals_numpy_path_on_random_scenes(seed, on_goal, monkeypatch):
    n = 3 + 5 * seed
    cfg = SocialForceConfig(on_goal=on_goal, preferred_speed_mps=1.0)
    ref, m_ref = _rollout(SocialForceMotion, cfg, seed, n, 60, monkeypatch, "numpy")
    got, m_got = _rollout(SocialForceMotion, cfg, seed, n, 60, monkeypatch, "numba")
    # Round-off only: numpy's vectorised exp and libm's differ in the last bit.
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(m_got.goals_reached, m_ref.goals_reached)


@pytest.mark.parametrize("seed", range(3))
def test_social_force_kernel_is_bit_identical_without_the_exponential_terms(seed, monkeypatch):
    # Social strengths 0: only relaxation, body force, friction, projection (no exp): same bits.
    cfg = SocialForceConfig(ped_strength_mps2=0.0, robot_strength_mps2=0.0, wall_strength_mps2=0.0)
    ref, _ = _rollout(SocialForceMotion, cfg, seed, 12, 40, monkeypatch, "numpy")
    got, _ = _rollout(SocialForceMotion, cfg, seed, 12, 40, monkeypatch, "numba")
    np.testing.assert_array_equal(got, ref)


def test_social_force_kernel_without_overlap_resolution_or_evasion(monkeypatch):
    cfg = SocialForceConfig(resolve_overlaps=False, evasion_gain=0.0, max_substep_s=0.01)
    ref, _ = _rollout(SocialForceMotion, cfg, 7, 10, 40, monkeypatch, "numpy")
    got, _ = _rollout(SocialForceMotion, cfg, 7, 10, 40, monkeypatch, "numba")
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_orca_kernel_equals_numpy_path_on_random_scenes(seed, monkeypatch):
    n = 4 + 5 * seed
    cfg = OrcaConfig(on_goal="swap", max_neighbors=3 + 2 * seed)
    ref, m_ref = _rollout(OrcaMotion, cfg, seed, n, 80, monkeypatch, "numpy")
    got, m_got = _rollout(OrcaMotion, cfg, seed, n, 80, monkeypatch, "numba")
    # Round-off only (math.hypot in the linear programs); bit-identical in most steps.
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(m_got.goals_reached, m_ref.goals_reached)


def test_orca_kernel_first_update_is_bit_identical(monkeypatch):
    for seed in range(5):
        cfg = OrcaConfig(pref_velocity_perturbation_mps=0.0)
        ref, _ = _rollout(OrcaMotion, cfg, seed, 15, 1, monkeypatch, "numpy")
        got, _ = _rollout(OrcaMotion, cfg, seed, 15, 1, monkeypatch, "numba")
        np.testing.assert_array_equal(got, ref)


def test_orca_kernel_handles_no_neighbours_and_no_statics(monkeypatch):
    for kernels in ("numpy", "numba"):
        monkeypatch.setenv("QOLO_KERNELS", kernels)
        m = OrcaMotion([0], np.zeros((1, 2)), np.array([[3.0, 4.0]]),
                       OrcaConfig(pref_velocity_perturbation_mps=0.0), np.full(1, 0.3))
        ctx = CrowdContext(
            t_s=0.0, dt_s=0.1, positions=np.zeros((1, 2)), velocities=np.zeros((1, 2)),
            radii=np.full(1, 0.3), robot_pose=np.zeros(3), robot_velocity=np.zeros(2),
            robot_segment=np.full((2, 2), np.nan), robot_radius_m=0.4, robot_visible=True,
            walls=np.zeros((0, 2, 2)), circles=np.zeros((0, 3)),
        )
        _, v = m.step(ctx)
        np.testing.assert_allclose(v, [[0.6, 0.8]])  # straight to the goal at 1 m/s


def test_switch_reads_the_environment_when_a_model_is_built(monkeypatch):
    monkeypatch.setenv("QOLO_KERNELS", "numpy")
    assert use_compiled_kernels() is False
    monkeypatch.setenv("QOLO_KERNELS", "NUMBA")
    assert use_compiled_kernels() is True
    monkeypatch.delenv("QOLO_KERNELS")
    assert use_compiled_kernels() is True  # numba is installed: the default
    monkeypatch.setenv("QOLO_KERNELS", "fortran")
    with pytest.raises(ValueError, match="QOLO_KERNELS: 'fortran'"):
        SocialForceMotion([0], np.zeros((1, 2)), np.ones((1, 2)), SocialForceConfig())


def test_compile_cache_falls_back_to_a_temporary_folder_when_home_is_not_writable(
    monkeypatch, tmp_path
):
    from sim.crowd import kernels

    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker / "cache"))  # mkdir fails under a file
    monkeypatch.setattr(kernels.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    got = kernels._writable_cache_dir()
    assert got.startswith(str(tmp_path / "tmp"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert kernels._writable_cache_dir() == str(tmp_path / "xdg" / "qolo" / "numba")


def test_warm_up_compiles_the_signatures_the_models_use(monkeypatch):
    from sim.crowd import kernels

    kernels.warm_up()
    before = [len(f.signatures) for f in (kernels.social_force_substeps, kernels.orca_step_velocities)]
    _rollout(SocialForceMotion, SocialForceConfig(), 0, 5, 2, monkeypatch, "numba")
    _rollout(OrcaMotion, OrcaConfig(), 0, 5, 2, monkeypatch, "numba")
    after = [len(f.signatures) for f in (kernels.social_force_substeps, kernels.orca_step_velocities)]
    assert after == before  # nothing compiled after the warm-up: the bench's first-call figure is all


@pytest.mark.slow  # two fresh interpreters; a compile too when the disk cache is stale
def test_bench_reports_the_kernels_first_call_cost():
    from experiments.bench_loop import bench_kernels_first_call
    from experiments.bench_timing import BenchConfig

    rates = {}
    bench_kernels_first_call(BenchConfig.quick_config(), rates)
    for key in ("crowd.kernels.import_s", "crowd.kernels.first_call_s"):
        assert np.isfinite(rates[key]) and rates[key] > 0.0
    assert set(rates) <= {"crowd.kernels.import_s", "crowd.kernels.first_call_s",
                          "crowd.kernels.compile_s"}


def test_a_bad_kernel_choice_is_refused_as_bad_input(monkeypatch, capsys, tmp_path):
    from experiments.cli import main

    monkeypatch.setenv("QOLO_KERNELS", "fortran")
    out = tmp_path / "run"
    rc = main(["run", "crowd_density_0.65", "--set", "duration_s=1", "--no-video", "--no-rerun",
               "--quiet", "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["qolo: error: QOLO_KERNELS: 'fortran'; expected one of ('numba', 'numpy')"]
    assert not out.exists()
