"""A video the project writes is read back by mediapy.read_video with every frame, close to the render."""

import numpy as np
import pytest

from experiments.media import read_video, write_video
from sim.config import WorldSpec
from sim.pedestrians import PedestrianSpec
from sim.render import Renderer, RenderUnavailable, check_egl
from sim.render_config import RenderConfig
from sim.world import World


def test_written_video_reads_back_with_all_frames_matching_the_render(tmp_path):
    try:
        check_egl()
    except RenderUnavailable as exc:
        pytest.skip(str(exc))
    world = World(WorldSpec(pedestrians=(PedestrianSpec(start=(2.0, 0.5)),)), np.random.default_rng(0))
    renderer = Renderer(world.model, RenderConfig(width=160, height=128, camera="top"))
    frames = []
    for _ in range(12):
        world.set_command(0.6, 0.4)
        world.advance()
        frames.append(renderer.render(world.data).copy())
    renderer.close()
    path = write_video(tmp_path / "video.mp4", frames, fps=20)

    back = read_video(path)
    assert back.shape == (12, 128, 160, 3) and back.dtype == np.uint8
    for original, decoded in zip(frames, back):
        err = np.abs(original.astype(float) - decoded.astype(float))
        psnr = 10 * np.log10(255.0**2 / max(np.mean(err**2), 1e-12))
        assert psnr > 30.0, psnr  # H.264 at mediapy's default quality, not a different picture
    assert not list(tmp_path.glob(".*tmp*"))  # written under a temporary name, then renamed


def test_plain_mediapy_reads_our_video_without_a_system_ffmpeg(tmp_path):
    """As a user calls it after `make install`: `import mediapy; mediapy.read_video(...)` in the
    project's interpreter, nothing of ours imported, no ffmpeg on PATH (the venv's .pth appends
    the bin folder where `make install` linked imageio-ffmpeg's binary)."""
    import os
    import shutil
    import subprocess
    import sys

    frames = [np.full((32, 48, 3), 20 * k, np.uint8) for k in range(6)]
    path = write_video(tmp_path / "video.mp4", frames, fps=10)
    venv_bin = os.path.dirname(sys.executable)
    # PATH without any folder that holds an ffmpeg, the venv's own included
    path_dirs = [d for d in os.environ.get("PATH", "").split(os.pathsep)
                 if d and os.path.realpath(d) != os.path.realpath(venv_bin)
                 and shutil.which("ffmpeg", path=d) is None]
    env = {**os.environ, "PATH": os.pathsep.join(path_dirs)}
    code = "import sys, mediapy; v = mediapy.read_video(sys.argv[1]); print(v.shape)"
    r = subprocess.run([sys.executable, "-c", code, str(path)], env=env, capture_output=True,
                       text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "(6, 32, 48, 3)"
