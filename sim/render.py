"""Offscreen rendering through EGL (Mesa llvmpipe on CPU): follow / top-down cameras, overlays.

``MUJOCO_GL`` must be chosen before mujoco is first imported; the CLI and the tests set
``MUJOCO_GL=egl`` (unless the user set another backend).  ``check_egl()`` reports a clear error
naming the Debian packages when EGL is missing.  Shadows dominate llvmpipe's cost (≈10 fps vs
30–40 fps at 640×480), so they are off by default.
"""

from __future__ import annotations

import ctypes.util
import logging
import os
from typing import Optional, Sequence

import mujoco
import numpy as np

from sim.config import RenderConfig

__all__ = ["Renderer", "RenderUnavailable", "check_egl", "EGL_PACKAGES"]

log = logging.getLogger(__name__)

EGL_PACKAGES = "libegl1 libegl-mesa0 libopengl0 libgl1-mesa-dri"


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


class Renderer:
    """Renders RGB frames of a model/data pair with optional scan/track overlays."""

    def __init__(self, model: mujoco.MjModel, config: RenderConfig) -> None:
        check_egl()
        self.config = config
        self.model = model
        try:
            self._r = mujoco.Renderer(model, height=config.height, width=config.width)
        except Exception as exc:  # EGL present but no usable display/driver
            raise RenderUnavailable(
                f"could not create an EGL context ({exc}); install `{EGL_PACKAGES}` "
                "and set MUJOCO_GL=egl"
            ) from exc
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[:] = [1, 1, 1, 0, 0, 0]  # scene, robot visual, floor; no collision
        self._cam = mujoco.MjvCamera()

    def _camera(self, name: str):
        return self.model.camera(name).id

    def render(
        self,
        data: mujoco.MjData,
        points: Optional[np.ndarray] = None,
        circles: Optional[np.ndarray] = None,
        path: Optional[np.ndarray] = None,
        z: float = 0.05,
    ) -> np.ndarray:
        """A frame (H, W, 3) uint8.  Overlays: scan ``points`` (M, 2) red dots, tracked obstacle
        ``circles`` (K, 3: x, y, r) as rings, a planned ``path`` (N, 2) as a green polyline."""
        r = self._r
        r.update_scene(data, camera=self._camera(self.config.camera), scene_option=self._opt)
        scn = r.scene
        scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(self.config.shadows)
        if self.config.overlays:
            if points is not None and len(points):
                _add_markers(scn, points[:: max(1, len(points) // 400)], 0.03, [1, 0.1, 0.1, 1], z)
            if circles is not None:
                for c in np.asarray(circles).reshape(-1, 3):
                    ring = c[:2] + c[2] * np.stack(
                        [np.cos(np.linspace(0, 2 * np.pi, 24)), np.sin(np.linspace(0, 2 * np.pi, 24))], 1
                    )
                    _add_polyline(scn, ring, [0.2, 0.4, 1, 1], z)
            if path is not None and len(path) > 1:
                _add_polyline(scn, np.asarray(path)[:, :2], [0.1, 0.9, 0.1, 1], z + 0.01)
        return r.render()

    def close(self) -> None:
        self._r.close()


def _add_markers(scn, pts: np.ndarray, size: float, rgba: Sequence[float], z: float) -> None:
    for p in pts:
        if scn.ngeom >= scn.maxgeom:
            return
        if not np.all(np.isfinite(p)):
            continue
        mujoco.mjv_initGeom(
            scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([size, 0, 0]),
            np.array([p[0], p[1], z]), np.eye(3).ravel(), np.asarray(rgba, np.float32),
        )
        scn.ngeom += 1


def _add_polyline(scn, pts: np.ndarray, rgba: Sequence[float], z: float) -> None:
    for a, b in zip(pts[:-1], pts[1:]):
        if scn.ngeom >= scn.maxgeom:
            return
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            continue
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3),
                            np.eye(3).ravel(), np.asarray(rgba, np.float32))
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, 3.0,
                             np.array([a[0], a[1], z]), np.array([b[0], b[1], z]))
        scn.ngeom += 1
