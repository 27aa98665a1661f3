"""The rerun recording: a default blueprint, static scene geometry logged once, per-step data in
columns (chunk count within 10× of rerun's own lower bound); the map north up like the video's,
the 3-D view opening on Qolo, distinct colours for the series of a panel."""

import dataclasses
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from experiments.config import list_scenarios, parse_scenario
from experiments.map_view import FrameState, MapView
from experiments.runner import run_episode


def _rerun_cli() -> str:
    beside = Path(sys.executable).with_name("rerun")  # the CLI that rerun-sdk installs in the venv
    exe = str(beside) if beside.exists() else shutil.which("rerun")
    if exe is None:
        pytest.skip("the rerun CLI (rerun-sdk) is not on PATH")
    return exe


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """3 s of the static-ellipses scenario (walls of the map: three ellipses)."""
    data = tomllib.loads(list_scenarios()["thesis_ch6_static_ellipses"].read_text())
    data["duration_s"] = 3.0
    out = tmp_path_factory.mktemp("rec")
    res = run_episode(parse_scenario(data, "ellipses"), seed=0, out_dir=out, video=False, rerun=True)
    return res.recording


def _stats(path) -> str:
    r = subprocess.run([_rerun_cli(), "rrd", "stats", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_recording_chunks_are_within_ten_times_the_lower_bound(recording):
    out = _stats(recording)
    bounds = [int(b) for b in re.findall(r"theoretical lower bound:\s*(\d+)", out)]
    effective = [int(e) for e in re.findall(r"effective:\s*(\d+)", out)]
    assert bounds and len(bounds) == len(effective), out
    for lb, eff in zip(bounds, effective):
        assert eff <= 10 * lb, (eff, lb)


def test_recording_carries_a_blueprint_and_the_static_scene(recording):
    out = _stats(recording)
    entities = dict(re.findall(r"^(/\S+): (\d+)$", out, flags=re.M))
    assert "/viewport" in entities  # the blueprint's root container
    views = [e for e in entities if re.fullmatch(r"/view/[0-9a-f-]+", e)]
    assert len(views) == 6, views  # map, 3-D, three time series, event log
    for static in ("/world/static/obstacles", "/map/world/static/walls", "/world/robot/body"):
        assert entities.get(static) == "1", (static, entities.get(static))
    for series in ("/commands/v", "/errors/min_clearance_m", "/timing/planning_ms", "/map/world/scan",
                   "/world/pedestrians", "/map/world/horizon"):
        assert series in entities, series
    r = subprocess.run([_rerun_cli(), "rrd", "verify", str(recording)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr


# ------------------------------------------------------------------ what the views show
def _chunks(path, store=None):
    """{(entity, static): {column: values of the first row}} of an .rrd (rerun's own reader)."""
    from rerun.chunk import RrdReader

    out = {}
    for ch in RrdReader(str(path)).stream(store=store):
        rb = ch.to_record_batch()
        cols = {n: rb.column(n)[0].as_py() for n in rb.schema.names
                if ":" in n and rb.num_rows and not n.startswith("rerun.")}
        out.setdefault((str(ch.entity_path), bool(ch.is_static)), {}).update(cols)
    return out


POSE = np.array([2.0, 1.0, 0.3])
NORTH = np.array([[2.0, 3.0]])  # a pedestrian 2 m north of the robot


@pytest.fixture(scope="module")
def probe_recording(tmp_path_factory):
    from experiments.recording import Recorder

    path = tmp_path_factory.mktemp("probe") / "probe.rrd"
    rec = Recorder(path, "probe", "probe-0", start_pose=tuple(POSE))
    state = FrameState(t_s=0.0, pose=POSE, command=(0.5, 0.1), command_status="ok",
                       perception_status="ok", peds=NORTH, ped_radii=np.array([0.25]),
                       target_index=-1, trail=np.zeros((0, 2)), following_error_m=1.0,
                       min_clearance_m=0.5)
    rec.log_step(state, {"perception": 1.0, "planning": 2.0, "control": 3.0, "step": 6.0})
    rec.close()
    return path


def test_a_pedestrian_north_of_the_robot_is_drawn_above_it_in_rerun_and_video(probe_recording):
    from experiments.blueprint import MAP_ROOT, MAP_WORLD

    ch = _chunks(probe_recording)
    scale = np.asarray(ch[(f"/{MAP_WORLD}", True)]["Transform3D:scale"], float).reshape(-1, 3)[0]
    ped = np.asarray(ch[(f"/{MAP_WORLD}/pedestrians", False)]["Points2D:positions"][0], float)
    robot = np.asarray(ch[(f"/{MAP_WORLD}/robot/heading", False)]["Arrows2D:origins"][0], float)
    assert np.allclose(ped, NORTH[0]) and np.allclose(robot, POSE[:2])  # logged in the world frame
    # rerun's 2-D view draws its origin's frame (MAP_ROOT) with y growing downwards on screen:
    # the row of a point is its y there, after MAP_WORLD's transform (a scale, no rotation).
    assert MAP_WORLD.startswith(MAP_ROOT + "/")
    rows = {"ped": scale[1] * ped[1], "robot": scale[1] * robot[1]}
    assert rows["ped"] < rows["robot"], rows  # above
    assert scale[0] > 0  # east stays right
    # The video's map, rasterised: the pedestrian's pixels are above the robot's centre.
    mv = MapView(400, 400, 8.0)
    state = FrameState(t_s=0.0, pose=POSE, command=(0.0, 0.0), command_status="ok",
                       perception_status="ok", peds=NORTH, ped_radii=np.array([0.25]),
                       target_index=-1, trail=np.zeros((0, 2)))
    alone = dataclasses.replace(state, peds=np.full((1, 2), np.nan))  # the same map, nobody in it
    drawn = np.any(mv.draw(state) != mv.draw(alone), axis=-1)  # the pedestrian's pixels
    ys, xs = np.nonzero(drawn)
    col, row = mv.robot_pixel(state)
    assert len(ys) > 50, len(ys)
    assert abs(ys.mean() - (row - 2.0 * mv.scale)) < 2 and abs(xs.mean() - col) < 2  # 2 m above


def test_the_3d_view_opens_on_qolo_and_follows_it(probe_recording):
    from rerun.chunk import RrdReader

    from experiments.blueprint import EYE_BACK_M, ROBOT_ENTITY

    bp = RrdReader(str(probe_recording)).blueprints()[0]
    eye = next(cols for (entity, _), cols in _chunks(probe_recording, bp).items()
               if entity.endswith("/EyeControls3D"))
    target = np.asarray(eye["EyeControls3D:look_target"][0], float)
    position = np.asarray(eye["EyeControls3D:position"][0], float)
    assert np.allclose(target[:2], POSE[:2])
    assert eye["EyeControls3D:tracking_entity"][0] == ROBOT_ENTITY
    assert 2.0 < np.linalg.norm(position - target) < 8.0  # a few metres: Qolo fills the view
    behind = POSE[:2] - position[:2]
    assert np.dot(behind / np.linalg.norm(behind), [np.cos(POSE[2]), np.sin(POSE[2])]) > 0.99
    assert np.isclose(np.linalg.norm(behind), EYE_BACK_M)


def test_the_series_of_each_panel_have_distinct_colours(probe_recording):
    ch = _chunks(probe_recording)
    styled = {e: c for (e, static), c in ch.items() if static and "SeriesLines:colors" in c}
    panels = {}
    for entity, cols in styled.items():
        rgba = int(cols["SeriesLines:colors"][0])
        panels.setdefault(entity.split("/")[1], []).append(
            np.array([(rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255], float))
    assert sorted(panels) == ["commands", "errors", "timing"]
    assert len(panels["commands"]) == 2 and len(panels["timing"]) == 4
    for name, colours in panels.items():
        for i in range(len(colours)):
            for j in range(i):
                assert np.linalg.norm(colours[i] - colours[j]) > 60, (name, colours[i], colours[j])
