"""A video the project writes is read back by mediapy.read_video with every frame, close to the render."""

import numpy as np
import pytest

from experiments.media import read_video, write_video
from sim.config import RenderConfig, WorldSpec
from sim.pedestrians import PedestrianSpec
from sim.render import Renderer, RenderUnavailable, check_egl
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
