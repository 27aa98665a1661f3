"""Deterministic benchmark inputs and callables for the DS planner (``qolo bench``).

:func:`modulation_cases` and :func:`reference_point_cases` return ``{name: callable}`` (no
arguments); ``name`` is ``"<what>/<impl>/n=<N>"`` with ``impl`` ``"ours"`` or ``"baseline"``
(:mod:`pipeline.planning.baseline`, the thesis-equivalent loop / library-style search), so the
bench can report ratios.  :func:`measure` times a callable (median / p99 in ms) with BLAS pinned
to one thread when ``threadpoolctl`` (a scikit-learn dependency) is importable.
"""

from __future__ import annotations

import contextlib
import time
from typing import Callable, Dict, Tuple

import numpy as np

from pipeline.planning.baseline import loop_modulated_velocity, sampling_reference_points
from pipeline.planning.config import ModulationConfig, PlannerConfig
from pipeline.planning.modulation import ellipse_gamma, linear_ds, modulated_velocity
from pipeline.planning.planner import DSPlanner
from pipeline.planning.reference_points import cluster_reference_points
from pipeline.types import Obstacles, RobotState, Target

__all__ = [
    "crowd_scene",
    "overlapping_scene",
    "modulation_cases",
    "reference_point_cases",
    "planner_cases",
    "measure",
    "all_cases",
]

OBSTACLE_COUNTS = (1, 10, 20, 50)
OVERLAP_COUNTS = (10, 20)


def crowd_scene(n: int, seed: int = 0):
    """n moving people-sized ellipses around a robot at the origin, robot outside all of them."""
    rng = np.random.default_rng(seed + 1000 * n)
    centers = rng.uniform(-6.0, 6.0, (n, 2))
    axes = rng.uniform(0.5, 0.9, (n, 2))
    angles = rng.uniform(-np.pi, np.pi, n)
    vel = rng.normal(0.0, 0.5, (n, 2))
    om = rng.normal(0.0, 0.2, n)
    x = np.zeros(2)
    g, _, _ = ellipse_gamma(x, centers, axes, angles)
    far = g[0] < 1.3  # keep the robot outside: push offending obstacles away
    centers[far] += 3.0 * (centers[far] / np.maximum(np.linalg.norm(centers[far], axis=1, keepdims=True), 1e-9))
    centers[far & (np.linalg.norm(centers, axis=1) < 1.5)] += 3.0
    return x, centers, axes, angles, vel, om


def overlapping_scene(n: int, seed: int = 0):
    """n ellipses packed so that most overlap (clusters), for the reference-point update."""
    rng = np.random.default_rng(seed + 7 * n)
    side = 0.5 * np.sqrt(n)
    centers = rng.uniform(-side, side, (n, 2))
    axes = rng.uniform(0.3, 0.6, (n, 2))
    angles = rng.uniform(-np.pi, np.pi, n)
    return centers, axes, angles


def modulation_cases(counts=OBSTACLE_COUNTS) -> Dict[str, Callable[[], object]]:
    cfg = ModulationConfig()
    cases: Dict[str, Callable[[], object]] = {}
    for n in counts:
        x, c, a, th, vel, om = crowd_scene(n)
        f = linear_ds(x, [8.0, 1.0], [0.3, 0.0])

        def ours(x=x, f=f, c=c, a=a, th=th, vel=vel, om=om):
            return modulated_velocity(x, f, c, a, th, c, vel, om, cfg)

        obs = [dict(center=c[k], axes=a[k], angle=th[k], lin_vel=vel[k], ang_vel=om[k]) for k in range(n)]

        def base(x=x, f=f, obs=obs):
            return loop_modulated_velocity(x, f, obs)

        cases[f"modulation/ours/n={n}"] = ours
        cases[f"modulation/baseline/n={n}"] = base
    return cases


def reference_point_cases(counts=OVERLAP_COUNTS, baseline: bool = True) -> Dict[str, Callable[[], object]]:
    cases: Dict[str, Callable[[], object]] = {}
    for n in counts:
        c, a, th = overlapping_scene(n)
        cases[f"reference_points/ours/n={n}"] = lambda c=c, a=a, th=th: cluster_reference_points(c, a, th)
        if baseline:
            cases[f"reference_points/baseline/n={n}"] = (
                lambda c=c, a=a, th=th: sampling_reference_points(c, a, th, exact=False)
            )
            cases[f"reference_points/baseline_exact/n={n}"] = (
                lambda c=c, a=a, th=th: sampling_reference_points(c, a, th, exact=True)
            )
    return cases


def planner_cases(counts=(10, 20)) -> Dict[str, Callable[[], object]]:
    """Whole DSPlanner.step (reference points, attractor, modulation) on a crowd scene."""
    cases: Dict[str, Callable[[], object]] = {}
    for n in counts:
        x, c, a, th, vel, om = crowd_scene(n)
        obs = Obstacles(center=c, axes_m=a, angle_rad=th, velocity=vel, angular_velocity_radps=om)
        target = Target(position=[3.0, 0.5], velocity=[0.3, 0.0], track_id=99, visible=True)
        robot = RobotState(t_s=0.0, pose=[x[0], x[1], 0.0])
        planner = DSPlanner(PlannerConfig(attractor="local"))
        cases[f"planner_step/ours/n={n}"] = (
            lambda planner=planner, robot=robot, obs=obs, target=target: planner.step(robot, obs, target, None, 0.0)
        )
    return cases


def all_cases(include_slow_baselines: bool = True) -> Dict[str, Callable[[], object]]:
    cases = modulation_cases()
    cases.update(reference_point_cases(baseline=include_slow_baselines))
    cases.update(planner_cases())
    return cases


def _pin_blas():
    try:
        from threadpoolctl import threadpool_limits  # transitive dependency of scikit-learn
    except ImportError:  # pragma: no cover
        return contextlib.nullcontext()
    return threadpool_limits(limits=1)


def measure(fn: Callable[[], object], repeats: int = 300, warmup: int = 20, budget_s: float = 2.0) -> Tuple[float, float, int]:
    """(median ms, p99 ms, n) of ``fn()`` with BLAS pinned to one thread; stops at ``budget_s``."""
    with _pin_blas():
        for _ in range(warmup):
            fn()
        times = []
        t_end = time.perf_counter() + budget_s
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
            if t0 > t_end and len(times) >= 5:
                break
    arr = np.array(times) * 1e3
    return float(np.median(arr)), float(np.percentile(arr, 99)), int(arr.size)
