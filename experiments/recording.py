"""rerun recording of an episode: static scene once, per-step data sent as columns, a blueprint.

Saved to ``recording.rrd`` through a private ``RecordingStream`` (no global recording) with the
default blueprint of ``experiments.blueprint``; timeline ``sim_time`` (simulated seconds).

- static (logged once): ``world`` view coordinates (z up), ``world/static/obstacles`` (extruded
  outlines), ``world/static/discs``, ``world/robot/body`` (footprint capsule and chassis, in the
  robot frame), ``map/world`` (the y mirror that puts north up in rerun's 2-D view:
  ``experiments.blueprint``), ``map/world/static/walls``, ``map/world/static/discs``, and each time
  series' colour and name (``SERIES_COLORS``: distinct within a panel);
- per control step, buffered and sent with ``send_columns`` (one chunk per entity per flush):
  ``world/robot`` (transform), ``world/pedestrians`` (capsules), ``world/scan``, ``world/horizon``;
  under ``map/world/``: ``robot`` (footprint), ``robot/heading``, ``pedestrians``, ``scan``,
  ``obstacles`` (planner's obstacles, enlarged radii), ``tracks`` (ids), ``target_estimate``,
  ``following_point``, ``horizon``, ``ds_field``; ``commands/{v,omega}``,
  ``errors/{following_m,min_clearance_m}``, ``timing/<stage>_ms``; ``events`` (status changes).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import rerun as rr

from experiments.blueprint import MAP_FLIP, MAP_WORLD, default_blueprint
from experiments.map_view import COLORS, FrameState, footprint_outline, static_outlines
from sim import constants as C

__all__ = ["Recorder", "FLUSH_EVERY_STEPS", "SERIES_COLORS"]

#: Colours of the series of one time-series panel, in the order the series first appear
#: (matplotlib's tab10: far apart, so two series of a panel are never two near-identical hues).
SERIES_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                 (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))

FLUSH_EVERY_STEPS = 1200  # buffered rows per entity before a send (60 s of simulated time at 20 Hz)
_SCAN_Z, _HORIZON_Z = 0.40, 0.05


class _Column:
    """Rows of one entity: per row a time, a count of instances and each component's values."""

    def __init__(self, archetype: Any, lists: Sequence[str] = ()) -> None:
        self.archetype = archetype
        self.lists = frozenset(lists)  # components passed as Python lists (strips, labels)
        self.t: List[float] = []
        self.n: List[int] = []
        self.values: Dict[str, list] = defaultdict(list)

    def add(self, t_s: float, n: int, **components: Any) -> None:
        self.t.append(float(t_s))
        self.n.append(int(n))
        for k, v in components.items():
            if k in self.lists:
                self.values[k].extend(v)
            else:
                self.values[k].append(np.asarray(v))

    def send(self, rec: rr.RecordingStream, entity: str) -> None:
        if not self.t:
            return
        comps = {k: (v if k in self.lists else np.concatenate(v)) for k, v in self.values.items()}
        rec.send_columns(entity, indexes=[rr.TimeColumn("sim_time", duration=np.asarray(self.t))],
                         columns=self.archetype.columns(**comps).partition(self.n))
        self.t, self.n, self.values = [], [], defaultdict(list)


def _rgb(key: str) -> np.ndarray:
    return np.asarray(COLORS[key], np.uint8)


def _finite(a: Optional[np.ndarray], width: int) -> np.ndarray:
    if a is None:
        return np.zeros((0, width))
    a = np.asarray(a, float).reshape(-1, width)
    return a[np.all(np.isfinite(a), axis=1)]


class Recorder:
    """Logs one episode to an .rrd file (``log_scene`` once, ``log_step`` per control step)."""

    def __init__(self, path: Path, name: str, recording_id: str,
                 flush_every_steps: int = FLUSH_EVERY_STEPS,
                 start_pose: Optional[Sequence[float]] = None) -> None:
        """``start_pose`` (x, y, θ): where the 3-D view's camera opens (on Qolo)."""
        self.path = Path(path)
        self.rec = rr.RecordingStream(application_id=f"qolo_{name}", recording_id=recording_id)
        self.rec.save(str(self.path), default_blueprint=default_blueprint(start_pose))
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.rec.log(MAP_WORLD, rr.Transform3D(scale=list(MAP_FLIP)), static=True)
        self._series: Dict[str, int] = {}  # panel -> series styled so far
        self.flush_every = int(flush_every_steps)
        self._rows = 0
        self._cols: Dict[str, _Column] = {}
        self._last_status: Dict[str, str] = {}
        self._ped_heights: Optional[np.ndarray] = None  # None: 1.7 m, the crowd's height

    def _scalar(self, entity: str, t_s: float, value: float) -> None:
        """One sample of a time series; its first gives the series the next colour of its panel."""
        col = self._cols.get(entity)
        if col is None:
            panel, _, label = entity.partition("/")
            k = self._series.get(panel, 0)
            self._series[panel] = k + 1
            self.rec.log(entity, rr.SeriesLines(colors=[SERIES_COLORS[k % len(SERIES_COLORS)]],
                                                names=[label]), static=True)
            col = self._col(entity, rr.Scalars)
        col.add(t_s, 1, scalars=[value])

    def _col(self, entity: str, archetype: Any, lists: Sequence[str] = ()) -> _Column:
        col = self._cols.get(entity)
        if col is None:
            col = self._cols[entity] = _Column(archetype, lists)
        return col

    # ------------------------------------------------------------------ static scene
    def log_scene(self, obstacles: Sequence[Any], ped_heights: Optional[np.ndarray] = None) -> None:
        """Static geometry, once: obstacles (2-D outlines, 3-D extruded walls) and Qolo's body."""
        rec = self.rec
        self._ped_heights = None if ped_heights is None else np.asarray(ped_heights, float)
        verts, tris, discs, disc_h, segs2d = [], [], [], [], []
        for ob in obstacles:
            walls, circles = static_outlines((ob,))
            h = float(ob.height_m)
            for a, b in walls:
                k = len(verts)
                verts += [[a[0], a[1], 0.0], [b[0], b[1], 0.0], [b[0], b[1], h], [a[0], a[1], h]]
                tris += [[k, k + 1, k + 2], [k, k + 2, k + 3]]
                segs2d.append(np.array([a, b]))
            for c in circles:
                discs.append(c)
                disc_h.append(h)
        grey = _rgb("obstacle")
        if verts:
            rec.log("world/static/obstacles", rr.Mesh3D(vertex_positions=np.asarray(verts),
                                                        triangle_indices=np.asarray(tris),
                                                        albedo_factor=[*grey.tolist(), 255]), static=True)
            rec.log("map/world/static/walls", rr.LineStrips2D(segs2d, colors=grey, radii=0.03), static=True)
        if discs:
            d = np.asarray(discs)
            rec.log("world/static/discs", rr.Cylinders3D(
                lengths=disc_h, radii=d[:, 2], centers=np.column_stack([d[:, :2], np.asarray(disc_h) / 2]),
                colors=grey, fill_mode="solid"), static=True)
            rec.log("map/world/static/discs", rr.Points2D(d[:, :2], radii=d[:, 2], colors=grey), static=True)
        # Constant styling, once as static components (the per-step columns carry geometry only).
        styles = {
            "map/world/robot": rr.LineStrips2D.from_fields(colors=_rgb("robot"), radii=0.03),
            "map/world/robot/heading": rr.Arrows2D.from_fields(colors=_rgb("robot")),
            "map/world/scan": rr.Points2D.from_fields(colors=_rgb("scan"), radii=0.03),
            "world/scan": rr.Points3D.from_fields(colors=_rgb("scan"), radii=0.03),
            "map/world/obstacles": rr.Points2D.from_fields(colors=[[*COLORS["enlarged"], 110]]),
            "map/world/tracks": rr.Points2D.from_fields(colors=[[*COLORS["track"], 160]]),
            "map/world/target_estimate": rr.Points2D.from_fields(colors=_rgb("target_estimate"), radii=0.12),
            "map/world/following_point": rr.Points2D.from_fields(colors=_rgb("following_point"), radii=0.12),
            "map/world/horizon": rr.LineStrips2D.from_fields(colors=_rgb("horizon"), radii=0.04),
            "world/horizon": rr.LineStrips3D.from_fields(colors=_rgb("horizon"), radii=0.04),
            "map/world/ds_field": rr.Arrows2D.from_fields(colors=_rgb("field")),
        }
        for entity, style in styles.items():
            rec.log(entity, style, static=True)
        length = C.FOOTPRINT_FRONT_X_M - C.FOOTPRINT_REAR_X_M
        rec.log("world/robot/body", rr.Capsules3D(
            lengths=[length], radii=[C.FOOTPRINT_RADIUS_M],
            translations=[[C.FOOTPRINT_REAR_X_M, 0.0, C.FOOTPRINT_Z_M]],
            rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 1, 0], degrees=90)],
            colors=[[*COLORS["robot"], 90]]), static=True)
        rec.log("world/robot/chassis", rr.Boxes3D(
            centers=[[-0.22, 0, 0.12], [-0.30, 0, 0.48], [-0.22, 0, 0.82], [-0.42, 0, 1.05]],
            half_sizes=[[0.33, 0.26, 0.04], [0.08, 0.18, 0.32], [0.18, 0.22, 0.04], [0.04, 0.22, 0.22]],
            colors=[[40, 40, 45], [215, 215, 225], [230, 90, 25], [230, 90, 25]], fill_mode="solid"),
            static=True)

    # ------------------------------------------------------------------ per step
    def log_step(self, state: FrameState, timings: Dict[str, float]) -> None:
        t = state.t_s
        pose = np.asarray(state.pose, float)
        c, s = np.cos(pose[2]), np.sin(pose[2])
        # 3-D
        self._col("world/robot", rr.Transform3D).add(
            t, 1, translation=[[pose[0], pose[1], 0.0]],
            quaternion=[[0.0, 0.0, np.sin(pose[2] / 2), np.cos(pose[2] / 2)]])  # xyzw, about z
        peds = np.asarray(state.peds, float).reshape(-1, 2)
        act = np.all(np.isfinite(peds), axis=1)
        radii = np.asarray(state.ped_radii, float)[act]
        heights = self._ped_heights[act] if self._ped_heights is not None else np.full(act.sum(), 1.7)
        colors = np.tile(_rgb("pedestrian"), (len(peds), 1))
        if 0 <= state.target_index < len(peds):
            colors[state.target_index] = _rgb("target")
        self._col("world/pedestrians", rr.Capsules3D).add(
            t, int(act.sum()), lengths=np.maximum(heights - 2 * radii, 0.02), radii=radii,
            translations=np.column_stack([peds[act], radii]), colors=colors[act])
        scan = _finite(state.scan_points, 2)
        self._col("world/scan", rr.Points3D).add(
            t, len(scan), positions=np.column_stack([scan, np.full(len(scan), _SCAN_Z)]))
        self._col("map/world/scan", rr.Points2D).add(t, len(scan), positions=scan)
        hz = _finite(None if state.horizon is None else np.asarray(state.horizon, float)[:, :2], 2)
        strip3 = [np.column_stack([hz, np.full(len(hz), _HORIZON_Z)])] if len(hz) > 1 else []
        self._col("world/horizon", rr.LineStrips3D, lists=("strips",)).add(t, len(strip3), strips=strip3)
        self._col("map/world/horizon", rr.LineStrips2D, lists=("strips",)).add(
            t, len(strip3), strips=[hz] if len(hz) > 1 else [])
        # 2-D map
        self._col("map/world/robot", rr.LineStrips2D, lists=("strips",)).add(t, 1, strips=[footprint_outline(pose)])
        self._col("map/world/robot/heading", rr.Arrows2D).add(
            t, 1, origins=[pose[:2]], vectors=[[0.6 * c, 0.6 * s]])
        self._col("map/world/pedestrians", rr.Points2D).add(
            t, int(act.sum()), positions=peds[act], radii=radii, colors=colors[act])
        enl = _finite(state.enlarged, 3)
        self._col("map/world/obstacles", rr.Points2D).add(t, len(enl), positions=enl[:, :2], radii=enl[:, 2])
        if state.track_centers is not None and state.track_ids is not None:
            ok = np.all(np.isfinite(np.asarray(state.track_centers, float)), axis=1)
            self._col("map/world/tracks", rr.Points2D, lists=("labels",)).add(
                t, int(ok.sum()), positions=np.asarray(state.track_centers, float)[ok],
                radii=np.asarray(state.track_radii, float)[ok],
                labels=[str(int(i)) for i in np.asarray(state.track_ids)[ok]])
        else:
            self._col("map/world/tracks", rr.Points2D, lists=("labels",)).add(
                t, 0, positions=np.zeros((0, 2)), radii=np.zeros(0), labels=[])
        for entity, p in (("map/world/target_estimate", state.target_estimate),
                          ("map/world/following_point", state.following_point)):
            q = _finite(p, 2)
            self._col(entity, rr.Points2D).add(t, len(q), positions=q)
        if state.field_points is not None and state.field_vectors is not None:
            fp, fv = np.asarray(state.field_points, float), np.asarray(state.field_vectors, float)
            n = np.linalg.norm(fv, axis=1, keepdims=True)
            self._col("map/world/ds_field", rr.Arrows2D).add(
                t, len(fp), origins=fp, vectors=0.25 * fv / np.maximum(n, 1e-9))
        # time series
        self._scalar("commands/v", t, state.command[0])
        self._scalar("commands/omega", t, state.command[1])
        if state.following_error_m is not None:
            self._scalar("errors/following_m", t, state.following_error_m)
        if state.min_clearance_m is not None:
            self._scalar("errors/min_clearance_m", t, state.min_clearance_m)
        for k, v in timings.items():
            self._scalar(f"timing/{k}_ms", t, float(v))
        # events: status changes only
        for key, value in (("command", state.command_status), ("perception", state.perception_status)):
            if self._last_status.get(key, "ok") != value:
                level = "INFO" if value == "ok" else "WARN"
                self._col("events", rr.TextLog, lists=("text", "level")).add(
                    t, 1, text=[f"{key} status {self._last_status.get(key, 'ok')} → {value}"],
                    level=[level])
            self._last_status[key] = value
        self._rows += 1
        if self._rows >= self.flush_every:
            self.flush()

    def event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """One line in the event log."""
        self._col("events", rr.TextLog, lists=("text", "level")).add(t_s, 1, text=[text], level=[level])

    def flush(self) -> None:
        """Send every buffered column (one chunk per entity)."""
        for entity, col in self._cols.items():
            col.send(self.rec, entity)
        self._rows = 0

    def close(self) -> None:
        self.flush()
        self.rec.flush()
        self.rec.disconnect()
