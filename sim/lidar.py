"""Front and rear LIDARs: ray-cast scans with occlusion, range noise and dropouts.

Two backends over the same mount sites:
- ``multiray`` (default): one ``mj_multiRay`` call per sensor at the control rate.  MuJoCo's
  ``cutoff`` only skips far geoms by bounding sphere, so ranges are clipped to the max range here.
- ``rangefinder``: a ring of rangefinder sensors on sites, added to the model with MjSpec
  (``intprm[0] = 1`` and ``alt.type = ZAXIS`` so the site's z axis is the beam), evaluated by
  MuJoCo every ``sensor_interval_s``.
Robot geoms are in groups 1 and 3 and the floor in group 2; rays see group 0 only, so the robot
never sees itself.
"""

from __future__ import annotations

from typing import Dict, Tuple

import mujoco
import numpy as np

from pipeline.types import RobotState, Scan, sensor_world_pose
from sim import constants as C
from sim.config import LidarConfig
from sim.robot import yaw_from_quat

__all__ = ["Lidar", "add_rangefinder_ring", "SENSOR_SITES"]

SENSOR_SITES = {"front": C.FRONT_LIDAR_SITE, "rear": C.REAR_LIDAR_SITE}


def add_rangefinder_ring(spec: mujoco.MjSpec, config: LidarConfig) -> None:
    """Add one site + rangefinder sensor per beam on each enabled LIDAR (rangefinder backend)."""
    angles = config.angles()
    for sensor in config.enabled:
        mount = spec.site(SENSOR_SITES[sensor])
        body = mount.parent
        mount_yaw = mujoco_yaw(mount)
        for i, a in enumerate(angles):
            site = body.add_site()
            site.name = f"{sensor}_ray_{i:04d}"
            site.pos = mount.pos
            # Beam direction in the mount frame (x forward), expressed as the site's z axis.
            yaw = mount_yaw + float(a)
            site.alt.type = mujoco.mjtOrientation.mjORIENTATION_ZAXIS
            site.alt.zaxis = [np.cos(yaw), np.sin(yaw), 0.0]
            site.group = 4
            site.size = [0.005, 0.005, 0.005]
            s = spec.add_sensor()
            s.name = f"{sensor}_range_{i:04d}"
            s.type = mujoco.mjtSensor.mjSENS_RANGEFINDER
            s.objtype = mujoco.mjtObj.mjOBJ_SITE
            s.objname = site.name
            s.cutoff = config.max_range_m
            s.intprm[0] = 1
            s.interval = [config.sensor_interval_s, 0.0]


def mujoco_yaw(site) -> float:
    """Yaw of a mount site given by ``euler`` (z rotation) or its quaternion in an MjSpec."""
    if site.alt.type == mujoco.mjtOrientation.mjORIENTATION_EULER:
        return float(site.alt.euler[2])
    return yaw_from_quat(np.asarray(site.quat, dtype=float))


class Lidar:
    """Scans of the enabled sensors of a compiled model."""

    def __init__(self, model: mujoco.MjModel, config: LidarConfig) -> None:
        self.config = config
        self.model = model
        self.angles = config.angles()
        self._local_dirs = np.stack(
            [np.cos(self.angles), np.sin(self.angles), np.zeros_like(self.angles)], axis=1
        )
        self._sites: Dict[str, int] = {s: model.site(SENSOR_SITES[s]).id for s in config.enabled}
        self._geomgroup = np.zeros(6, dtype=np.uint8)
        self._geomgroup[C.LIDAR_VISIBLE_GROUP] = 1
        n = len(self.angles)
        self._geomid = np.zeros(n, dtype=np.int32)
        self._dist = np.zeros(n, dtype=np.float64)
        base = model.body(C.BASE_BODY).id
        # Mount poses in the robot frame (x, y, yaw), from the compiled model.
        self.mount_poses: Dict[str, np.ndarray] = {}
        for s, sid in self._sites.items():
            assert model.site_bodyid[sid] == base
            yaw = yaw_from_quat(model.site_quat[sid])
            self.mount_poses[s] = np.array([*model.site_pos[sid][:2], yaw])
        self._sensor_adr: Dict[str, np.ndarray] = {}
        if config.backend == "rangefinder":
            for s in config.enabled:
                adr = [model.sensor(f"{s}_range_{i:04d}").adr[0] for i in range(n)]
                self._sensor_adr[s] = np.asarray(adr)

    def _cast(self, data: mujoco.MjData, site_id: int) -> np.ndarray:
        pnt = data.site_xpos[site_id].copy()
        rot = data.site_xmat[site_id].reshape(3, 3)
        vec = (self._local_dirs @ rot.T).ravel()
        mujoco.mj_multiRay(
            self.model,
            data,
            pnt,
            vec,
            self._geomgroup,
            1,
            -1,
            self._geomid,
            self._dist,
            None,
            len(self.angles),
            self.config.max_range_m,
        )
        return self._dist.copy()

    def raw_ranges(self, data: mujoco.MjData, sensor: str) -> np.ndarray:
        """Noise-free ranges of one sensor (inf = no return within max range)."""
        if self.config.backend == "rangefinder":
            r = data.sensordata[self._sensor_adr[sensor]].copy()
        else:
            r = self._cast(data, self._sites[sensor])
        # No return: multiRay gives -1, a rangefinder with a cutoff may give the cutoff itself.
        r[(r < 0) | (r >= self.config.max_range_m - 1e-9)] = np.inf
        return r

    def scans(
        self, data: mujoco.MjData, rng: np.random.Generator, estimate: RobotState
    ) -> Tuple[Scan, ...]:
        """One scan per enabled sensor with noise; ``origin_pose`` from the pose estimate."""
        out = []
        cfg = self.config
        for s in cfg.enabled:
            r = self.raw_ranges(data, s)
            if cfg.range_noise_std_m > 0:
                hit = np.isfinite(r)
                r[hit] += rng.normal(0.0, cfg.range_noise_std_m, int(hit.sum()))
                r[hit] = np.clip(r[hit], 0.0, cfg.max_range_m)
            if cfg.dropout_prob > 0:
                r[rng.random(r.shape[0]) < cfg.dropout_prob] = np.inf
            origin = sensor_world_pose(estimate.pose, self.mount_poses[s])
            out.append(
                Scan(
                    t_s=float(data.time),
                    sensor=s,
                    mount_pose=self.mount_poses[s],
                    angles_rad=self.angles,
                    ranges_m=r,
                    max_range_m=cfg.max_range_m,
                    origin_pose=origin,
                )
            )
        return tuple(out)
