"""Physics-in-the-loop regressions: thesis and crowd scenarios in closed loop, with thresholds.

Each scenario runs on the seeds ``SEEDS`` through the whole stack in MuJoCo (the seed moves the
LIDAR noise, the K-means initialisation of the clustering and the crowds; the ch. 6 scenarios,
with ground-truth perception and no noise, give the same run on every seed and run on one).
Safety holds on every seed (no contact, no solver failure, the goal reached); the following
errors and the time to the goal are gated on their mean over the seeds, the jerk on its maximum.  The thresholds are the
measured values (in the comment beside each: mean over the seeds, and the per-seed range) with a
margin.  The controllers' 50 ms wall-clock deadline is lifted here so that a loaded CI machine
cannot change the trajectory; deadline misses are wall-clock timing, which belongs to
`qolo bench`, so they are not asserted (a shared machine made 10-35 % of the steps miss 50 ms).

The ch. 8 obstacle entries of §8.1 Tests 1, 3, 4, 5 are asserted over seeds in
test_thesis_ch8.py; here the same scenarios only keep their following and contact thresholds.
"""

import tomllib

import numpy as np
import pytest

from experiments.config import list_scenarios, parse_scenario
from experiments.runner import run_episode

# scenario: max collisions (every seed), max mean following error and p95 error (mean over the
# seeds), max |jerk| (every seed), goal by [s] (mean over the seeds), seeds when not SEEDS
CASES = {
    # measured: goal 21.5 s, jerk 16.3, 0 collisions (the same run on seeds 0-2)
    "thesis_ch6_static_ellipses": dict(collisions=0, jerk=30.0, goal_by_s=24.0, seeds=(0,)),
    # measured: mean 0.37, p95 1.58, jerk 28.5 (the same run on seeds 0-2)
    "thesis_ch6_moving_target": dict(collisions=0, mean=0.6, p95=2.0, jerk=45.0, seeds=(0,)),
    # measured (seeds 0-2): Test 1 mean 1.39-1.41, p95 2.27-2.29; Test 2 mean 0.69-1.11 (0.85),
    # p95 1.34-1.67 (1.45); Test 3 mean 1.49-1.98 (1.81), p95 2.41-2.72 (2.60); Test 4 mean
    # 1.27-1.28, p95 1.99; Test 5 mean 1.25-1.29, p95 2.02-2.08; jerk 35-60 (60 = a ±1.5 m/s²
    # reversal in a step)
    # Tests 1, 3, 4, 5 trail the target (the DS capped at its top speed, Eq. 8.3): in the band on
    # 0.10, 0.0, 0.11, 0.15 of the steps (seed 0), below metrics.min_band_share, so not a success
    "thesis_ch8_sim_target_test1": dict(collisions=0, mean=1.8, p95=2.8, jerk=61.0, trails=True),
    "thesis_ch8_sim_target_test2": dict(collisions=0, mean=1.3, p95=1.9, jerk=61.0),
    "thesis_ch8_sim_target_test3": dict(collisions=0, mean=2.0, p95=2.9, jerk=61.0, trails=True),
    "thesis_ch8_sim_target_test4": dict(collisions=0, mean=1.7, p95=2.6, jerk=61.0, trails=True),
    "thesis_ch8_sim_target_test5": dict(collisions=0, mean=1.7, p95=2.6, jerk=61.0, trails=True),
    # measured: Test 1 mean 1.18-1.19, p95 1.97, jerk 30-55 (seeds 0, 1); Test 2 (seed 0) 1.15, 1.97
    "thesis_ch8_detected_target_test1": dict(collisions=0, mean=1.6, p95=2.5, jerk=61.0),
    "thesis_ch8_detected_target_test2": dict(collisions=0, mean=1.6, p95=2.5, jerk=61.0),
    # measured: goal 31.9-33.3 s (mean 32.5), jerk 15-28
    "crowd_corridor": dict(collisions=0, jerk=61.0, goal_by_s=40.0),
    # with the footprint speed governor the scenario turns on (without it seed 1 made 2 contacts,
    # both at fault: the robot drove into a crosser)
    "crowd_density_0.15": dict(collisions=0, jerk=61.0, goal_by_s=30.0),
    # measured (starting facing the target): mean 0.43-0.48, p95 1.78-1.79, jerk 60,
    # min clearance 0.19-1.13 m
    "demo_crowd_follow": dict(collisions=0, mean=0.8, p95=2.4, jerk=61.0),
}


SEEDS = (0, 1, 2)


def _run(name, seed, tmp_path):
    data = tomllib.loads(list_scenarios()[name].read_text())
    data.setdefault("pipeline", {})["deadline_ms"] = 1.0e4  # 10 s: valid as a solver time limit too
    sc = parse_scenario(data, name)
    return run_episode(sc, seed=seed, out_dir=tmp_path / f"{name}-{seed}", rerun=False).metrics


@pytest.mark.parametrize("name", sorted(CASES))
def test_scenario_meets_its_regression_thresholds_over_seeds(name, tmp_path):
    lim = CASES[name]
    seeds = lim.get("seeds", SEEDS)
    runs = [_run(name, seed, tmp_path) for seed in seeds]
    for seed, m in zip(seeds, runs):  # safety: on every seed
        assert m["collisions"] <= lim["collisions"], (seed, m["collisions"])
        assert m["solver_failures"] == 0, (seed, m["command_status"])
        if "goal_by_s" in lim:
            assert m["goal"]["reached"], (seed, m["goal"])
        if lim["collisions"] == 0 and not lim.get("trails"):
            assert m["success"], (seed, m["target"]["band_share"])
    assert max(m["motion"]["max_jerk"] for m in runs) <= lim["jerk"]
    if "mean" in lim:
        mean_error = np.mean([m["target"]["mean_error_m"] for m in runs])
        p95_error = np.mean([m["target"]["p95_error_m"] for m in runs])
        assert mean_error <= lim["mean"], [m["target"]["mean_error_m"] for m in runs]
        assert p95_error <= lim["p95"], [m["target"]["p95_error_m"] for m in runs]
    if "goal_by_s" in lim:
        goal_s = np.mean([m["goal"]["time_to_goal_s"] for m in runs])
        assert goal_s <= lim["goal_by_s"], [m["goal"]["time_to_goal_s"] for m in runs]
