"""Video files: mediapy over the ffmpeg that the locked imageio-ffmpeg wheel ships, streamed.

``expose_ffmpeg()`` (run by ``make install``) lets a plain ``mediapy.read_video`` find that
ffmpeg too, on a machine with no system ffmpeg: it links it as ``<venv>/bin/ffmpeg`` and adds
a ``.pth`` file that appends ``<venv>/bin`` to ``PATH`` at start-up (a system ffmpeg, when there
is one, still comes first).  Configuring mediapy when this module is imported would not do: a
user's script that reads a video imports mediapy alone, and importing mediapy here costs every
run the import of matplotlib.pyplot.
"""

from __future__ import annotations

import os
import sys
import sysconfig
from pathlib import Path
from typing import Iterable, Optional, Tuple

import numpy as np

__all__ = ["ffmpeg_exe", "read_video", "write_video", "VideoStream", "expose_ffmpeg", "PTH_NAME"]

PTH_NAME = "qolo_ffmpeg.pth"


def ffmpeg_exe() -> str:
    """The ffmpeg binary inside imageio-ffmpeg (pinned < 0.7 in pyproject: its ffmpeg 7.0 still
    takes the ``-vsync`` option that mediapy passes; 0.7+ ships one that rejects it)."""
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def expose_ffmpeg(bin_dir: Optional[Path] = None, site_dir: Optional[Path] = None) -> Path:
    """Link ``ffmpeg_exe()`` as ``bin_dir/ffmpeg`` (default: this interpreter's ``bin``) and write
    ``site_dir/qolo_ffmpeg.pth`` (default: its site-packages) appending ``bin_dir`` to ``PATH``
    in every interpreter of the environment; returns the link."""
    bin_dir = Path(bin_dir) if bin_dir is not None else Path(sys.executable).parent
    site_dir = Path(site_dir) if site_dir is not None else Path(sysconfig.get_paths()["purelib"])
    link = bin_dir / "ffmpeg"
    tmp = bin_dir / ".ffmpeg.tmp"
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(ffmpeg_exe())
    os.replace(tmp, link)
    # One line, run by the site module at start-up (a .pth line that begins with "import").
    line = ("import os; os.environ['PATH'] = os.pathsep.join(dict.fromkeys("
            f"[p for p in os.environ.get('PATH', '').split(os.pathsep) if p] + [{str(bin_dir)!r}]))\n")
    from experiments.io import atomic_write_text

    atomic_write_text(site_dir / PTH_NAME, line)
    return link


def _mediapy():
    import mediapy

    mediapy.set_ffmpeg(ffmpeg_exe())
    return mediapy


class VideoStream:
    """An H.264 file written frame by frame: each frame goes to the ffmpeg pipe as it is added,
    so memory does not grow with the video's length.  Written under a temporary name and renamed
    on ``close()``; ``abort()`` (or an exception inside ``with``) removes the partial file.

    ``crf`` None keeps mediapy's default quality; ``preset`` is x264's speed/size trade-off."""

    def __init__(self, path: Path, shape: Tuple[int, int], fps: float,
                 crf: Optional[int] = None, preset: Optional[str] = None) -> None:
        self.path = Path(path)
        self.shape = (int(shape[0]), int(shape[1]))
        self.fps = float(fps)
        self.frames_written = 0
        self._tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        args = ["-preset", preset] if preset else []
        self._writer = _mediapy().VideoWriter(str(self._tmp), self.shape, fps=self.fps, crf=crf,
                                              ffmpeg_args=args)
        self._writer.__enter__()
        self._open = True

    def add(self, frame: np.ndarray, repeat: int = 1) -> None:
        """Append ``frame`` (H×W×3 uint8) ``repeat`` times."""
        if frame.shape[:2] != self.shape:
            raise ValueError(f"frame of shape {frame.shape[:2]}, the stream is {self.shape}")
        for _ in range(int(repeat)):
            self._writer.add_image(frame)
            self.frames_written += 1

    def close(self) -> Optional[Path]:
        """Finish the file and rename it into place (None when no frame was written)."""
        if not self._open:
            return self.path if self.path.exists() else None
        self._open = False
        self._writer.__exit__(None, None, None)
        if self.frames_written == 0:
            self._tmp.unlink(missing_ok=True)
            return None
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Stop the encoder and remove the partial file."""
        if self._open:
            self._open = False
            try:
                self._writer.__exit__(None, None, None)
            finally:
                self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> VideoStream:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_video(path: Path, frames: Iterable[np.ndarray], fps: int) -> Path:
    """Encode ``frames`` (H×W×3 uint8) as H.264 to ``path`` through a ``VideoStream``
    (atomically: temporary name, rename)."""
    stream: Optional[VideoStream] = None
    try:
        for frame in frames:
            if stream is None:
                stream = VideoStream(path, frame.shape[:2], fps)
            stream.add(frame)
    except BaseException:
        if stream is not None:
            stream.abort()
        raise
    if stream is None:
        raise ValueError("write_video: no frames")
    stream.close()
    return Path(path)


def read_video(path: Path) -> np.ndarray:
    """All frames of a video (T×H×W×3 uint8), read with ``mediapy.read_video``."""
    return np.asarray(_mediapy().read_video(str(path)))
