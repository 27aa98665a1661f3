"""Bench figures of each stage (perception, detectors, planning, control, full step), of the
simulator (physics step, LIDAR scan, rendering) and of the closed loop (real-time factor, the
per-part breakdown of the episode loop, profiles).
"""

from __future__ import annotations

import dataclasses
import logging
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Tuple

import numpy as np

from experiments.bench_baseline import make_stack
from experiments.bench_timing import (
    BenchConfig,
    Replay,
    blas_threads,
    measure,
    result_row,
    timing_stats,
)
from pipeline.planning.baseline import ThesisPlanner

log = logging.getLogger(__name__)


def bench_perception(rec, cfg: BenchConfig, res: Dict[str, Any]) -> None:
    from experiments.wiring import build_policy
    from pipeline.perception import Perception

    base_cfg = build_policy(rec.scenario, cfg.seed).stack.config.perception
    tag = f"2x{rec.beams}"
    figs: Dict[str, Dict[str, Any]] = {}
    for m in cfg.perception_methods:
        pc = dataclasses.replace(base_cfg, method=m,
                                 velocity_filter="linear_weight" if m == "gmm_lof" else base_cfg.velocity_filter)
        per = Perception(pc, seed=cfg.seed)
        rp = Replay(rec.frames, lambda fr, per=per: per.step(fr.scans, fr.robot, fr.people, fr.t_s), per.reset)
        figs[m] = measure(rp, cfg, rp.before)
        log.info("perception %s %s: %.3f ms", m, tag, figs[m]["median_ms"])
    base = figs.get("gmm_lof")
    note = "LOF + GMM(15) + Alg. 9 fusion, linear-weight filter (thesis Python path)"
    names = {"segments": "default"}
    for m, f in figs.items():
        name = f"perception.{names.get(m, m)}.{tag}"
        res[name] = result_row(f, None if m == "gmm_lof" else base, "" if m == "gmm_lof" else note)
    if cfg.detector_only:
        _bench_detectors(rec, cfg, res)
    # tracker alone, on the default detector's detections of the same frames
    from pipeline.perception.tracking import MultiTargetTracker

    per = Perception(dataclasses.replace(base_cfg, method="segments"), seed=cfg.seed)
    dets = [(per.step(fr.scans, fr.robot, fr.people, fr.t_s).detections, fr.t_s) for fr in rec.frames]
    tr_figs = {}
    for vf in ("kalman", "linear_weight"):
        trk = MultiTargetTracker(dataclasses.replace(base_cfg.tracker, velocity_filter=vf))
        rp = Replay(dets, lambda d, trk=trk: trk.step(d[0], d[1]), trk.reset)
        tr_figs[vf] = measure(rp, cfg, rp.before)
    res[f"perception.tracker.{tag}"] = result_row(tr_figs["kalman"], tr_figs["linear_weight"],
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
        res[f"perception.detect.{k}.2x{rec.beams}"] = result_row(
            f, None if k == "gmm_lof_cold" else base, "" if k == "gmm_lof_cold" else "LOF + GMM(15) cold, detector only")


def bench_planning(cfg: BenchConfig, res: Dict[str, Any]) -> None:
    from experiments.tooling import planning_cases as plc
    from pipeline.planning import PlannerConfig
    from pipeline.planning.planner import DSPlanner
    from pipeline.types import Obstacles, RobotState, Target

    mod = plc.modulation_cases(cfg.modulation_counts)
    for n in cfg.modulation_counts:
        ours = measure(mod[f"modulation/ours/n={n}"], cfg)
        base = measure(mod[f"modulation/baseline/n={n}"], cfg)
        res[f"planning.modulation.{n}"] = result_row(ours, base, "Alg. 2 + 3 as a Python loop over obstacles")
    refs = plc.reference_point_cases(cfg.overlap_counts, baseline=True)
    for n in cfg.overlap_counts:
        ours = measure(refs[f"reference_points/ours/n={n}"], cfg)
        slow = dataclasses.replace(cfg, warmup=1, min_repeats=3, budget_s=min(cfg.budget_s, 1.5))
        base = measure(refs[f"reference_points/baseline_exact/n={n}"], slow, repeats=max(3, cfg.repeats // 10))
        samp = measure(refs[f"reference_points/baseline/n={n}"], slow, repeats=max(3, cfg.repeats // 5))
        res[f"planning.reference_points.{n}"] = result_row(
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
        res[f"planning.planner_step.{n}"] = result_row(figs[0], figs[1], "DSPlanner with the loop modulation")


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
    out = timing_stats(ctl.wall[w:], ctl.cpu[w:])
    status = np.asarray(logd["status"])[w:]
    out["failures"] = int(np.count_nonzero(status != "ok"))
    out["build_s"] = build_s
    return out


def bench_control(cfg: BenchConfig, res: Dict[str, Any]) -> None:
    from experiments.tooling.control_cases import CASES
    from pipeline.control.config import ControlConfig

    # the thesis's implementation evaluates CasADi's in-memory functions: no generated C code
    base = {
        c: _control_figure(dataclasses.replace(CASES[f"thesis_baseline_{c}_N15"].config, codegen=False), cfg)
        for c in ("nmpc_velocity", "nmpc_position")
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
            extra = _first_build(conf) if c != "bounded_mpc" and n == 20 else {}
            res[f"control.{c}.N{n}"] = result_row(fig, base[c], notes[c], baseline_failures=base[c]["failures"],
                                                  **extra)
            log.info("control %s: %.3f ms", name, fig["median_ms"])
    for c in ("nmpc_velocity", "nmpc_position"):  # the real-time iteration, the converged solve
        if c in cfg.controllers and 20 in cfg.horizons:  # and the latter without generated code
            variants = {"rti": {"solver": "rti"}, "fatrop": {"solver": "fatrop"},
                        "in_memory": {"solver": "fatrop", "codegen": False}}
            for tag, kw in variants.items():
                fig = _control_figure(ControlConfig(controller=c, horizon=20, **kw), cfg)
                res[f"control.{c}.N20.{tag}"] = result_row(fig, base[c], notes[c],
                                                           baseline_failures=base[c]["failures"])


def _first_build(config) -> Dict[str, Any]:
    """``first_build_s``: generating and compiling the NLP's C code into an empty cache (what the
    first process on a machine pays; ``build_s`` of the row is a later process's cache hit)."""
    from pipeline.control.codegen import compiled_library
    from pipeline.control.factory import make_controller

    if not config.codegen or config.solver == "rti":
        return {}
    in_memory = make_controller(dataclasses.replace(config, codegen=False))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        lib = compiled_library(in_memory.problem.solver, Path(tmp))
        first = time.perf_counter() - t0
    return {"first_build_s": first if lib is not None else None}


def bench_step(rec, cfg: BenchConfig, res: Dict[str, Any]) -> None:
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

        rp = Replay(rec.frames, step, stack.reset)
        fig = measure(rp, cfg, rp.before)
        st = np.asarray(stages[cfg.warmup:], float)
        fig["perception_median_ms"], fig["planning_median_ms"], fig["control_median_ms"] = (
            float(v) for v in np.median(st, axis=0))
        figs.append(fig)
    name = "step.full" if rec.beams == 360 else f"step.full.2x{rec.beams}"
    res[name] = result_row(figs[0], figs[1], "thesis stack: K-means + loop modulation + IPOPT cold N = 15",
                        baseline_stages_median_ms={k: figs[1][f"{k}_median_ms"]
                                                   for k in ("perception", "planning", "control")})
    if rec.beams == 360:  # the same stack with the nMPC solved to convergence (fatrop)
        stack = make_stack(rec.scenario, cfg.seed, solver="fatrop")
        rp = Replay(rec.frames, lambda fr, stack=stack: stack.step(
            fr.scans, fr.robot, fr.people, fr.t_s)[0], stack.reset)
        res[name + ".fatrop"] = result_row(measure(rp, cfg, rp.before), figs[1],
                                        "thesis stack: K-means + loop modulation + IPOPT cold N = 15")
    if len(figs) > 2:  # informational: the thesis stack with its GMM + LOF perception instead
        res[name + ".vs_thesis_gmm_lof"] = result_row(
            figs[0], figs[2], "thesis stack with LOF + GMM(15) perception + loop modulation + IPOPT cold N = 15",
            baseline_stages_median_ms={k: figs[2][f"{k}_median_ms"] for k in ("perception", "planning", "control")})


def bench_sim(cfg: BenchConfig, res: Dict[str, Any], rates: Dict[str, Any], skipped: Dict[str, str]) -> None:
    import mujoco

    from experiments.bench_inputs import bench_scenario
    from sim.world import World

    for beams in cfg.beams:
        sc = bench_scenario(beams, cfg.crowd_people, cfg.scenario)
        world = World(sc.world_spec(), np.random.default_rng(cfg.seed))
        world.set_command(0.4, 0.2)
        world.advance()
        est = world.robot_estimate()
        res[f"sim.lidar_scan.2x{beams}"] = result_row(measure(lambda w=world, e=est: w.scans(e), cfg))
        if beams != cfg.beams[0]:
            continue
        m, d = world.model, world.data
        res[f"sim.physics_step.{cfg.crowd_people}peds"] = result_row(measure(lambda: mujoco.mj_step(m, d), cfg))
        res[f"sim.control_period.{cfg.crowd_people}peds"] = result_row(
            measure(world.advance, dataclasses.replace(cfg, repeats=max(cfg.min_repeats, cfg.repeats // 4))),
            physics_steps=sc.sim.physics.crowd_steps_per_control_step * sc.sim.physics.physics_steps_per_crowd_step)
        _bench_render(world, cfg, rates, skipped)


def _bench_render(world, cfg: BenchConfig, rates: Dict[str, Any], skipped: Dict[str, str]) -> None:
    key = "render.fps.640x480"
    try:
        from sim.render_config import RenderConfig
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


def bench_composite(cfg: BenchConfig, rates: Dict[str, Any], skipped: Dict[str, str]) -> None:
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


def closed_loop_rtf(cfg: BenchConfig, thesis: bool = False) -> Tuple[float, float]:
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
    with blas_threads(True):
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
    with blas_threads(True):
        closed_loop_rtf(dataclasses.replace(cfg, closed_loop_s=0.5))  # imports, caches: not profiled
        prof.enable()
        closed_loop_rtf(cfg)
        prof.disable()
    s = io.StringIO()
    pstats.Stats(prof, stream=s).sort_stats(sort).print_stats(top)
    return s.getvalue()
