"""rerun recording of an episode: robot, pedestrians, scans, obstacles, field, horizon, commands.

Saved to ``recording.rrd`` with ``rr.save``-style file sinks on a private ``RecordingStream`` (no
global recording), timeline ``sim_time`` (seconds of simulated time).  Entities:
``world/robot`` (footprint), ``world/pedestrians``, ``world/target``, ``world/scan``,
``world/obstacles`` (tracked, enlarged radii), ``world/tracks`` (raw tracks with their ids),
``world/target_estimate``, ``world/ds_field`` (arrows), ``world/horizon``,
``commands/v``, ``commands/omega``, ``timing/<stage>_ms``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, Optional

import numpy as np
import rerun as rr

__all__ = ["Recorder"]


class Recorder:
    """Logs one episode to an .rrd file."""

    def __init__(self, path: Path, name: str, recording_id: str) -> None:
        self.path = Path(path)
        self.rec = rr.RecordingStream(application_id=f"qolo_{name}", recording_id=recording_id)
        self.rec.save(str(self.path))
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def log_step(
        self,
        t_s: float,
        pose: np.ndarray,
        peds: np.ndarray,
        ped_radii: np.ndarray,
        target_index: int,
        scan_points: Optional[np.ndarray],
        command: tuple,
        timings: Dict[str, float],
        obstacles: Optional[np.ndarray] = None,
        horizon: Optional[np.ndarray] = None,
        field_points: Optional[np.ndarray] = None,
        field_vectors: Optional[np.ndarray] = None,
        status: str = "ok",
        tracks=None,
        target_estimate=None,
    ) -> None:
        rec = self.rec
        rec.set_time("sim_time", duration=float(t_s))
        c, s = np.cos(pose[2]), np.sin(pose[2])
        t = np.linspace(0, 2 * np.pi, 33)
        # Footprint capsule outline in the world frame.
        front = np.stack([0.05 + 0.4 * np.cos(t[:17] - np.pi / 2), 0.4 * np.sin(t[:17] - np.pi / 2)], 1)
        rear = np.stack([-0.5 + 0.4 * np.cos(t[16:] - np.pi / 2), 0.4 * np.sin(t[16:] - np.pi / 2)], 1)
        loc = np.vstack([front, rear, front[:1]])
        world = loc @ np.array([[c, s], [-s, c]]) + pose[:2]
        rec.log("world/robot", rr.LineStrips2D([world], colors=[[40, 140, 255]]))
        rec.log("world/robot/heading", rr.Arrows2D(origins=[pose[:2]], vectors=[[0.6 * c, 0.6 * s]]))
        act = np.all(np.isfinite(peds), axis=1) if len(peds) else np.zeros(0, bool)
        colors = np.tile(np.array([[240, 190, 50]], np.uint8), (len(peds), 1))
        if 0 <= target_index < len(peds):
            colors[target_index] = [30, 200, 60]
        rec.log("world/pedestrians", rr.Points2D(peds[act], radii=ped_radii[act], colors=colors[act]))
        if scan_points is not None:
            rec.log("world/scan", rr.Points2D(scan_points, radii=0.02, colors=[[230, 40, 40]]))
        if obstacles is not None:
            ob = np.asarray(obstacles).reshape(-1, 3)
            rec.log("world/obstacles", rr.Points2D(ob[:, :2], radii=ob[:, 2], colors=[[60, 90, 255]]))
        if tracks is not None and len(tracks):
            rec.log("world/tracks", rr.Points2D(
                tracks.center, radii=tracks.radius_m, colors=[[120, 120, 255]],
                labels=[str(int(i)) for i in tracks.track_id]))
        if target_estimate is not None and np.all(np.isfinite(target_estimate)):
            rec.log("world/target_estimate", rr.Points2D([target_estimate], radii=0.12,
                                                         colors=[[0, 255, 0]]))
        if horizon is not None:
            rec.log("world/horizon", rr.LineStrips2D([np.asarray(horizon)[:, :2]], colors=[[30, 220, 30]]))
        if field_points is not None and field_vectors is not None:
            rec.log("world/ds_field", rr.Arrows2D(origins=field_points, vectors=field_vectors,
                                                  colors=[[150, 150, 150]]))
        rec.log("commands/v", rr.Scalars(float(command[0])))
        rec.log("commands/omega", rr.Scalars(float(command[1])))
        for k, v in timings.items():
            rec.log(f"timing/{k}_ms", rr.Scalars(float(v)))
        if status != "ok":
            rec.log("events", rr.TextLog(f"command status {status}", level="WARN"))

    def close(self) -> None:
        self.rec.flush()
        try:
            self.rec.disconnect()
        except Exception:  # older SDKs have no disconnect on a stream; flushing is enough
            pass
