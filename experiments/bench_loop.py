"""Bench figures of the closed loop against the simulator's own floor, measured side by side.

Per control period of a 20-person world (``BenchConfig.crowd_people``):

* ``closed_loop.period.20peds``: one ``Episode.step`` (observe: pose estimate, 2 scans, people
  detector; the stack; record: contacts, measures, metrics, perception scorer; advance: crowd
  and physics) with the scenario's full stack; ``.simple`` the same with the ``go_to_goal``
  controller;
* ``sim.floor.20peds``: the bare simulator floor of the same period: the 25 physics sub-steps
  (``mj_step``) and one 2-LIDAR scan, timed in the same loop on a scratch copy of the episode's
  ``MjData`` (same state, so the same contacts and the same ray hits), right after each step;
* ``closed_loop.floor_ratio.20peds`` (and ``.simple``; ``.rti``: the full stack with the nMPC's
  real-time iteration instead of the converged solve): median period ÷ median floor, both from
  that loop (the ``.cpu`` variants on thread-CPU time, which other processes do not inflate);
* the parts that must cost no more than the physics sub-steps: each crowd model's steps per
  period (``crowd.social_force`` / ``crowd.orca``), the people detector (``sim.people_detector``:
  its 10 Hz cycle averaged per 20 Hz period) and the in-loop perception scorer
  (``evaluation.perception_scorer``), each with ``physics_median_ms`` (the 25 sub-steps in the
  same loop) and ``vs_physics`` = its median ÷ that.  A part with a slower cycle of its own (the
  detector's 10 Hz, ORCA's velocity update every ``update_period_s``) is averaged over that
  cycle first: its median would otherwise be the cheap in-between period's.

``crowd.kernels.first_call_s`` (rates): what a fresh process pays before the first compiled crowd
step (:mod:`sim.crowd.kernels`' ``warm_up``: loading the kernels from numba's disk cache), with
``crowd.kernels.import_s`` (importing the kernels, numba included) beside it; ``.compile_s``
(full bench only, or when the cache was empty): the same into an empty cache, i.e. compiling.

``env.steps_per_s.ground_truth`` / ``.full``: the gymnasium environment's throughput, steps per
wall second with a constant action, without the pipeline (ground-truth target and obstacles) and
with it (perception + DS + nMPC every step).
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from experiments.bench_baseline import make_stack
from experiments.bench_timing import BenchConfig, result_row, timing_stats

__all__ = ["bench_closed_loop_floor", "bench_env_throughput", "bench_kernels_first_call"]

log = logging.getLogger(__name__)


class _Clock:
    """Wall and thread-CPU seconds of the calls made through it (one list per name)."""

    def __init__(self) -> None:
        self.wall: Dict[str, List[float]] = {}
        self.cpu: Dict[str, List[float]] = {}

    def call(self, name: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        c0 = time.thread_time()
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        self.wall.setdefault(name, []).append(time.perf_counter() - t0)
        self.cpu.setdefault(name, []).append(time.thread_time() - c0)
        return out

    def clear(self) -> None:
        self.wall.clear()
        self.cpu.clear()

    def per_period(self, name: str, periods: int, group: int = 1) -> Tuple[List[float], List[float]]:
        """Calls of ``name`` summed per control period (``periods`` equal slices of the calls),
        averaged over windows of ``group`` periods (a 10 Hz part over 2 periods of 20 Hz)."""
        w, c = self.wall.get(name, []), self.cpu.get(name, [])
        if not w:
            return [], []
        k = max(1, len(w) // max(1, periods)) * max(1, group)
        n = (len(w) // k) * k
        if n == 0:
            return [sum(w) / group], [sum(c) / group]
        return (list(np.asarray(w[:n]).reshape(-1, k).sum(axis=1) / group),
                list(np.asarray(c[:n]).reshape(-1, k).sum(axis=1) / group))


class _Timed:
    """Delegates to ``inner``; ``method`` calls go through ``clock`` under ``name``."""

    def __init__(self, inner: Any, method: str, clock: _Clock, name: str) -> None:
        self._inner, self._method, self._clock, self._name = inner, method, clock, name

    def __getattr__(self, attr: str) -> Any:
        val = getattr(self._inner, attr)
        if attr == self._method:
            return lambda *a, **k: self._clock.call(self._name, val, *a, **k)
        return val

    def __call__(self, *a: Any, **k: Any) -> Any:
        return self._clock.call(self._name, self._inner, *a, **k)


def _loop_scenario(cfg: BenchConfig, overrides: Sequence[Tuple[str, Any]]):
    from experiments.bench_inputs import bench_scenario

    return bench_scenario(360, cfg.crowd_people, cfg.scenario, duration_s=cfg.closed_loop_s,
                          overrides=overrides)


def _run_loop(cfg: BenchConfig, overrides: Sequence[Tuple[str, Any]] = ()
              ) -> Tuple[_Clock, int, Dict[str, int]]:
    """``closed_loop_s`` of the bench scenario with ``overrides``: every step timed, followed by
    the floor on a scratch copy of the same state; the detector, the scorer and the crowd
    models timed through proxies.  Returns the clock, the number of timed periods and, per
    part, the periods of its own cycle (the 10 Hz detector: 2; ORCA's velocity update every
    ``update_period_s``), over which its cost per period is averaged."""
    import mujoco

    from experiments.episode import Episode
    from experiments.wiring import StackPolicy

    sc = _loop_scenario(cfg, overrides)
    ep = Episode(sc, cfg.seed, StackPolicy(make_stack(sc, cfg.seed)))
    ep.reset()
    clock = _Clock()
    world = ep.world
    ep.detector = _Timed(ep.detector, "step", clock, "detector")
    if ep.evaluator is not None:
        ep.evaluator = _Timed(ep.evaluator, "__call__", clock, "scorer")
    dt_s = sc.sim.physics.control_dt_s
    groups = {"detector": max(1, int(round(1.0 / (dt_s * sc.sim.people_detector.rate_hz)))),
              "scorer": 1}
    for m in world.models:
        update_s = getattr(getattr(m, "config", None), "update_period_s", None)
        groups[f"crowd.{type(m).__name__}"] = max(1, int(round((update_s or 0.0) / dt_s)))
    world.models = [_Timed(m, "step", clock, f"crowd.{type(m).__name__}") for m in world.models]
    model, scratch = world.model, mujoco.MjData(world.model)
    ph = sc.sim.physics
    n_sub = ph.crowd_steps_per_control_step * ph.physics_steps_per_crowd_step
    rng = np.random.default_rng([cfg.seed, 7])  # the floor's scan noise: not the world's stream
    est = world.robot_truth()
    warm = min(cfg.warmup, max(0, ep.n_steps - 1))
    k = 0
    while not ep.done:
        if k == warm:  # the first steps (solver cold start, caches) are not timed
            clock.clear()
        mujoco.mj_copyData(scratch, model, world.data)
        clock.call("period", ep.step)
        clock.call("physics", mujoco.mj_step, model, scratch, nstep=n_sub)
        clock.call("scan", world.lidar.scans, scratch, rng, est)
        k += 1
    return clock, k - warm, groups


def _stats(clock: _Clock, name: str, periods: int, group: int = 1) -> Dict[str, Any]:
    if name in ("period", "physics", "scan"):  # once per period by construction
        return timing_stats(clock.wall[name], clock.cpu[name])
    return timing_stats(*clock.per_period(name, periods, group))


def bench_closed_loop_floor(cfg: BenchConfig, res: Dict[str, Any], rates: Dict[str, Any]) -> None:
    """The closed loop's cost per period ÷ the simulator floor, and the parts ÷ the physics."""
    n = cfg.crowd_people
    variants = (("", ()), (".simple", (("pipeline.control.controller", "go_to_goal"),)),
                (".rti", (("pipeline.control.solver", "rti"),)))
    for tag, over in variants:
        clock, periods, groups = _run_loop(cfg, over)
        period, phys = _stats(clock, "period", periods), _stats(clock, "physics", periods)
        floor_w = np.add(clock.wall["physics"], clock.wall["scan"])
        floor_c = np.add(clock.cpu["physics"], clock.cpu["scan"])
        floor = timing_stats(floor_w, floor_c)
        res[f"closed_loop.period.{n}peds{tag}"] = result_row(period, floor_median_ms=floor["median_ms"])
        if not tag:
            res[f"sim.floor.{n}peds"] = result_row(floor, physics_median_ms=phys["median_ms"],
                                                   scan_median_ms=_stats(clock, "scan", periods)["median_ms"])
        key = f"closed_loop.floor_ratio.{n}peds{tag}"
        rates[key] = float(period["median_ms"] / max(floor["median_ms"], 1e-12))
        rates[key + ".cpu"] = float(period["cpu_median_ms"] / max(floor["cpu_median_ms"], 1e-12))
        if tag:
            continue
        for part, name in (("detector", "sim.people_detector"), ("scorer", "evaluation.perception_scorer"),
                           ("crowd.SocialForceMotion", "crowd.social_force")):
            _part_row(res, clock, part, f"{name}.{n}peds", periods, phys, groups.get(part, 1))
    # ORCA: the same loop with the simple controller (the crowd's cost does not depend on it)
    clock, periods, groups = _run_loop(cfg, (("pipeline.control.controller", "go_to_goal"),
                                             ("crowd.model", "orca")))
    _part_row(res, clock, "crowd.OrcaMotion", f"crowd.orca.{n}peds", periods,
              _stats(clock, "physics", periods), groups.get("crowd.OrcaMotion", 1))
    bench_kernels_first_call(cfg, rates)


#: Run in a fresh interpreter: seconds to import the kernels and to warm them up, cache misses.
_FIRST_CALL = textwrap.dedent(
    """
    import json, time
    t0 = time.perf_counter()
    import sim.crowd.kernels as k
    t1 = time.perf_counter()
    k.warm_up()
    t2 = time.perf_counter()
    fns = (k.social_force_substeps, k.orca_step_velocities)
    misses = sum(sum(f.stats.cache_misses.values()) for f in fns)
    print(json.dumps([t1 - t0, t2 - t1, misses]))
    """
)


def _kernels_first_call(cache_dir: Optional[str] = None) -> Tuple[float, float, int]:
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    r = subprocess.run([sys.executable, "-c", _FIRST_CALL], cwd=Path(__file__).resolve().parents[1],
                       env=env, capture_output=True, text=True, check=False, timeout=900)
    if r.returncode != 0:
        tail = (r.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"bench: crowd kernels warm-up exited {r.returncode}: {tail}")
    imp, warm, misses = json.loads(r.stdout.strip().splitlines()[-1])
    return float(imp), float(warm), int(misses)


def bench_kernels_first_call(cfg: BenchConfig, rates: Dict[str, Any]) -> None:
    """``crowd.kernels.first_call_s`` / ``.import_s`` / ``.compile_s`` into ``rates`` (seconds)."""
    imp, warm, misses = _kernels_first_call()
    if misses:  # the default cache was empty: that was a compile; measure the cached load now
        rates["crowd.kernels.compile_s"] = warm
        imp, warm, misses = _kernels_first_call()
    rates["crowd.kernels.import_s"] = imp
    rates["crowd.kernels.first_call_s"] = warm
    if not cfg.quick and "crowd.kernels.compile_s" not in rates:
        with tempfile.TemporaryDirectory() as empty:
            rates["crowd.kernels.compile_s"] = _kernels_first_call(empty)[1]


def _part_row(res: Dict[str, Any], clock: _Clock, part: str, name: str, periods: int,
              phys: Dict[str, Any], group: int = 1) -> None:
    if part not in clock.wall:
        log.warning("bench: %s was not called in the loop", part)
        return
    fig = _stats(clock, part, periods, group)
    res[name] = result_row(fig, physics_median_ms=phys["median_ms"],
                           vs_physics=float(fig["median_ms"] / max(phys["median_ms"], 1e-12)),
                           vs_physics_cpu=float(fig["cpu_median_ms"] / max(phys["cpu_median_ms"], 1e-12)))


def bench_env_throughput(cfg: BenchConfig, rates: Dict[str, Any], skipped: Dict[str, str]) -> None:
    """``crowd.kernels.first_call_s`` (rates): what a fresh process pays before the first compiled crowd
step (:mod:`sim.crowd.kernels`' ``warm_up``: loading the kernels from numba's disk cache), with
``crowd.kernels.import_s`` (importing the kernels, numba included) beside it; ``.compile_s``
(full bench only, or when the cache was empty): the same into an empty cache, i.e. compiling.

``env.steps_per_s.ground_truth`` / ``.full``: gymnasium steps per wall second (and CPU)."""
    try:
        from experiments.envs.core import EnvConfig
        from experiments.envs.gym import QoloGymEnv
    except ImportError as exc:  # gymnasium is an optional extra
        for k in ("env.steps_per_s.ground_truth", "env.steps_per_s.full"):
            rates[k] = None
            skipped[k] = f"ImportError: {exc}"
        return
    variants = {
        "ground_truth": EnvConfig(scenario=cfg.scenario, crowd_count=cfg.crowd_people - 1,
                                  observations=("lidar", "twist", "target", "obstacles"),
                                  target_source="ground_truth", obstacle_source="ground_truth",
                                  action_space="raw"),
        "full": EnvConfig(scenario=cfg.scenario, crowd_count=cfg.crowd_people - 1, run_pipeline=True,
                          observations=("lidar", "twist", "target", "obstacles", "ds_velocity",
                                        "pipeline_command"), action_space="raw"),
    }
    steps = max(20, int(round(cfg.closed_loop_s * 20)))
    for tag, ec in variants.items():
        env = QoloGymEnv(ec)
        try:
            env.reset(seed=cfg.seed)
            action = np.array([0.3, 0.0])  # raw: 0.3 m/s forward, as in earlier bench runs
            for _ in range(cfg.warmup):
                env.step(action)
            n = 0
            c0 = time.thread_time()
            t0 = time.perf_counter()
            while n < steps:
                _, _, term, trunc, _ = env.step(action)
                n += 1
                if term or trunc:
                    env.reset(seed=cfg.seed + n)
            wall = time.perf_counter() - t0
            cpu = time.thread_time() - c0
        finally:
            env.close()
        rates[f"env.steps_per_s.{tag}"] = float(n / max(wall, 1e-9))
        rates[f"env.steps_per_s.{tag}.cpu"] = float(n / max(cpu, 1e-9))

