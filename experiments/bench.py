"""``qolo bench``: time every stage and the full step on fixed inputs, against thesis baselines.

Every figure is measured in this process, after a warm-up, on fixed seeded inputs, with the
BLAS/OpenMP thread pools pinned to one thread (threadpoolctl); it reports the median, p99 and
max wall-clock milliseconds over ``n`` repeats (and the median thread-CPU time, which other
processes on a shared machine cannot inflate).  Where a thesis-equivalent configuration exists it
runs in the same process on the same inputs and ``ratio = baseline_median / median`` (> 1: ours
is faster).

Inputs (see :mod:`experiments.bench_inputs`): frames recorded from the ``demo_crowd_follow``
world (2 LIDARs × 360 or 720 beams, 10 people) for the perception stage, the tracker and the full
step; the planners' own deterministic scenes (:mod:`experiments.tooling.planning_cases`); the
controllers' closed loop on the ideal unicycle (:mod:`experiments.tooling.control_cases`); a 20-person
world for the physics step, the LIDAR scan, the closed-loop real-time factor and rendering.

Thesis-equivalent baselines (the ``baseline`` column):

* perception stage: the thesis's Python path, LOF outlier removal + GMM(15) + Alg. 9 fusion, with
  the thesis's linear-weight velocity filter (``method = "gmm_lof"``);
* tracker: the same tracker with the thesis's linear-weight velocity filter (T_filter = 15);
* modulation: Alg. 2 + Alg. 3 as written, a Python loop over obstacles
  (:func:`pipeline.planning.baseline.loop_modulated_velocity`);
* reference points: the library-style iterative update (pairwise Nelder–Mead,
  :func:`pipeline.planning.baseline.sampling_reference_points` with ``exact=True``); the sampling
  variant is reported beside it;
* controllers: IPOPT (exact Hessian), no warm start, N = 15 (thesis §6.5.1): the velocity form for
  the velocity nMPC and the bounded MPC (both track the DS velocity), the position form for the
  position nMPC;
* full step: the thesis stack built from those pieces: K-means (K = 10) + linear-weight filter,
  the loop modulation (centres as reference points: the thesis found the library's update
  "unusable in real time", so it is not charged to the baseline), IPOPT cold N = 15.

Machine noise: the figures are wall-clock on whatever the machine is doing; the environment
block records the load average before and after the run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import json
import logging
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from pipeline.planning.baseline import ThesisPlanner

__all__ = [
    "BenchConfig",
    "ThesisPlanner",
    "measure",
    "environment",
    "thesis_stack_config",
    "make_stack",
    "run_bench",
    "to_markdown",
    "format_table",
    "profile_full_step",
    "profile_closed_loop",
    "closed_loop_breakdown",
    "run_bench_cli",
    "REQUIRED_RESULTS",
    "REQUIRED_RATES",
]

log = logging.getLogger(__name__)

REQUIRED_RESULTS = (
    "perception.default.2x360",
    "perception.kmeans.2x360",
    "perception.gmm.2x360",
    "planning.modulation.20",
    "planning.reference_points.10",
    "control.nmpc_velocity.N20",
    "control.nmpc_position.N20",
    "control.bounded_mpc.N20",
    "step.full",
    "sim.physics_step.20peds",
    "sim.lidar_scan.2x360",
)
REQUIRED_RATES = ("closed_loop.realtime_factor.20peds", "render.fps.640x480")
RESULT_KEYS = ("median_ms", "p99_ms", "max_ms", "n", "baseline_median_ms", "ratio")

GOALS = {
    "step.full.median_ms": 2.0,
    "step.full.p99_ms": 5.0,
    "step.full.ratio": 10.0,
    "closed_loop.realtime_factor.20peds": 20.0,
    "render.realtime_factor.composite": 3.0,
}


# ---------------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class BenchConfig:
    """What to run and how often.  :meth:`quick` fits in well under 2 minutes on 2 loaded cores.

    ``repeats``: timed calls per figure (stopped early once ``budget_s`` is spent and at least
    ``min_repeats`` ran); ``warmup``: untimed calls first.  ``capture_s``: seconds of the crowd
    scenario recorded as inputs.  ``control_steps``: closed-loop steps per controller (the first
    ``warmup`` are not counted).  ``closed_loop_s``: simulated seconds of the real-time-factor run.
    """

    quick: bool = False
    repeats: int = 400
    min_repeats: int = 30
    warmup: int = 10
    budget_s: float = 4.0
    seed: int = 0
    scenario: str = "demo_crowd_follow"
    n_people: int = 10
    crowd_people: int = 20
    capture_s: float = 10.0
    beams: Tuple[int, ...] = (360, 720)
    perception_methods: Tuple[str, ...] = ("segments", "dbscan", "kmeans", "gmm", "gmm_lof")
    detector_only: bool = True
    modulation_counts: Tuple[int, ...] = (1, 10, 20, 50)
    overlap_counts: Tuple[int, ...] = (10, 20)
    controllers: Tuple[str, ...] = ("nmpc_velocity", "nmpc_position", "bounded_mpc")
    horizons: Tuple[int, ...] = (7, 15, 20, 40)
    control_steps: int = 400
    closed_loop_s: float = 20.0
    closed_loop_thesis: bool = True
    step_gmm_lof_variant: bool = True
    render_frames: int = 60
    composite_s: float = 30.0
    single_thread: bool = True

    @classmethod
    def full(cls) -> "BenchConfig":
        return cls()

    @classmethod
    def quick_config(cls) -> "BenchConfig":
        return cls(
            quick=True, repeats=60, min_repeats=8, warmup=3, budget_s=0.8, capture_s=3.0,
            beams=(360,), perception_methods=("segments", "kmeans", "gmm", "gmm_lof"),
            detector_only=False, modulation_counts=(1, 20), overlap_counts=(10,), horizons=(20,),
            control_steps=80, closed_loop_s=4.0, closed_loop_thesis=False, render_frames=12, composite_s=3.0,
            step_gmm_lof_variant=False,
        )


# ---------------------------------------------------------------------------------------- timing
@contextlib.contextmanager
def _blas_threads(single: bool):
    if not single:
        yield None
        return
    try:
        from threadpoolctl import threadpool_limits  # a scikit-learn dependency
    except ImportError:  # pragma: no cover
        log.warning("threadpoolctl not installed: BLAS threads not pinned")
        yield None
        return
    # threadpoolctl only limits libraries already loaded: load scikit-learn's OpenMP runtime and
    # SciPy's BLAS first, or K-means/GMM would still run 2 OpenMP threads (45 ms vs 2 ms under load)
    import scipy.linalg  # noqa: F401
    import sklearn.cluster  # noqa: F401
    import sklearn.mixture  # noqa: F401
    import sklearn.neighbors  # noqa: F401

    with threadpool_limits(limits=1) as lim:
        yield lim


def _stats(wall_s: Sequence[float], cpu_s: Sequence[float]) -> Dict[str, Any]:
    w = np.asarray(wall_s, float) * 1e3
    c = np.asarray(cpu_s, float) * 1e3
    return {
        "median_ms": float(np.median(w)),
        "p99_ms": float(np.percentile(w, 99)),
        "max_ms": float(np.max(w)),
        "n": int(w.size),
        "cpu_median_ms": float(np.median(c)) if c.size else None,
        "cpu_p99_ms": float(np.percentile(c, 99)) if c.size else None,
    }


def measure(fn: Callable[[], object], cfg: BenchConfig, before: Optional[Callable[[], None]] = None,
            repeats: Optional[int] = None) -> Dict[str, Any]:
    """Time ``fn()`` after ``cfg.warmup`` untimed calls; ``before()`` (untimed) runs before each call."""
    for _ in range(cfg.warmup):
        if before is not None:
            before()
        fn()
    n_max = int(repeats or cfg.repeats)
    wall, cpu = [], []
    t_end = time.perf_counter() + cfg.budget_s
    for _ in range(n_max):
        if before is not None:
            before()
        c0 = time.thread_time()
        t0 = time.perf_counter()
        fn()
        t1 = time.perf_counter()
        cpu.append(time.thread_time() - c0)
        wall.append(t1 - t0)
        if t1 > t_end and len(wall) >= cfg.min_repeats:
            break
    return _stats(wall, cpu)


def _result(ours: Dict[str, Any], base: Optional[Dict[str, Any]] = None, note: str = "",
            **extra) -> Dict[str, Any]:
    out = dict(ours)
    if base is None:
        out["baseline_median_ms"] = None
        out["baseline_p99_ms"] = None
        out["ratio"] = None
    else:
        out["baseline_median_ms"] = base["median_ms"]
        out["baseline_p99_ms"] = base["p99_ms"]
        out["ratio"] = float(base["median_ms"] / max(ours["median_ms"], 1e-12))
    if note:
        out["baseline"] = note
    out.update(extra)
    return out


# ---------------------------------------------------------------------------------- thesis stack
def thesis_stack_config(ours, perception: str = "kmeans"):
    """The thesis configuration of a ``StackConfig``: K-means (or ``perception``, e.g. "gmm_lof") +
    linear-weight filter, IPOPT cold N = 15 (the loop modulation is put in by :func:`make_stack`)."""
    per = dataclasses.replace(ours.perception, method=perception, velocity_filter="linear_weight")
    ctl = dataclasses.replace(ours.control, controller="nmpc_velocity", horizon=15, solver="ipopt",
                              warm_start=False, max_iter=3000, deadline_ms=1e9)
    return dataclasses.replace(ours, perception=per, control=ctl, deadline_ms=1e9)


def make_stack(scenario, seed: int, thesis: bool = False, thesis_perception: str = "kmeans",
               solver: Optional[str] = None):
    """The scenario's stack (``thesis=False``) or its thesis-equivalent configuration;
    ``solver`` replaces the nMPC's solver of the scenario's stack."""
    from experiments.wiring import build_policy
    from pipeline.stack import Stack

    cfg = build_policy(scenario, seed).stack.config
    if solver is not None:
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, solver=solver))
    goal = np.asarray(scenario.goal.position, float) if scenario.goal else None
    if not thesis:
        return Stack(cfg, seed=seed, goal_xy=goal)
    stack = Stack(thesis_stack_config(cfg, thesis_perception), seed=seed, goal_xy=goal)
    stack.planner = ThesisPlanner(stack.config.planning)
    return stack


# ------------------------------------------------------------------------------------ replaying
class _Replay:
    """Feeds recorded frames in order to ``step(frame)``; at the end it resets (untimed) and wraps."""

    def __init__(self, frames, step: Callable[[Any], object], reset: Callable[[], None]):
        self.frames, self._step, self._reset = frames, step, reset
        self.i = 0
        self.outputs: List[Any] = []
        self.keep = False

    def before(self) -> None:
        if self.i >= len(self.frames):
            self._reset()
            self.i = 0

    def __call__(self):
        fr = self.frames[self.i]
        self.i += 1
        out = self._step(fr)
        if self.keep:
            self.outputs.append(out)
        return out


def _bench_perception(rec, cfg: BenchConfig, res: Dict[str, Any]) -> None:
    from pipeline.perception import Perception

    from experiments.wiring import build_policy

    base_cfg = build_policy(rec.scenario, cfg.seed).stack.config.perception
    tag = f"2x{rec.beams}"
    figs: Dict[str, Dict[str, Any]] = {}
    for m in cfg.perception_methods:
        pc = dataclasses.replace(base_cfg, method=m,
                                 velocity_filter="linear_weight" if m == "gmm_lof" else base_cfg.velocity_filter)
        per = Perception(pc, seed=cfg.seed)
        rp = _Replay(rec.frames, lambda fr, per=per: per.step(fr.scans, fr.robot, fr.people, fr.t_s), per.reset)
        figs[m] = measure(rp, cfg, rp.before)
        log.info("perception %s %s: %.3f ms", m, tag, figs[m]["median_ms"])
    base = figs.get("gmm_lof")
    note = "LOF + GMM(15) + Alg. 9 fusion, linear-weight filter (thesis Python path)"
    names = {"segments": "default"}
    for m, f in figs.items():
        name = f"perception.{names.get(m, m)}.{tag}"
        res[name] = _result(f, None if m == "gmm_lof" else base, "" if m == "gmm_lof" else note)
    if cfg.detector_only:
        _bench_detectors(rec, cfg, res)
    # tracker alone, on the default detector's detections of the same frames
    from pipeline.perception.tracking import MultiTargetTracker

    per = Perception(dataclasses.replace(base_cfg, method="segments"), seed=cfg.seed)
    dets = [(per.step(fr.scans, fr.robot, fr.people, fr.t_s).detections, fr.t_s) for fr in rec.frames]
    tr_figs = {}
    for vf in ("kalman", "linear_weight"):
        trk = MultiTargetTracker(dataclasses.replace(base_cfg.tracker, velocity_filter=vf))
        rp = _Replay(dets, lambda d, trk=trk: trk.step(d[0], d[1]), trk.reset)
        tr_figs[vf] = measure(rp, cfg, rp.before)
    res[f"perception.tracker.{tag}"] = _result(tr_figs["kalman"], tr_figs["linear_weight"],
                                               "same tracker, thesis linear-weight filter (T_filter 15)")


def _bench_detectors(rec, cfg: BenchConfig, res: Dict[str, Any]) -> None:
    from experiments.tooling import perception_cases as pbc
    from pipeline.perception.scan_points import scans_to_points

    pts = tuple(scans_to_points(fr.scans, fr.robot.pose) for fr in rec.frames)
    case = pbc.BenchCase(name=rec.name, n_beams=rec.beams, frames=rec.frames, points=pts)
    calls = pbc.detector_callables(case, seed=cfg.seed)
    figs = {k: measure(calls[k], cfg) for k in ("segments", "dbscan", "kmeans", "lof", "gmm_cold", "gmm_lof_cold")}
    base = figs["gmm_lof_cold"]
    for k, f in figs.items():
        res[f"perception.detect.{k}.2x{rec.beams}"] = _result(
            f, None if k == "gmm_lof_cold" else base, "" if k == "gmm_lof_cold" else "LOF + GMM(15) cold, detector only")


def _bench_planning(cfg: BenchConfig, res: Dict[str, Any]) -> None:
    from pipeline.planning import PlannerConfig
    from experiments.tooling import planning_cases as plc
    from pipeline.planning.planner import DSPlanner
    from pipeline.types import Obstacles, RobotState, Target

    mod = plc.modulation_cases(cfg.modulation_counts)
    for n in cfg.modulation_counts:
        ours = measure(mod[f"modulation/ours/n={n}"], cfg)
        base = measure(mod[f"modulation/baseline/n={n}"], cfg)
        res[f"planning.modulation.{n}"] = _result(ours, base, "Alg. 2 + 3 as a Python loop over obstacles")
    refs = plc.reference_point_cases(cfg.overlap_counts, baseline=True)
    for n in cfg.overlap_counts:
        ours = measure(refs[f"reference_points/ours/n={n}"], cfg)
        slow = dataclasses.replace(cfg, warmup=1, min_repeats=3, budget_s=min(cfg.budget_s, 1.5))
        base = measure(refs[f"reference_points/baseline_exact/n={n}"], slow, repeats=max(3, cfg.repeats // 10))
        samp = measure(refs[f"reference_points/baseline/n={n}"], slow, repeats=max(3, cfg.repeats // 5))
        res[f"planning.reference_points.{n}"] = _result(
            ours, base, "library-style iterative update (pairwise Nelder-Mead)",
            sampling_baseline_median_ms=samp["median_ms"],
            sampling_ratio=float(samp["median_ms"] / max(ours["median_ms"], 1e-12)))
    for n in (10, 20):
        x, c, a, th, vel, om = plc.crowd_scene(n)
        obs = Obstacles(center=c, axes_m=a, angle_rad=th, velocity=vel, angular_velocity_radps=om)
        target = Target(position=[3.0, 0.5], velocity=[0.3, 0.0], track_id=99, visible=True)
        robot = RobotState(t_s=0.0, pose=[x[0], x[1], 0.0])
        figs = []
        for planner in (DSPlanner(PlannerConfig(attractor="local")), ThesisPlanner(PlannerConfig(attractor="local"))):
            figs.append(measure(lambda p=planner: p.step(robot, obs, target, None, 0.0), cfg))
        res[f"planning.planner_step.{n}"] = _result(figs[0], figs[1], "DSPlanner with the loop modulation")


class _TimedController:
    def __init__(self, controller) -> None:
        self.controller = controller
        self.wall: List[float] = []
        self.cpu: List[float] = []

    def reset(self) -> None:
        self.controller.reset()

    def step(self, state, plan, t_s):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        cmd = self.controller.step(state, plan, t_s)
        self.wall.append(time.perf_counter() - t0)
        self.cpu.append(time.thread_time() - c0)
        return cmd


def _control_figure(config, cfg: BenchConfig) -> Dict[str, Any]:
    from pipeline.control.closed_loop import moving_attractor_ds, run_closed_loop
    from pipeline.control.factory import make_controller

    t0 = time.perf_counter()
    ctl = _TimedController(make_controller(config))
    build_s = time.perf_counter() - t0
    n = cfg.control_steps + cfg.warmup
    logd = run_closed_loop(ctl, moving_attractor_ds(), start=(0.0, -0.5, 0.0),
                           duration_s=n * config.dt_s, dt_s=config.dt_s)
    w = cfg.warmup
    out = _stats(ctl.wall[w:], ctl.cpu[w:])
    status = np.asarray(logd["status"])[w:]
    out["failures"] = int(np.count_nonzero(status != "ok"))
    out["build_s"] = build_s
    return out


def _bench_control(cfg: BenchConfig, res: Dict[str, Any]) -> None:
    from experiments.tooling.control_cases import CASES
    from pipeline.control.config import ControlConfig

    base = {
        "nmpc_velocity": _control_figure(CASES["thesis_baseline_nmpc_velocity_N15"].config, cfg),
        "nmpc_position": _control_figure(CASES["thesis_baseline_nmpc_position_N15"].config, cfg),
    }
    base["bounded_mpc"] = base["nmpc_velocity"]
    notes = {"nmpc_velocity": "velocity nMPC, IPOPT cold, N = 15",
             "nmpc_position": "position nMPC, IPOPT cold, N = 15",
             "bounded_mpc": "velocity nMPC, IPOPT cold, N = 15"}
    for c in cfg.controllers:
        for n in cfg.horizons:
            name = f"{c}_N{n}"
            conf = CASES[name].config if name in CASES else ControlConfig(controller=c, horizon=n)
            fig = _control_figure(conf, cfg)
            res[f"control.{c}.N{n}"] = _result(fig, base[c], notes[c], baseline_failures=base[c]["failures"])
            log.info("control %s: %.3f ms", name, fig["median_ms"])
    for c in ("nmpc_velocity", "nmpc_position"):  # the real-time iteration and the converged
        if c in cfg.controllers and 20 in cfg.horizons:  # solve, side by side
            for solver in ("rti", "fatrop"):
                fig = _control_figure(ControlConfig(controller=c, horizon=20, solver=solver), cfg)
                res[f"control.{c}.N20.{solver}"] = _result(fig, base[c], notes[c],
                                                           baseline_failures=base[c]["failures"])


def _bench_step(rec, cfg: BenchConfig, res: Dict[str, Any]) -> None:
    figs = []
    variants = [(False, "kmeans"), (True, "kmeans")] + ([(True, "gmm_lof")] if cfg.step_gmm_lof_variant else [])
    for thesis, per in variants:
        stack = make_stack(rec.scenario, cfg.seed, thesis=thesis, thesis_perception=per)
        stages: List[Tuple[float, float, float]] = []

        def step(fr, stack=stack, stages=stages):
            cmd, info = stack.step(fr.scans, fr.robot, fr.people, fr.t_s)
            tm = info.timings
            stages.append((tm.perception_ms, tm.planning_ms, tm.control_ms))
            return cmd

        rp = _Replay(rec.frames, step, stack.reset)
        fig = measure(rp, cfg, rp.before)
        st = np.asarray(stages[cfg.warmup:], float)
        fig["perception_median_ms"], fig["planning_median_ms"], fig["control_median_ms"] = (
            float(v) for v in np.median(st, axis=0))
        figs.append(fig)
    name = "step.full" if rec.beams == 360 else f"step.full.2x{rec.beams}"
    res[name] = _result(figs[0], figs[1], "thesis stack: K-means + loop modulation + IPOPT cold N = 15",
                        baseline_stages_median_ms={k: figs[1][f"{k}_median_ms"]
                                                   for k in ("perception", "planning", "control")})
    if rec.beams == 360:  # the same stack with the nMPC solved to convergence (fatrop)
        stack = make_stack(rec.scenario, cfg.seed, solver="fatrop")
        rp = _Replay(rec.frames, lambda fr, stack=stack: stack.step(
            fr.scans, fr.robot, fr.people, fr.t_s)[0], stack.reset)
        res[name + ".fatrop"] = _result(measure(rp, cfg, rp.before), figs[1],
                                        "thesis stack: K-means + loop modulation + IPOPT cold N = 15")
    if len(figs) > 2:  # informational: the thesis stack with its GMM + LOF perception instead
        res[name + ".vs_thesis_gmm_lof"] = _result(
            figs[0], figs[2], "thesis stack with LOF + GMM(15) perception + loop modulation + IPOPT cold N = 15",
            baseline_stages_median_ms={k: figs[2][f"{k}_median_ms"] for k in ("perception", "planning", "control")})


def _bench_sim(cfg: BenchConfig, res: Dict[str, Any], rates: Dict[str, Any], skipped: Dict[str, str]) -> None:
    import mujoco

    from experiments.bench_inputs import bench_scenario
    from sim.world import World

    for beams in cfg.beams:
        sc = bench_scenario(beams, cfg.crowd_people, cfg.scenario)
        world = World(sc.world_spec(), np.random.default_rng(cfg.seed))
        world.set_command(0.4, 0.2)
        world.advance()
        est = world.robot_estimate()
        res[f"sim.lidar_scan.2x{beams}"] = _result(measure(lambda w=world, e=est: w.scans(e), cfg))
        if beams != cfg.beams[0]:
            continue
        m, d = world.model, world.data
        res[f"sim.physics_step.{cfg.crowd_people}peds"] = _result(measure(lambda: mujoco.mj_step(m, d), cfg))
        res[f"sim.control_period.{cfg.crowd_people}peds"] = _result(
            measure(world.advance, dataclasses.replace(cfg, repeats=max(cfg.min_repeats, cfg.repeats // 4))),
            physics_steps=sc.sim.physics.crowd_steps_per_control_step * sc.sim.physics.physics_steps_per_crowd_step)
        _bench_render(world, cfg, rates, skipped)


def _bench_render(world, cfg: BenchConfig, rates: Dict[str, Any], skipped: Dict[str, str]) -> None:
    key = "render.fps.640x480"
    try:
        from sim.config import RenderConfig
        from sim.render import Renderer

        r = Renderer(world.model, RenderConfig(width=640, height=480))
    except Exception as exc:  # RenderUnavailable or a broken GL stack
        rates[key] = None
        skipped[key] = f"{type(exc).__name__}: {exc}"
        log.warning("render fps skipped: %s", exc)
        return
    try:
        fig = measure(lambda: r.render(world.data), dataclasses.replace(cfg, warmup=2),
                      repeats=cfg.render_frames)
        rates[key] = float(1e3 / fig["median_ms"])
    except Exception as exc:
        rates[key] = None
        skipped[key] = f"{type(exc).__name__}: {exc}"
    finally:
        r.close()


def _bench_composite(cfg: BenchConfig, rates: Dict[str, Any], skipped: Dict[str, str]) -> None:
    """``render.realtime_factor.composite``: ``composite_s`` of the demo scenario with the default
    composite video and the rerun recording (the runner's loop: simulated / wall seconds), after a
    0.5 s warm-up run.
    ``.cpu``: simulated seconds / (CPU seconds of this process — every thread, llvmpipe's
    included — plus the ffmpeg encoder's, shared by 2 cores): what 2 idle cores would give."""
    import resource

    from experiments.config import list_scenarios, load_scenario
    from experiments.runner import run_episode
    from experiments.wiring import build_policy

    key = "render.realtime_factor.composite"
    sc = dataclasses.replace(load_scenario(list_scenarios()[cfg.scenario]), duration_s=cfg.composite_s)
    with tempfile.TemporaryDirectory(prefix="qolo-bench-video-") as tmp:
        # Warm-up (imports, the EGL driver, fonts), then CasADi builds the solver outside the run.
        run_episode(dataclasses.replace(sc, duration_s=0.5), seed=cfg.seed, out_dir=Path(tmp) / "warm",
                    video=True, rerun=True)
        policy = build_policy(sc, cfg.seed)
        ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        c0 = time.process_time()
        r = run_episode(sc, seed=cfg.seed, out_dir=Path(tmp) / "run", video=True, rerun=True, policy=policy)
        cpu = time.process_time() - c0
        ch1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.video is None:
        rates[key] = rates[key + ".cpu"] = None
        skipped[key] = skipped[key + ".cpu"] = r.video_error or "no video written"
        return
    cpu += (ch1.ru_utime + ch1.ru_stime) - (ch0.ru_utime + ch0.ru_stime)
    sim_s = float(r.metrics.get("sim_time_s", cfg.composite_s))
    rates[key] = float(r.metrics["realtime_factor"])
    rates[key + ".cpu"] = float(sim_s / max(cpu / 2.0, 1e-9))


def _closed_loop_rtf(cfg: BenchConfig, thesis: bool = False) -> Tuple[float, float]:
    """Headless ``run_episode`` (no rerun, no video) of the bench scenario with ``crowd_people``.

    Returns the runner's own real-time factor (simulated / wall seconds of the loop) and the
    CPU-bound one (simulated seconds / thread CPU seconds of the whole episode incl. building the
    world and writing the outputs; the stack is built before), which other processes on a shared
    machine do not lower.
    """
    from experiments.bench_inputs import bench_scenario
    from experiments.runner import run_episode
    from experiments.wiring import StackPolicy

    sc = bench_scenario(360, cfg.crowd_people, cfg.scenario, duration_s=cfg.closed_loop_s)
    policy = StackPolicy(make_stack(sc, cfg.seed, thesis=thesis))
    with tempfile.TemporaryDirectory(prefix="qolo-bench-") as tmp:
        c0 = time.thread_time()
        r = run_episode(sc, seed=cfg.seed, out_dir=Path(tmp), video=False, rerun=False, policy=policy)
        cpu = time.thread_time() - c0
    sim_s = float(r.metrics.get("sim_time_s", cfg.closed_loop_s))
    return float(r.metrics["realtime_factor"]), float(sim_s / max(cpu, 1e-9))


def closed_loop_breakdown(cfg: BenchConfig, seconds: float = 10.0) -> Dict[str, float]:
    """Mean thread-CPU ms per control step of each part of the episode loop
    (``experiments.episode.Episode``: observe, stack step, record, advance).

    Same scenario, seed and stack as the real-time-factor run; ``record`` is the contacts, the
    per-step measures, the metrics and the perception scorer; ``advance.crowd_steps`` /
    ``advance.physics_steps`` split ``advance`` (5 crowd steps of 5 physics steps each).
    """
    import mujoco

    from experiments.bench_inputs import bench_scenario
    from experiments.episode import Episode
    from experiments.wiring import StackPolicy

    sc = bench_scenario(360, cfg.crowd_people, cfg.scenario)
    ep = Episode(sc, cfg.seed, StackPolicy(make_stack(sc, cfg.seed)))
    ep.reset()
    world = ep.world
    parts = ("observe", "stack_step", "record", "advance")
    acc = {k: [] for k in parts}

    def timed(key, fn, *args):
        c0 = time.thread_time()
        out = fn(*args)
        acc[key].append(time.thread_time() - c0)
        return out

    for _ in range(max(1, int(round(seconds / sc.sim.physics.control_dt_s)))):
        obs = timed("observe", ep.observe)
        dec = timed("stack_step", ep.decide, obs)
        ep.apply(dec.command.v_mps, dec.command.omega_radps)
        timed("record", ep.record, obs, dec)
        timed("advance", ep.advance)
    out = {k: float(np.mean(v) * 1e3) for k, v in acc.items() if v}
    ph = sc.sim.physics
    crowd, phys = [], []
    for _ in range(50):
        c0 = time.thread_time()
        world._step_crowd(ph.physics_steps_per_crowd_step * ph.timestep_s)
        crowd.append(time.thread_time() - c0)
        c0 = time.thread_time()
        world.drive.update(world.data, ph.physics_steps_per_crowd_step * ph.timestep_s)
        mujoco.mj_step(world.model, world.data, nstep=ph.physics_steps_per_crowd_step)
        phys.append(time.thread_time() - c0)
    out["advance.crowd_steps"] = float(np.median(crowd) * 1e3 * ph.crowd_steps_per_control_step)
    out["advance.physics_steps"] = float(np.median(phys) * 1e3 * ph.crowd_steps_per_control_step)
    out["total"] = float(sum(out[k] for k in parts if k in out))
    return out


# --------------------------------------------------------------------------------- environment
def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(mod: str) -> Optional[str]:
    try:
        from importlib.metadata import version

        return version(mod)
    except Exception:
        return None


def _git_commit() -> Optional[str]:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or None
    except Exception:
        return None


def environment(cfg: BenchConfig) -> Dict[str, Any]:
    """The machine and software the figures were measured on (load average at the start)."""
    try:
        import psutil

        physical = psutil.cpu_count(logical=False)
        affinity = len(psutil.Process().cpu_affinity())
    except Exception:
        physical, affinity = None, None
    pools = []
    try:
        from threadpoolctl import threadpool_info

        pools = [{"api": p.get("user_api"), "lib": p.get("internal_api"), "num_threads": p.get("num_threads")}
                 for p in threadpool_info()]
    except Exception:
        pass
    return {
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "mode": "quick" if cfg.quick else "full",
        "cpu_model": _cpu_model(),
        "logical_cores": os.cpu_count(),
        "physical_cores": physical,
        "usable_cores": affinity,
        "load_average_start": [round(x, 2) for x in os.getloadavg()],
        "load_average_end": None,
        "single_threaded": bool(cfg.single_thread),
        "blas_threads": 1 if cfg.single_thread else None,
        "thread_pools_at_start": pools,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": _version("scipy"),
        "mujoco": _version("mujoco"),
        "casadi": _version("casadi"),
        "scikit-learn": _version("scikit-learn"),
        "git_commit": _git_commit(),
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "inputs": (f"{cfg.scenario} world recorded {cfg.capture_s:g} s, seed {cfg.seed}, "
                   f"{cfg.n_people} people; sim figures with {cfg.crowd_people} people"),
        "note": "wall-clock on a shared machine: figures are noisy (see the load averages)",
    }


# -------------------------------------------------------------------------------------- the run
def run_bench(cfg: BenchConfig = BenchConfig()) -> Dict[str, Any]:
    """Run every figure of ``cfg`` and return the JSON-ready result document."""
    from experiments.bench_inputs import record_frames

    t_start = time.perf_counter()
    env = environment(cfg)
    results: Dict[str, Any] = {}
    rates: Dict[str, Any] = {}
    skipped: Dict[str, str] = {}
    with _blas_threads(cfg.single_thread) as lim:
        if lim is not None:
            from threadpoolctl import threadpool_info

            env["thread_pools_pinned"] = [{"api": p.get("user_api"), "num_threads": p.get("num_threads")}
                                          for p in threadpool_info()]
        recs = {}
        for beams in cfg.beams:
            recs[beams] = record_frames(beams, cfg.n_people, cfg.capture_s, cfg.seed, cfg.scenario)
        for beams, rec in recs.items():
            _bench_perception(rec, cfg, results)
            _bench_step(rec, cfg, results)
        _bench_planning(cfg, results)
        _bench_control(cfg, results)
        _bench_sim(cfg, results, rates, skipped)
        _bench_composite(cfg, rates, skipped)
        key = f"closed_loop.realtime_factor.{cfg.crowd_people}peds"
        rates[key], rates[key + ".cpu"] = _closed_loop_rtf(cfg)
        if cfg.closed_loop_thesis:
            rates[key + ".thesis_stack"], rates[key + ".thesis_stack.cpu"] = _closed_loop_rtf(cfg, True)
        breakdown = closed_loop_breakdown(cfg, min(cfg.closed_loop_s, 10.0)) if not cfg.quick else None
    env["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    env["bench_wall_s"] = round(time.perf_counter() - t_start, 1)
    doc = {
        "environment": env,
        "results": {k: results[k] for k in sorted(results)},
        "rates": rates,
        "skipped": skipped,
        "goals": goal_report(results, rates),
    }
    if breakdown is not None:
        doc["closed_loop_breakdown_ms"] = breakdown
    return doc


def goal_report(results: Dict[str, Any], rates: Dict[str, Any]) -> Dict[str, Any]:
    """Each performance goal (``GOALS``) with the measured value and whether it is met."""
    step = results.get("step.full", {})
    vals = {
        "step.full.median_ms": step.get("median_ms"),
        "step.full.p99_ms": step.get("p99_ms"),
        "step.full.ratio": step.get("ratio"),
        "closed_loop.realtime_factor.20peds": rates.get("closed_loop.realtime_factor.20peds"),
        "render.realtime_factor.composite": rates.get("render.realtime_factor.composite"),
    }
    cpu_vals = {
        "step.full.median_ms": step.get("cpu_median_ms"),
        "step.full.p99_ms": step.get("cpu_p99_ms"),
        "step.full.ratio": None,
        "closed_loop.realtime_factor.20peds": rates.get("closed_loop.realtime_factor.20peds.cpu"),
        "render.realtime_factor.composite": rates.get("render.realtime_factor.composite.cpu"),
    }
    out = {}
    for k, goal in GOALS.items():
        v = vals.get(k)
        if k.endswith("_ms"):
            met = v is not None and v <= goal
            rule = f"<= {goal:g}"
        else:
            met = v is not None and v >= goal
            rule = f">= {goal:g}"
        out[k] = {"value": v, "goal": rule, "met": bool(met), "cpu_value": cpu_vals.get(k)}
    return out


# ------------------------------------------------------------------------------------ reporting
def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        if abs(v) >= 100:
            return f"{v:.0f}"
        if abs(v) >= 10:
            return f"{v:.1f}"
        return f"{v:.{digits}f}"
    return str(v)


README_RESULTS = (
    "step.full", "step.full.2x720", "step.full.vs_thesis_gmm_lof",
    "perception.default.2x360", "perception.default.2x720", "perception.kmeans.2x360",
    "perception.gmm.2x360", "perception.tracker.2x360",
    "planning.modulation.1", "planning.modulation.20", "planning.modulation.50",
    "planning.reference_points.10", "planning.reference_points.20",
    "control.nmpc_velocity.N15", "control.nmpc_velocity.N20", "control.nmpc_position.N20",
    "control.nmpc_velocity.N20.rti", "control.nmpc_velocity.N20.fatrop",
    "control.nmpc_position.N20.rti", "control.nmpc_position.N20.fatrop", "step.full.fatrop",
    "control.bounded_mpc.N20",
    "sim.physics_step.20peds", "sim.control_period.20peds", "sim.lidar_scan.2x360", "sim.lidar_scan.2x720",
)


def _rows(doc: Dict[str, Any], names: Optional[Sequence[str]] = None) -> List[List[str]]:
    rows = []
    res = doc["results"]
    for name in (names if names is not None else list(res)):
        if name not in res:
            continue
        r = res[name]
        ratio = r.get("ratio")
        rows.append([name, _fmt(r["median_ms"]), _fmt(r["p99_ms"]), _fmt(r["max_ms"]), str(r["n"]),
                     _fmt(r.get("baseline_median_ms")), "—" if ratio is None else f"{ratio:.1f}×"])
    return rows


_HEADER = ["figure", "median ms", "p99 ms", "max ms", "n", "thesis-config median ms", "ratio (thesis / ours)"]


def to_markdown(doc: Dict[str, Any]) -> str:
    """A short Markdown section: environment line, goals, the table and the rates."""
    env = doc["environment"]
    lines = [
        "## Performance",
        "",
        f"Generated by `qolo bench{' --quick' if env['mode'] == 'quick' else ''} --markdown` on "
        f"{env['date']} ({env['mode']} mode, {env.get('bench_wall_s', '?')} s): {env['cpu_model']}, "
        f"{env['logical_cores']} logical cores, load average {env['load_average_start']} → "
        f"{env['load_average_end']} (machine shared with other work: figures are noisy); one BLAS "
        f"thread (threadpoolctl); Python {env['python']}, numpy {env['numpy']}, MuJoCo {env['mujoco']}, "
        f"CasADi {env['casadi']}, scikit-learn {env['scikit-learn']}; commit {env.get('git_commit')}.",
        "",
        "Wall-clock milliseconds per call after warm-up; *ratio* = thesis-configuration median / ours "
        "(> 1: ours is faster), both measured in the same process on the same inputs.",
        "",
        "| " + " | ".join(_HEADER) + " |",
        "|" + "|".join(["---"] + ["---:"] * (len(_HEADER) - 1)) + "|",
    ]
    def table(names):
        out = ["| " + " | ".join(_HEADER) + " |", "|" + "|".join(["---"] + ["---:"] * (len(_HEADER) - 1)) + "|"]
        for row in _rows(doc, names):
            out.append("| `" + row[0] + "` | " + " | ".join(row[1:]) + " |")
        return out

    lines = lines[:-2] + table(README_RESULTS)
    lines += ["", "| rate | value |", "|---|---:|"]
    for k, v in doc["rates"].items():
        txt = _fmt(v, 1) if v is not None else f"skipped ({doc['skipped'].get(k, '')})"
        lines.append(f"| `{k}` | {txt} |")
    lines += ["", "| goal (2 cores, one thread) | target | measured (wall) | met | thread-CPU time |",
              "|---|---|---:|---|---:|"]
    for k, g in doc.get("goals", {}).items():
        lines.append(f"| `{k}` | {g['goal']} | {_fmt(g['value'])} | {'yes' if g['met'] else '**no**'} | "
                     f"{_fmt(g.get('cpu_value'))} |")
    lines += ["", "Goals are judged on wall-clock figures; the thread-CPU column (time this thread ran, "
              "which preemption by other processes does not inflate) shows what an idle machine would give."]
    st = doc["results"].get("step.full", {})
    if st.get("perception_median_ms") is not None:
        b = st.get("baseline_stages_median_ms") or {}
        lines += ["", "Full step by stage (median ms, ours / thesis configuration): " + ", ".join(
            f"{k} {_fmt(st.get(k + '_median_ms'))} / {_fmt(b.get(k))}" for k in ("perception", "planning", "control"))
            + "."]
    bd = doc.get("closed_loop_breakdown_ms")
    if bd:
        lines += ["", "Closed loop per control step (thread-CPU ms, 20 people): " + ", ".join(
            f"{k} {_fmt(v)}" for k, v in bd.items()) + "."]
    lines += ["", "<details><summary>All figures</summary>", ""] + table(None) + ["", "</details>"]
    lines += [
        "",
        "Baselines: perception = LOF + GMM(15) + fusion with the linear-weight filter; modulation = "
        "Alg. 2/3 as a per-obstacle Python loop; reference points = library-style iterative "
        "(pairwise Nelder–Mead) update; controllers = IPOPT, no warm start, N = 15; full step = "
        "K-means + loop modulation + IPOPT cold N = 15 (`experiments/bench.py` docstring). "
        "Inputs: frames recorded from the seeded `demo_crowd_follow` world (2 LIDARs, 10 people); "
        "simulator figures with 20 people.",
        "",
    ]
    return "\n".join(lines)


def format_table(doc: Dict[str, Any]) -> str:
    """Plain-text table for the terminal."""
    rows = [_HEADER] + _rows(doc)
    widths = [max(len(r[i]) for r in rows) for i in range(len(_HEADER))]
    out = []
    for j, r in enumerate(rows):
        out.append("  ".join(c.ljust(widths[i]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(r)))
        if j == 0:
            out.append("  ".join("-" * w for w in widths))
    env = doc["environment"]
    out.append("")
    for k, v in doc["rates"].items():
        out.append(f"{k}: {_fmt(v, 1) if v is not None else 'skipped: ' + doc['skipped'].get(k, '')}")
    for k, g in doc.get("goals", {}).items():
        out.append(f"goal {k} {g['goal']}: {_fmt(g['value'])} -> {'met' if g['met'] else 'MISSED'}"
                   f" (thread CPU: {_fmt(g.get('cpu_value'))})")
    out.append(f"{env['mode']} mode, {env['date']}, {env['cpu_model']}, {env['logical_cores']} cores, "
               f"load {env['load_average_start']} -> {env['load_average_end']}, one BLAS thread, "
               f"{env.get('bench_wall_s')} s")
    return "\n".join(out)


# ------------------------------------------------------------------------------------ profiling
def profile_full_step(n_steps: int = 300, beams: int = 360, seed: int = 0, top: int = 25,
                      sort: str = "tottime") -> str:
    """cProfile of ``Stack.step`` replayed on recorded frames (our default stack); pstats text."""
    import cProfile
    import io
    import pstats

    from experiments.bench_inputs import record_frames

    rec = record_frames(beams, 10, 10.0, seed)
    stack = make_stack(rec.scenario, seed)
    with _blas_threads(True):
        for fr in rec.frames[:10]:
            stack.step(fr.scans, fr.robot, fr.people, fr.t_s)
        stack.reset()
        prof = cProfile.Profile()
        prof.enable()
        for k in range(n_steps):
            if k and k % len(rec.frames) == 0:
                stack.reset()
            fr = rec.frames[k % len(rec.frames)]
            stack.step(fr.scans, fr.robot, fr.people, fr.t_s)
        prof.disable()
    s = io.StringIO()
    pstats.Stats(prof, stream=s).sort_stats(sort).print_stats(top)
    return s.getvalue()


def profile_closed_loop(seconds: float = 10.0, seed: int = 0, top: int = 25, sort: str = "tottime") -> str:
    """cProfile of a headless closed-loop episode with 20 people; pstats text."""
    import cProfile
    import io
    import pstats

    cfg = dataclasses.replace(BenchConfig(), closed_loop_s=seconds, seed=seed)
    prof = cProfile.Profile()
    with _blas_threads(True):
        _closed_loop_rtf(dataclasses.replace(cfg, closed_loop_s=0.5))  # imports, caches: not profiled
        prof.enable()
        _closed_loop_rtf(cfg)
        prof.disable()
    s = io.StringIO()
    pstats.Stats(prof, stream=s).sort_stats(sort).print_stats(top)
    return s.getvalue()


# ------------------------------------------------------------------------------------------- CLI
def _check_finite(doc: Dict[str, Any]) -> List[str]:
    bad = []
    for name, r in doc["results"].items():
        for k in ("median_ms", "p99_ms", "max_ms"):
            v = r.get(k)
            if v is None or not math.isfinite(v) or v <= 0:
                bad.append(f"{name}.{k}")
    return bad


def run_bench_cli(args) -> int:
    """``qolo bench [--quick] [--json OUT] [--markdown OUT]``: run, print the table, write files."""
    cfg = BenchConfig.quick_config() if getattr(args, "quick", False) else BenchConfig.full()
    doc = run_bench(cfg)
    text = json.dumps(doc, indent=2, sort_keys=False, allow_nan=True)
    if getattr(args, "json", None):
        p = Path(args.json)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text + "\n", encoding="utf-8")
    if getattr(args, "markdown", None):
        p = Path(args.markdown)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(to_markdown(doc), encoding="utf-8")
    print(format_table(doc))
    bad = _check_finite(doc)
    if bad:
        print("qolo bench: non-finite figures: " + ", ".join(bad), file=sys.stderr)
        return 1
    return 0
