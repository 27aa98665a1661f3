"""The default rerun blueprint sent with every recording: the map and the 3-D view side by side,
time series of commands, errors and stage timings, and the event log.

The map view's origin ``map`` is the screen frame of rerun's 2-D views (y down); the map's
entities live under ``map/world``, whose static transform mirrors y (``MAP_FLIP``), so the map
shows the world frame with y up, as the video's map does (north is up in both).  The 3-D view
opens on Qolo (an orbit camera a few metres behind its start pose, tracking ``world/robot``)
instead of framing the whole scene, in which Qolo is a few pixels wide."""

from __future__ import annotations

import math
from typing import Optional, Sequence

import rerun.blueprint as rrb

__all__ = ["default_blueprint", "eye_controls", "MAP_ROOT", "MAP_WORLD", "MAP_FLIP", "WORLD_ROOT",
           "ROBOT_ENTITY", "EYE_BACK_M", "EYE_HEIGHT_M", "LOOK_HEIGHT_M"]

MAP_ROOT = "map"  # the 2-D view's origin: rerun's screen frame (x right, y down)
MAP_WORLD = "map/world"  # 2-D entities in the world frame (metres), mirrored into MAP_ROOT
MAP_FLIP = (1.0, -1.0, 1.0)  # MAP_WORLD's scale in MAP_ROOT: world y up on the screen
WORLD_ROOT = "world"  # 3-D entities (right-handed, z up)
ROBOT_ENTITY = "world/robot"
EYE_BACK_M, EYE_HEIGHT_M, LOOK_HEIGHT_M = 4.5, 3.0, 0.6  # the 3-D view's opening camera


def eye_controls(start_pose: Optional[Sequence[float]]) -> Optional[rrb.EyeControls3D]:
    """An orbit camera ``EYE_BACK_M`` behind and ``EYE_HEIGHT_M`` above ``start_pose`` (x, y, θ),
    looking at Qolo and tracking it; None without a pose (rerun frames the scene itself)."""
    if start_pose is None:
        return None
    x, y, th = (float(v) for v in start_pose)
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=[x - EYE_BACK_M * math.cos(th), y - EYE_BACK_M * math.sin(th), EYE_HEIGHT_M],
        look_target=[x, y, LOOK_HEIGHT_M], eye_up=[0.0, 0.0, 1.0], tracking_entity=ROBOT_ENTITY)


def default_blueprint(start_pose: Optional[Sequence[float]] = None) -> rrb.Blueprint:
    """Map (left, large) and 3-D view (right) above three time-series panels and the event log."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(origin=MAP_ROOT, name="map (top-down, north up)"),
                rrb.Spatial3DView(origin=WORLD_ROOT, name="3-D", eye_controls=eye_controls(start_pose)),
                column_shares=[1, 1],
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="commands", name="commands (v m/s, ω rad/s)"),
                rrb.TimeSeriesView(origin="errors", name="following error, clearance (m)"),
                rrb.TimeSeriesView(origin="timing", name="stage timings (ms)"),
                rrb.TextLogView(origin="events", name="events"),
                column_shares=[1, 1, 1, 1],
            ),
            row_shares=[3, 1],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
        auto_views=False,
    )
