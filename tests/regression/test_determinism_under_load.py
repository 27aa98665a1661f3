"""A seeded run gives the same metrics on an idle machine and with every core busy.

The deadline is judged on the modelled compute time (``pipeline.deadline_clock = "model"``, the
default), so machine load changes only the wall-clock fields.
"""

import json
import multiprocessing as mp
import os

from experiments.config import parse_scenario
from experiments.runner import run_episode

WALL_CLOCK_KEYS = {"compute", "realtime_factor", "wall_time_s"}

# The full default stack (LIDAR perception, DS planner, velocity nMPC) with noise and people.
SCENARIO = {
    "name": "determinism_under_load",
    "duration_s": 4.0,
    "robot": {"start": [0.0, 0.0, 0.0]},
    "goal": {"position": [5.0, 0.5]},
    "pedestrians": [{"start": [2.5, 1.8], "motion": "constant_velocity", "velocity": [0.0, -0.4]}],
    "obstacles": [{"shape": "ellipse", "center": [3.0, -0.9], "semi_axes": [0.3, 0.5]}],
    "sim": {"lidar": {"range_noise_std_m": 0.02},
            "noise": {"pose_std": [0.03, 0.03, 0.04], "input_frac": 0.05}},
    "pipeline": {"planning": {"attractor": "goal"}},
}


def _spin(stop):
    while not stop.is_set():
        sum(i * i for i in range(10_000))


def _metrics(tmp_path, tag):
    res = run_episode(parse_scenario(SCENARIO, "<test>"), seed=3, out_dir=tmp_path / tag, rerun=False)
    m = json.loads((res.out_dir / "metrics.json").read_text())
    return {k: v for k, v in m.items() if k not in WALL_CLOCK_KEYS}


def test_same_seed_gives_identical_metrics_while_every_core_is_loaded(tmp_path):
    quiet = _metrics(tmp_path, "quiet")
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    hogs = [ctx.Process(target=_spin, args=(stop,), daemon=True) for _ in range(2 * (os.cpu_count() or 2))]
    for h in hogs:
        h.start()
    try:
        loaded = _metrics(tmp_path, "loaded")
    finally:
        stop.set()
        for h in hogs:
            h.join(timeout=10)
            if h.is_alive():
                h.kill()
    assert loaded == quiet
    assert quiet["command_status"].get("ok", 0) > 0  # the nMPC really drove
