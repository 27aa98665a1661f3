"""Offscreen EGL rendering and the demo's outputs (metrics.json, recording.rrd, video.mp4)."""

import json
import shutil
import subprocess
import tomllib

import numpy as np
import pytest

from experiments.cli import DEMO_SCENARIO
from experiments.config import list_scenarios, parse_scenario
from experiments.runner import run_episode
from sim.config import WorldSpec
from sim.pedestrians import PedestrianSpec
from sim.render import Renderer, RenderUnavailable, check_egl
from sim.render_config import RenderConfig
from sim.world import World


def _need_egl():
    try:
        check_egl()
    except RenderUnavailable as exc:
        pytest.skip(str(exc))


def test_offscreen_render_gives_a_nonblank_frame():
    _need_egl()
    world = World(WorldSpec(pedestrians=(PedestrianSpec(start=(2, 0)),)), np.random.default_rng(0))
    r = Renderer(world.model, RenderConfig(width=160, height=120, camera="top"))
    frame = r.render(world.data, points=np.array([[1.0, 0.0], [1.5, 0.5]]))
    r.close()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 5


def test_demo_writes_metrics_recording_and_video(tmp_path):
    _need_egl()
    data = tomllib.loads(list_scenarios()[DEMO_SCENARIO].read_text())
    data["duration_s"] = 2.0
    data["render"] = {"width": 160, "height": 120, "camera": "top"}
    sc = parse_scenario(data, "demo")
    res = run_episode(sc, seed=0, out_dir=tmp_path / "demo", video=True, rerun=True)
    for name in ("metrics.json", "trajectory.npz", "recording.rrd", "video.mp4"):
        assert (res.out_dir / name).stat().st_size > 0, name
    m = json.loads((res.out_dir / "metrics.json").read_text())
    assert m["steps"] == 40 and m["scenario"] == DEMO_SCENARIO
    rerun = shutil.which("rerun")
    if rerun:
        r = subprocess.run([rerun, "rrd", "verify", str(res.out_dir / "recording.rrd")],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
