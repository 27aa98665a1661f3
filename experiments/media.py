"""Video files: mediapy over the ffmpeg that the locked imageio-ffmpeg wheel ships."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

import numpy as np

__all__ = ["ffmpeg_exe", "read_video", "write_video"]


def ffmpeg_exe() -> str:
    """The ffmpeg binary inside imageio-ffmpeg (pinned < 0.7 in pyproject: its ffmpeg 7.0 still
    takes the ``-vsync`` option that mediapy passes; 0.7+ ships one that rejects it)."""
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def _mediapy():
    import mediapy

    mediapy.set_ffmpeg(ffmpeg_exe())
    return mediapy


def write_video(path: Path, frames: Iterable[np.ndarray], fps: int) -> Path:
    """Encode ``frames`` (H×W×3 uint8) as H.264 to ``path``, atomically (temporary name, rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    _mediapy().write_video(str(tmp), list(frames), fps=fps)
    os.replace(tmp, path)
    return path


def read_video(path: Path) -> np.ndarray:
    """All frames of a video (T×H×W×3 uint8), read with ``mediapy.read_video``."""
    return np.asarray(_mediapy().read_video(str(path)))
