"""The episode video: a 3-D view and the top-down map side by side with a HUD, streamed to the
encoder as frames are rendered, sampled every 1/fps s of simulated time."""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import numpy as np
from PIL import Image, ImageDraw

from experiments.map_view import FrameState, MapView, font
from experiments.media import VideoStream
from sim.render_config import RenderConfig

__all__ = ["VideoComposer", "frame_state", "panel_sizes", "open_video", "HUD_BOX"]

log = logging.getLogger(__name__)

HUD_BOX = (0.0, 0.0, 0.66, 0.25)  # HUD rectangle as fractions of the 3-D panel (x0, y0, x1, y1)


def panel_sizes(config: RenderConfig) -> Tuple[Optional[Tuple[int, int]], Optional[Tuple[int, int]]]:
    """(width, height) of the 3-D panel and of the map panel (None when the layout has none)."""
    w, h = config.width, config.height
    if config.layout == "3d":
        return (w, h), None
    if config.layout == "map":
        return None, (w, h)
    w3 = (w // 2) & ~1
    return (w3, h), (w - w3, h)


def frame_state(t_s: float, pose: np.ndarray, cmd: Any, info: Dict[str, Any], peds: Any,
                metrics: Any, goal: Optional[np.ndarray]) -> FrameState:
    """The ``FrameState`` of one control step from the runner's objects (command, the policy's
    info dict, pedestrian truth, the metrics recorder's latest following error and clearances)."""
    tracks = info.get("tracks")
    has_tracks = tracks is not None and len(tracks) > 0
    clear = [v for v in (metrics.ped_clear[-1] if metrics.ped_clear else np.inf,
                         metrics.obs_clear[-1] if metrics.obs_clear else np.inf) if np.isfinite(v)]
    return FrameState(
        t_s=float(t_s), pose=np.asarray(pose, float), command=(float(cmd.v_mps), float(cmd.omega_radps)),
        command_status=cmd.status.value, perception_status=str(info.get("perception_status", "ok")),
        peds=peds.positions, ped_radii=peds.radii, target_index=int(peds.target_index),
        trail=np.zeros((0, 2)), scan_points=info.get("scan_points"),
        track_centers=tracks.center if has_tracks else None,
        track_radii=tracks.radius_m if has_tracks else None,
        track_ids=tracks.track_id if has_tracks else None,
        enlarged=info.get("obstacle_circles"), field_points=info.get("field_points"),
        field_vectors=info.get("field_vectors"), horizon=cmd.horizon_states,
        target_estimate=info.get("target_position"), following_point=info.get("attractor"),
        goal=goal,
        following_error_m=metrics.follow_err[-1] if metrics.follow_err else None,
        min_clearance_m=min(clear) if clear else None,
    )


class VideoComposer:
    """Renders and encodes the episode video as it runs (memory does not grow with duration).

    ``step(data, state)`` is called once per control step of length ``dt_s``; it writes every
    frame whose sample time j/fps falls in [t, t + dt) — rendering once and repeating the frame
    when fps exceeds the control rate, skipping the render when no sample falls in the step —
    so the video lasts exactly as long as the simulated run.
    """

    def __init__(self, model: Any, config: RenderConfig, path: Path, dt_s: float,
                 obstacles=()) -> None:
        self.config = config
        self.dt_s = float(dt_s)
        size3d, sizemap = panel_sizes(config)
        self.renderer = None
        # A two-stage pipeline beside the simulation: one thread owns the GL context and draws the
        # 3-D panel (MuJoCo's rendering releases the GIL), a second one draws the map and the HUD
        # and feeds the encoder, so frame k is composed while frame k + 1 is drawn.  At most one
        # frame in each stage: memory stays bounded.
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="qolo-video")
        self._post = ThreadPoolExecutor(max_workers=1, thread_name_prefix="qolo-video-compose")
        self._pending: Optional[Future] = None
        self._post_pending: Optional[Future] = None
        if size3d is not None:
            from sim.render import Renderer

            try:
                self.renderer = self._pool.submit(Renderer, model, config, size3d).result()
            except BaseException:
                self._pool.shutdown()
                self._post.shutdown()
                raise
        self.map = MapView(*sizemap, config.map_span_m, obstacles) if sizemap else None
        self._size3d = size3d
        self._trail: deque = deque(maxlen=max(2, int(round(config.trail_s / self.dt_s)) + 1))
        self._field: Tuple[Optional[np.ndarray], Optional[np.ndarray]] = (None, None)
        self._next = 0  # index of the next frame sample
        self.frames_rendered = 0
        self.frames_robot_visible = 0  # rendered 3-D frames whose Visibility says visible
        fs = max(10, config.height // 36)
        self._font = font(fs, mono=True)
        self._font_big = font(int(fs * 1.35), mono=True)
        self.stream = VideoStream(path, (config.height, config.width), config.fps,
                                  crf=config.quality_crf, preset=config.encoder_preset)
        self.last_frame: Optional[np.ndarray] = None

    @property
    def frames_written(self) -> int:
        return self.stream.frames_written

    def _due(self, t_s: float) -> int:
        fps = self.config.fps
        end = math.ceil((t_s + self.dt_s) * fps - 1e-6)  # samples j/fps < t + dt
        return max(0, end - self._next)

    def track(self, state: FrameState) -> None:
        """Keep ``state``'s position for the trail and its DS field (computed every few steps:
        the map shows the latest); once per control step, whether a frame is due or not."""
        self._trail.append(np.asarray(state.pose[:2], float))
        if state.field_points is not None and state.field_vectors is not None:
            self._field = (state.field_points, state.field_vectors)

    def shown(self, state: FrameState) -> FrameState:
        """``state`` as a frame shows it: with the trail and the latest DS field."""
        return dataclasses.replace(state, trail=np.asarray(self._trail), field_points=self._field[0],
                                   field_vectors=self._field[1])

    def step(self, data: Any, state: FrameState) -> None:
        self.track(state)
        n = self._due(state.t_s)
        if n == 0:
            return
        state = self.shown(state)
        self._wait()  # the scene is reused: the previous frame must be drawn first
        self._prepare(data, state)
        drawn = self._pool.submit(self._draw3d) if self.renderer is not None else None
        self._pending = drawn
        self._wait_post()  # the previous frame composed and handed to the encoder
        self._post_pending = self._post.submit(self._finish, state, n, drawn)
        self._next += n

    def _wait(self) -> None:
        if self._pending is not None:
            pending, self._pending = self._pending, None
            pending.result()  # re-raises a failure of the worker

    def _wait_post(self) -> None:
        if self._post_pending is not None:
            pending, self._post_pending = self._post_pending, None
            pending.result()

    def _prepare(self, data: Any, state: FrameState) -> None:
        if self.renderer is not None:
            self.renderer.prepare(data, points=state.scan_points, circles=state.enlarged, path=state.horizon)
            vis = self.renderer.last_visibility
            self.frames_robot_visible += int(vis is not None and vis.visible)

    def _draw3d(self) -> np.ndarray:
        """The prepared 3-D panel, copied (the renderer reuses its buffer); in the GL thread."""
        return np.array(self.renderer.draw(), copy=True)

    def _finish(self, state: FrameState, repeat: int, drawn: Optional[Future]) -> None:
        frame = self._compose(state, None if drawn is None else drawn.result())
        self.stream.add(frame, repeat=repeat)

    def _compose(self, state: FrameState, panel3d: Optional[np.ndarray]) -> np.ndarray:
        parts = [] if panel3d is None else [panel3d]
        if self.map is not None:
            parts.append(self.map.draw(state))
        # A frame of our own (the map view reuses its buffer), which the HUD then draws on.
        if len(parts) > 1:
            frame = np.concatenate(parts, axis=1)
        else:
            frame = parts[0] if panel3d is not None else np.array(parts[0], copy=True)
        if self.config.hud:
            self._hud(frame, state)
        self.frames_rendered += 1
        self.last_frame = frame
        return frame

    def compose(self, data: Any, state: FrameState) -> np.ndarray:
        """One composite frame (H, W, 3) uint8 of ``state`` (``data``: the MuJoCo state)."""
        self._wait()
        self._wait_post()
        self._prepare(data, state)
        panel = self._pool.submit(self._draw3d).result() if self.renderer is not None else None
        return self._compose(state, panel)

    def _hud(self, frame: np.ndarray, state: FrameState) -> None:
        """Draw the HUD on ``frame`` (in place)."""
        pw = self._size3d[0] if self._size3d else frame.shape[1]
        h = frame.shape[0]
        x0, y0 = int(HUD_BOX[0] * pw), int(HUD_BOX[1] * h)
        x1, y1 = int(HUD_BOX[2] * pw), int(HUD_BOX[3] * h)
        box = frame[y0:y1, x0:x1].astype(np.uint16)
        # Darkened, the scene shows through; the text is drawn on the box alone (cheaper).
        img = Image.fromarray((box * 2 // 7 + 8).astype(np.uint8))
        d = ImageDraw.Draw(img)
        v, w = state.command
        fe = "—" if state.following_error_m is None else f"{state.following_error_m:5.2f} m"
        mc = "—" if state.min_clearance_m is None else f"{state.min_clearance_m:5.2f} m"
        ok = (120, 230, 120)
        warn = (255, 170, 60)
        lines = [
            (f"t = {state.t_s:6.2f} s", (255, 255, 255), self._font_big),
            (f"v = {v:+5.2f} m/s    ω = {w:+5.2f} rad/s", (255, 255, 255), self._font),
            (f"command: {state.command_status}", ok if state.command_status == "ok" else warn, self._font),
            (f"perception: {state.perception_status}", ok if state.perception_status == "ok" else warn,
             self._font),
            (f"following error: {fe}", (255, 255, 255), self._font),
            (f"min clearance: {mc}", warn if (state.min_clearance_m or 1.0) < 0.2 else (255, 255, 255),
             self._font),
        ]
        y = 8
        pad = max(2, (y1 - y0 - 16 - sum(f.size for _, _, f in lines)) // len(lines))
        for text, col, f in lines:
            d.text((10, y), text, font=f, fill=col)
            y += f.size + pad
        frame[y0:y1, x0:x1] = np.asarray(img)

    def summary(self) -> Dict[str, Any]:
        """Frames written and rendered; the share of rendered 3-D frames that show the robot."""
        out: Dict[str, Any] = {"frames_written": self.frames_written, "frames_rendered": self.frames_rendered,
                               "fps": self.config.fps, "layout": self.config.layout}
        if self._size3d is not None:
            out["robot_visible_fraction"] = self.frames_robot_visible / max(self.frames_rendered, 1)
        return out

    def close(self) -> Optional[Path]:
        try:
            self._wait()
            self._wait_post()
        except BaseException:
            self.abort()
            raise
        self._release()
        return self.stream.close()

    def abort(self) -> None:
        try:
            self._wait()
            self._wait_post()
        except Exception:  # aborting anyway: the partial file is removed below
            log.debug("video worker failed while aborting", exc_info=True)
        self._release()
        self.stream.abort()

    def _release(self) -> None:
        if self.renderer is not None:
            self._pool.submit(self.renderer.close).result()  # in the thread owning the context
            self.renderer = None
        self._pool.shutdown()
        self._post.shutdown()


def open_video(model: Any, config: RenderConfig, path: Path, dt_s: float,
               obstacles=()) -> Tuple[Optional[VideoComposer], Optional[str]]:
    """A ``VideoComposer``, or (None, why) when offscreen rendering is unavailable."""
    from sim.render import RenderUnavailable

    try:
        return VideoComposer(model, config, path, dt_s, obstacles), None
    except RenderUnavailable as exc:
        log.warning("video disabled: %s", exc)
        return None, str(exc)
