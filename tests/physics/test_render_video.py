"""The episode video: streamed (memory flat in duration), as long as the simulated run at any fps,
offscreen buffer sized from the request, the robot visible and the HUD drawn in the demo's frames."""

import tomllib
import tracemalloc

import numpy as np
import pytest

from experiments.cli import DEMO_SCENARIO, main
from experiments.config import list_scenarios, parse_scenario
from experiments.map_view import COLORS, FrameState
from experiments.media import read_video
from experiments.runner import run_episode
from experiments.video import HUD_BOX, VideoComposer, panel_sizes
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


def _state(t_s: float, k: int) -> FrameState:
    x = 0.02 * k
    return FrameState(
        t_s=t_s, pose=np.array([x, 0.0, 0.1]), command=(0.4, 0.1), command_status="ok",
        perception_status="ok", peds=np.array([[x + 2.0, 0.5], [np.nan, np.nan]]),
        ped_radii=np.array([0.3, 0.3]), target_index=0, trail=np.zeros((0, 2)),
        scan_points=np.random.default_rng(k).normal(size=(300, 2)) + [x + 2.0, 0.5],
        horizon=np.column_stack([x + np.linspace(0, 1, 8), np.zeros(8), np.zeros(8)]),
        following_error_m=0.5, min_clearance_m=1.2,
    )


def _feed(composer: VideoComposer, seconds: float, dt: float = 0.05) -> None:
    for k in range(int(round(seconds / dt))):
        composer.step(None, _state(k * dt, k))


@pytest.mark.parametrize("fps", [4, 15, 20, 60])
def test_video_lasts_the_simulated_duration_at_any_fps(tmp_path, fps):
    cfg = RenderConfig(width=320, height=180, fps=fps, layout="map")
    comp = VideoComposer(None, cfg, tmp_path / "v.mp4", dt_s=0.05)
    _feed(comp, 1.5)
    path = comp.close()
    frames = read_video(path)
    assert len(frames) == comp.frames_written == int(np.ceil(1.5 * fps - 1e-9))
    assert abs(len(frames) / fps - 1.5) < 1.0 / fps
    # fewer samples than control steps: only the sampled steps are drawn
    assert comp.frames_rendered == min(30, len(frames))


def test_video_memory_does_not_grow_with_duration(tmp_path):
    peaks = {}
    for seconds in (2.0, 6.0):
        cfg = RenderConfig(width=320, height=180, fps=20, layout="map")
        tracemalloc.start()
        comp = VideoComposer(None, cfg, tmp_path / f"v{seconds}.mp4", dt_s=0.05)
        _feed(comp, seconds)
        comp.close()
        peaks[seconds] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    frame_bytes = 320 * 180 * 3
    # 80 more frames were written; keeping them would add 80 frames' worth of memory
    assert peaks[6.0] - peaks[2.0] < 8 * frame_bytes, peaks


def test_episode_video_duration_equals_simulated_duration_at_60_fps(tmp_path):
    data = tomllib.loads(list_scenarios()[DEMO_SCENARIO].read_text())
    data["duration_s"] = 1.0
    data["render"] = {"width": 320, "height": 180, "fps": 60, "layout": "map"}
    res = run_episode(parse_scenario(data, "demo"), seed=0, out_dir=tmp_path / "d", video=True, rerun=False)
    frames = read_video(res.video)
    assert len(frames) == 60  # 1 s at 60 fps (frames repeated between 20 Hz control steps)


def test_offscreen_buffer_is_sized_from_the_requested_resolution():
    _need_egl()
    world = World(WorldSpec(pedestrians=(PedestrianSpec(start=(2, 0)),)), np.random.default_rng(0))
    big = (1600, 1000)  # larger than the scene's default offscreen buffer (1280 × 960)
    r = Renderer(world.model, RenderConfig(camera="top"), size=big)
    frame = r.render(world.data)
    r.close()
    assert frame.shape == (1000, 1600, 3) and frame.std() > 5


@pytest.mark.parametrize("key,value,needle", [
    ("width", 5000, "[16, 4096]"), ("height", 721, "even"), ("layout", "'pip'", "composite"),
    ("camera", "'drone'", "high_chase"), ("occluder_alpha", 2.0, "[0, 1]"),
])
def test_bad_render_settings_are_rejected_at_load_time(tmp_path, capsys, key, value, needle):
    path = tmp_path / "bad.toml"
    path.write_text(f"name = 'x'\nduration_s = 0.2\n[goal]\nposition = [1.0, 0.0]\n[render]\n{key} = {value}\n")
    code = main(["run", str(path), "--out", str(tmp_path / "runs"), "--quiet", "--no-rerun", "--video"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert f"render.{key}" in err and needle in err, err
    assert not (tmp_path / "runs").exists() or not [p for p in (tmp_path / "runs").rglob("*") if p.is_file()]


def _near(frame: np.ndarray, rgb, tol: int = 40) -> np.ndarray:
    return np.all(np.abs(frame.astype(int) - np.asarray(rgb)) <= tol, axis=-1)


def test_demo_video_shows_the_robot_and_the_hud(tmp_path):
    """The whole 30 s demo (4 fps to keep it quick): the robot's parts project into the 3-D view
    with a clear line of sight in >= 95 % of frames, the map shows the robot's blue footprint at
    its centre in >= 95 % of decoded frames, and the HUD box is dark with changing bright text."""
    _need_egl()
    data = tomllib.loads(list_scenarios()[DEMO_SCENARIO].read_text())
    data.setdefault("render", {}).update({"width": 640, "height": 360, "fps": 4})
    sc = parse_scenario(data, "demo")
    res = run_episode(sc, seed=0, out_dir=tmp_path / "demo", video=True, rerun=False)
    frames = read_video(res.video)
    assert len(frames) == int(round(sc.duration_s * 4))
    meta = res.metrics["video"]
    assert meta["frames_rendered"] == len(frames)
    assert meta["robot_visible_fraction"] >= 0.95, meta
    (w3, h), (wm, _) = panel_sizes(sc.render)
    # The map is centred on the robot: its blue footprint fills most of a 0.35 m disc there
    # (the heading, horizon and following point are drawn over part of it).
    r_px = 0.35 * min(wm, h) / sc.render.map_span_m
    yy, xx = np.mgrid[0:h, 0:wm]
    disc = (xx - wm / 2) ** 2 + (yy - h / 2) ** 2 <= r_px ** 2
    robot_in_map = _near(frames[:, :, w3:][:, disc], COLORS["robot"]).mean(axis=1) > 0.25
    assert robot_in_map.mean() >= 0.95, robot_in_map.mean()
    x0, y0, x1, y1 = (int(HUD_BOX[0] * w3), int(HUD_BOX[1] * h), int(HUD_BOX[2] * w3), int(HUD_BOX[3] * h))
    hud = frames[:, y0:y1, x0:x1].astype(int)
    bright = (hud.min(axis=-1) > 180).mean(axis=(1, 2))
    assert np.all(bright > 0.01), bright.min()  # white text on every frame
    assert np.median(hud.mean(axis=(1, 2, 3))) < 80  # on a dark box
    assert np.abs(hud[0] - hud[-1]).mean() > 1.0  # the numbers change over the run
