"""Offscreen rendering through EGL (Mesa llvmpipe on CPU): a high chase camera that keeps the
robot in view (occluding pedestrians drawn transparent), the model's cameras, 3-D overlays.

``MUJOCO_GL`` must be chosen before mujoco is first imported; the CLI and the tests set
``MUJOCO_GL=egl`` (unless the user set another backend).  ``check_egl()`` reports a clear error
naming the Debian packages when EGL is missing.  Shadows dominate llvmpipe's cost, so they are
off by default.  The offscreen buffer is sized from the requested image (the model's
``offwidth``/``offheight`` are raised to it), so any size ``RenderConfig`` accepts renders.
"""

from __future__ import annotations

import copy
import ctypes.util
import logging
import os
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import mujoco
import numpy as np

from sim import constants as C
from sim.render_config import RenderConfig

__all__ = ["Renderer", "RenderUnavailable", "check_egl", "EGL_PACKAGES", "Visibility"]

log = logging.getLogger(__name__)

EGL_PACKAGES = "libegl1 libegl-mesa0 libopengl0 libgl1-mesa-dri"
_RAY_GROUPS = np.array([1, 1, 0, 0, 0, 0], np.uint8)  # scene (people, obstacles) + robot visuals
_FLOOR_RGBA = np.array([0.22, 0.29, 0.37, 1.0], np.float32)
_GRID_RGBA = np.array([0.55, 0.62, 0.70, 1.0], np.float32)
_MAX_SKIPS = 6  # transparent pedestrians a line of sight may pass through


class RenderUnavailable(RuntimeError):
    """Offscreen rendering cannot run here; the message names what to install."""


def check_egl() -> None:
    """Raise ``RenderUnavailable`` if offscreen EGL rendering cannot work on this machine."""
    backend = os.environ.get("MUJOCO_GL", "")
    if backend not in ("", "egl"):
        return  # the user chose another backend (osmesa, glfw): let MuJoCo try it
    if ctypes.util.find_library("EGL") is None:
        raise RenderUnavailable(
            f"EGL not found: install the system packages `{EGL_PACKAGES}` "
            "(Debian/Ubuntu: apt-get install -y " + EGL_PACKAGES + ") to render videos"
        )


@dataclass(frozen=True)
class Visibility:
    """How much of the robot the last frame showed: its visual parts' centres that project into
    the image, and of those the ones no opaque geom hides (pedestrians drawn transparent do not
    hide).  ``pixels`` (K, 2) are the parts' image coordinates (column, row)."""

    in_frame: float
    unoccluded: float
    pixels: np.ndarray
    transparent_pedestrians: int

    @property
    def visible(self) -> bool:
        return self.in_frame >= 0.5 and self.unoccluded >= 0.5


class Renderer:
    """Renders RGB frames of a model/data pair with optional scan/track/horizon overlays."""

    def __init__(
        self, model: mujoco.MjModel, config: RenderConfig, size: Optional[Tuple[int, int]] = None
    ) -> None:
        """``size`` (width, height) of the image; default the config's frame size."""
        check_egl()
        self.config = config
        self.model = model
        self.width, self.height = size if size is not None else (config.width, config.height)
        # The GL framebuffer is allocated from these when the context is made.
        # The renderer draws a copy of the model (same structure, so the world's data fits it)
        # whose visual settings may differ: buffer size, samples, floor.
        vis_model = copy.deepcopy(model)
        g = vis_model.vis.global_
        g.offwidth = max(int(g.offwidth), int(self.width))
        g.offheight = max(int(g.offheight), int(self.height))
        vis_model.vis.quality.offsamples = int(config.antialias_samples)
        if not config.floor_texture:
            # The mip-mapped checker texture is ≈35 % of a frame on llvmpipe: a plain floor with
            # 1 m grid lines drawn as overlays keeps the sense of motion for less.
            mat = int(vis_model.geom(C.FLOOR_GEOM).matid[0])
            if mat >= 0:
                vis_model.mat_texid[mat] = -1
                vis_model.mat_rgba[mat] = _FLOOR_RGBA
        self._grid = not config.floor_texture
        try:
            self._r = mujoco.Renderer(vis_model, height=self.height, width=self.width)
        except Exception as exc:  # EGL present but no usable display/driver
            raise RenderUnavailable(
                f"could not create an EGL context ({exc}); install `{EGL_PACKAGES}` "
                "and set MUJOCO_GL=egl"
            ) from exc
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[:] = [1, 1, 1, 0, 0, 0]  # scene, robot visual, floor; no collision
        self._base = model.body(C.BASE_BODY).id
        self._root_dof = int(model.jnt_dofadr[model.joint(C.ROOT_JOINT).id])
        self._robot_geoms = np.array(
            [
                i
                for i in range(model.ngeom)
                if model.geom_bodyid[i] == self._base and model.geom_group[i] == 1
            ],
            np.int64,
        )
        self._ped_geom = {
            model.geom(i).id: model.geom(i).bodyid[0]
            for i in range(model.ngeom)
            if model.geom(i).name.startswith("pedestrian_")
        }
        fovy = float(model.vis.global_.fovy)
        self._sky_visible = not (
            config.camera == "high_chase" and config.chase_pitch_deg > 0.5 * fovy + 1.0
        )
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._yaw: Optional[float] = None
        self._t_last = -np.inf
        self.last_visibility: Optional[Visibility] = None

    # ------------------------------------------------------------------ camera
    def _camera(self, data: mujoco.MjData):
        if self.config.camera != "high_chase":
            return self.model.camera(self.config.camera).id
        pos = data.xpos[self._base]
        R = data.xmat[self._base].reshape(3, 3)
        heading = float(np.arctan2(R[1, 0], R[0, 0]))
        vel = data.qvel[self._root_dof : self._root_dof + 2]  # free joint: world-frame velocity
        # Behind the direction of travel (Qolo also drives backwards), else behind the heading.
        yaw = float(np.arctan2(vel[1], vel[0])) if np.hypot(*vel) > 0.15 else heading
        t = float(data.time)
        if self._yaw is None or t < self._t_last:  # first frame or a new episode
            self._yaw = heading
        else:
            tau = self.config.chase_smoothing_s
            a = 1.0 if tau <= 0 else 1.0 - np.exp(-(t - self._t_last) / tau)
            self._yaw += a * float(np.angle(np.exp(1j * (yaw - self._yaw))))
        self._t_last = t
        c = self._cam
        ahead = 0.15 * self.config.chase_distance_m  # the robot sits below the image centre
        c.lookat[:] = [pos[0] + ahead * np.cos(self._yaw), pos[1] + ahead * np.sin(self._yaw), 0.5]
        c.distance = self.config.chase_distance_m
        c.azimuth = float(np.degrees(self._yaw))
        c.elevation = -self.config.chase_pitch_deg  # MuJoCo: negative looks down
        return c

    # ------------------------------------------------------------------ occlusion
    def _sight_lines(self, data: mujoco.MjData, transparent: set) -> Tuple[np.ndarray, set]:
        """Cast a ray from the camera to each robot part: returns which reach it (passing
        through ``transparent`` pedestrians) and the pedestrians that block some line."""
        cam = np.asarray(self._r.scene.camera[0].pos, float).copy()
        blockers: set = set()
        seen = np.zeros(len(self._robot_geoms), bool)
        gid = np.zeros(1, np.int32)
        for k, g in enumerate(self._robot_geoms):
            start = cam.copy()
            target = data.geom_xpos[g]
            exclude = -1
            for _ in range(_MAX_SKIPS):
                vec = target - start
                dist = mujoco.mj_ray(self.model, data, start, vec, _RAY_GROUPS, 1, exclude, gid)
                hit = int(gid[0])
                if dist < 0 or dist >= 1.0 or self.model.geom_bodyid[hit] == self._base:
                    seen[k] = True
                    break
                if hit in self._ped_geom:
                    blockers.add(hit)
                    if hit in transparent:
                        start = start + dist * vec + 1e-3 * vec / np.linalg.norm(vec)
                        exclude = int(self._ped_geom[hit])
                        continue
                break
        return seen, blockers

    def _project(self, pts: np.ndarray) -> np.ndarray:
        """Image coordinates (column, row) of world points through the scene's GL camera."""
        gc = self._r.scene.camera[0]
        f, up = np.asarray(gc.forward), np.asarray(gc.up)
        right = np.cross(f, up)
        d = np.asarray(pts, float) - np.asarray(gc.pos)
        z = d @ f
        z = np.where(z > 1e-6, z, np.nan)
        xn = (d @ right) * gc.frustum_near / z
        yn = (d @ up) * gc.frustum_near / z
        half = (
            gc.frustum_width
            if gc.frustum_width > 0
            else 0.5 * (gc.frustum_top - gc.frustum_bottom) * self.width / self.height
        )
        col = (xn - (gc.frustum_center - half)) / (2 * half) * self.width
        row = (gc.frustum_top - yn) / (gc.frustum_top - gc.frustum_bottom) * self.height
        return np.stack([col, row], axis=1)

    def _apply_transparency(self, data: mujoco.MjData) -> Visibility:
        scn = self._r.scene
        alpha = self.config.occluder_alpha
        transparent: set = set()
        if alpha < 1.0 and self._ped_geom:
            _, transparent = self._sight_lines(data, set())
            if transparent:
                for i in range(scn.ngeom):
                    g = scn.geoms[i]
                    if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.objid in transparent:
                        g.rgba[3] = alpha
        seen, _ = self._sight_lines(data, transparent)
        px = self._project(data.geom_xpos[self._robot_geoms])
        inside = (
            np.isfinite(px).all(1)
            & (px[:, 0] >= 0)
            & (px[:, 0] < self.width)
            & (px[:, 1] >= 0)
            & (px[:, 1] < self.height)
        )
        n = max(len(px), 1)
        return Visibility(
            float(inside.sum() / n), float((seen & inside).sum() / n), px, len(transparent)
        )

    # ------------------------------------------------------------------ frames
    def render(
        self,
        data: mujoco.MjData,
        points: Optional[np.ndarray] = None,
        circles: Optional[np.ndarray] = None,
        path: Optional[np.ndarray] = None,
        z: float = 0.05,
    ) -> np.ndarray:
        """A frame (H, W, 3) uint8.  Overlays: scan ``points`` (M, 2) red dots, tracked obstacle
        ``circles`` (K, 3: x, y, r) as rings, a planned ``path`` (N, 2) as a thick green line.
        ``last_visibility`` tells how much of the robot the frame shows."""
        self.prepare(data, points, circles, path, z)
        return self.draw()

    def prepare(
        self,
        data: mujoco.MjData,
        points: Optional[np.ndarray] = None,
        circles: Optional[np.ndarray] = None,
        path: Optional[np.ndarray] = None,
        z: float = 0.05,
    ) -> None:
        """Build the scene of ``data`` with its overlays (CPU only: reads ``data``, no GL call);
        ``draw()`` rasterises it, possibly in the thread that created the renderer."""
        r = self._r
        r.update_scene(data, camera=self._camera(data), scene_option=self._opt)
        scn = r.scene
        scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(self.config.shadows)
        # The skybox is drawn over the whole image before the floor covers it (≈10 % of a frame
        # on llvmpipe); a chase camera looking down by more than half its field of view never
        # sees the sky, so the frame is the same without it.
        scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = int(self._sky_visible)
        self.last_visibility = self._apply_transparency(data)
        if self._grid:
            _add_grid(
                scn, data.xpos[self._base][:2], int(np.ceil(1.2 * self.config.chase_distance_m))
            )
        if self.config.overlays:
            if points is not None and len(points):
                _add_markers(scn, points[:: max(1, len(points) // 400)], 0.03, [1, 0.1, 0.1, 1], z)
            if circles is not None and len(circles):
                _add_rings(scn, np.asarray(circles, float).reshape(-1, 3), [0.2, 0.4, 1, 1], z)
            if path is not None and len(path) > 1:
                _add_connectors(scn, np.asarray(path)[:, :2], [0.1, 0.85, 0.1, 1], z + 0.02, 5.0)

    def draw(self) -> np.ndarray:
        """Rasterise the prepared scene (GL: in the thread that created this renderer)."""
        return self._r.render()

    def close(self) -> None:
        self._r.close()


_LINE = mujoco.mjtGeom.mjGEOM_LINE
_ZERO3 = np.zeros(3)
_EYE9 = np.eye(3).ravel()


def _add_lines(
    scn, a: np.ndarray, b: np.ndarray, rgba: Sequence[float] | np.ndarray, width: float
) -> None:
    """Line geoms from ``a`` to ``b`` (N, 3), in order, while the scene has room; segments with a
    non-finite or coinciding end are skipped.  The checks are vectorised and the constant
    arguments shared, so each geom costs two MuJoCo calls (this runs once per video frame)."""
    a = np.asarray(a, float).reshape(-1, 3)
    b = np.asarray(b, float).reshape(-1, 3)
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    ok &= ~np.isclose(a[:, :2], b[:, :2]).all(axis=1)
    col = np.asarray(rgba, np.float32)
    for i in np.flatnonzero(ok):
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(g, _LINE, _ZERO3, _ZERO3, _EYE9, col)
        mujoco.mjv_connector(g, _LINE, width, a[i], b[i])
        scn.ngeom += 1


def _add_markers(scn, pts: np.ndarray, size: float, rgba: Sequence[float], z: float) -> None:
    """Dots of about 2·``size`` as short 4-px lines: llvmpipe draws a line for a fraction of a
    shaded box's cost (every geom is one draw call with its own lighting)."""
    p = np.asarray(pts, float).reshape(-1, 2)
    zs = np.full((len(p), 1), z)
    left = np.hstack([p - [size, 0.0], zs])
    right = np.hstack([p + [size, 0.0], zs])
    _add_lines(scn, left, right, rgba, 4.0)


def _add_grid(scn, centre: np.ndarray, half: int) -> None:
    """1 m grid lines on the floor, ``half`` metres either side of ``centre``."""
    x0, y0 = np.floor(centre).astype(int)
    k = np.arange(-half, half + 1)
    n = len(k)
    a = np.empty((2 * n, 3))
    b = np.empty((2 * n, 3))
    # interleaved as before: for each k the line x = x0 + k, then the line y = y0 + k
    a[0::2] = np.column_stack([x0 + k, np.full(n, y0 - half), np.full(n, 0.002)])
    b[0::2] = np.column_stack([x0 + k, np.full(n, y0 + half), np.full(n, 0.002)])
    a[1::2] = np.column_stack([np.full(n, x0 - half), y0 + k, np.full(n, 0.002)])
    b[1::2] = np.column_stack([np.full(n, x0 + half), y0 + k, np.full(n, 0.002)])
    _add_lines(scn, a, b, _GRID_RGBA, 1.5)


_RING_ANGLES = np.linspace(0, 2 * np.pi, 24)
_RING = np.stack([np.cos(_RING_ANGLES), np.sin(_RING_ANGLES)], 1)  # unit circle, closed


def _add_rings(scn, circles: np.ndarray, rgba: Sequence[float], z: float) -> None:
    """Each circle (K, 3: x, y, r) as a 23-segment ring of 3-px lines."""
    pts = circles[:, None, :2] + circles[:, None, 2:3] * _RING[None]  # (K, 24, 2)
    pts3 = np.concatenate([pts, np.full(pts.shape[:2] + (1,), z)], axis=2)
    _add_lines(scn, pts3[:, :-1].reshape(-1, 3), pts3[:, 1:].reshape(-1, 3), rgba, 3.0)


def _add_connectors(scn, pts: np.ndarray, rgba: Sequence[float], z: float, width: float) -> None:
    """Consecutive points (N, 2) joined by line geoms of ``width`` px at height ``z``."""
    p = np.asarray(pts, float).reshape(-1, 2)
    if len(p) < 2:
        return
    p3 = np.hstack([p, np.full((len(p), 1), z)])
    _add_lines(scn, p3[:-1], p3[1:], rgba, width)
