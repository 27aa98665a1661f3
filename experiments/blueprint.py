"""The default rerun blueprint sent with every recording: the map and the 3-D view side by side,
time series of commands, errors and stage timings, and the event log."""

from __future__ import annotations

import rerun.blueprint as rrb

__all__ = ["default_blueprint", "MAP_ROOT", "WORLD_ROOT"]

MAP_ROOT = "map"  # 2-D entities (top-down, metres)
WORLD_ROOT = "world"  # 3-D entities (right-handed, z up)


def default_blueprint() -> rrb.Blueprint:
    """Map (left, large) and 3-D view (right) above three time-series panels and the event log."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(origin=MAP_ROOT, name="map (top-down)"),
                rrb.Spatial3DView(origin=WORLD_ROOT, name="3-D"),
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
