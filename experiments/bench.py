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

The closed loop against the simulator's own floor (``closed_loop.floor_ratio.20peds``, the crowd
models, the people detector and the perception scorer beside the physics sub-steps) and the
learning environment's throughput (``env.steps_per_s.*``): :mod:`experiments.bench_loop`.
How fast a command answers (``cli.startup.ratio``, CPU time of ``qolo config`` over that of
``import numpy, mujoco``): :mod:`experiments.bench_startup`.

Machine noise: the figures are wall-clock on whatever the machine is doing; the environment
block records the load average before and after the run.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from pathlib import Path
from typing import Any, Dict

from experiments.bench_baseline import make_stack, thesis_stack_config
from experiments.bench_loop import bench_closed_loop_floor, bench_env_throughput
from experiments.bench_report import (
    RESULT_KEYS,
    check_finite,
    format_table,
    goal_report,
    to_markdown,
)
from experiments.bench_stages import (
    bench_composite,
    bench_control,
    bench_perception,
    bench_planning,
    bench_sim,
    bench_step,
    closed_loop_breakdown,
    closed_loop_rtf,
    profile_closed_loop,
    profile_full_step,
)
from experiments.bench_startup import bench_cli_startup
from experiments.bench_timing import BenchConfig, blas_threads, environment, measure
from experiments.io import atomic_write_text, dumps_json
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
    "RESULT_KEYS",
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
    "sim.floor.20peds",
    "closed_loop.period.20peds",
    "closed_loop.period.20peds.simple",
    "crowd.social_force.20peds",
    "crowd.orca.20peds",
    "sim.people_detector.20peds",
    "evaluation.perception_scorer.20peds",
)
REQUIRED_RATES = ("closed_loop.realtime_factor.20peds", "render.fps.640x480",
                  "closed_loop.floor_ratio.20peds", "closed_loop.floor_ratio.20peds.simple",
                  "env.steps_per_s.ground_truth", "env.steps_per_s.full", "cli.startup.ratio",
                  "crowd.kernels.first_call_s")


# -------------------------------------------------------------------------------------- the run
def run_bench(cfg: BenchConfig = BenchConfig()) -> Dict[str, Any]:
    """Run every figure of ``cfg`` and return the JSON-ready result document."""
    from experiments.bench_inputs import record_frames

    t_start = time.perf_counter()
    env = environment(cfg)
    results: Dict[str, Any] = {}
    rates: Dict[str, Any] = {}
    skipped: Dict[str, str] = {}
    bench_cli_startup(cfg, rates)  # fresh interpreters: outside the pinned thread pools
    with blas_threads(cfg.single_thread) as lim:
        if lim is not None:
            from threadpoolctl import threadpool_info

            env["thread_pools_pinned"] = [{"api": p.get("user_api"), "num_threads": p.get("num_threads")}
                                          for p in threadpool_info()]
        recs = {}
        for beams in cfg.beams:
            recs[beams] = record_frames(beams, cfg.n_people, cfg.capture_s, cfg.seed, cfg.scenario)
        for beams, rec in recs.items():
            bench_perception(rec, cfg, results)
            bench_step(rec, cfg, results)
        bench_planning(cfg, results)
        bench_control(cfg, results)
        bench_sim(cfg, results, rates, skipped)
        bench_closed_loop_floor(cfg, results, rates)
        bench_env_throughput(cfg, rates, skipped)
        bench_composite(cfg, rates, skipped)
        key = f"closed_loop.realtime_factor.{cfg.crowd_people}peds"
        rates[key], rates[key + ".cpu"] = closed_loop_rtf(cfg)
        if cfg.closed_loop_thesis:
            rates[key + ".thesis_stack"], rates[key + ".thesis_stack.cpu"] = closed_loop_rtf(cfg, True)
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


def run_bench_cli(args) -> int:
    """``qolo bench [--quick] [--json OUT] [--markdown OUT]``: run, print the table, write files."""
    cfg = BenchConfig.quick_config() if getattr(args, "quick", False) else BenchConfig.full()
    doc = run_bench(cfg)
    text = dumps_json(doc, sort_keys=False)
    if getattr(args, "json", None):
        p = Path(args.json)
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, text + "\n")  # never through a link
    if getattr(args, "markdown", None):
        p = Path(args.markdown)
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, to_markdown(doc))
    print(format_table(doc))
    bad = check_finite(doc)
    if bad:
        print("qolo bench: non-finite figures: " + ", ".join(bad), file=sys.stderr)
        return 1
    return 0
