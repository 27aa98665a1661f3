"""Pedestrians' path efficiency from logged trajectories (pure numpy, vectorised over time).

**Path efficiency** of a pedestrian: straight-line distance first → last position divided by the
travelled path length (1 = straight), per track; NaN for tracks shorter than ``min_path_m``
(people standing still).  With ``ids`` a replayed body reused by several people gives one track
per person.

Shapes: T steps, P pedestrians; absent pedestrians are NaN rows (as in ``CrowdContext``).  The
per-step episode metrics (clearances, discomfort, crowd density) are defined once, in
``experiments.metrics.StepMeter``.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

__all__ = ["path_efficiency"]


def path_efficiency(
    trajectories: np.ndarray, ids: Optional[np.ndarray] = None, min_path_m: float = 0.5
) -> np.ndarray:
    """Straight-line / travelled distance per track (see module docstring) → (tracks,)."""
    x = np.asarray(trajectories, dtype=float)
    t, p = x.shape[0], x.shape[1]
    ok = np.all(np.isfinite(x), axis=-1)
    lab = np.where(ok, 0, -1) if ids is None else np.where(ok, np.asarray(ids).reshape(t, p), -1)
    # Track key per (column, id); steps count only between consecutive samples of the same track.
    same = ok[1:] & ok[:-1] & (lab[1:] == lab[:-1])
    step = np.where(same, np.linalg.norm(np.diff(x, axis=0), axis=-1), 0.0)
    cols = np.broadcast_to(np.arange(p), (t, p))
    key = np.where(ok, cols.astype(np.int64) * (1 << 32) + lab.astype(np.int64), -1)
    keys = np.unique(key[key >= 0])
    out = np.full(keys.shape[0], np.nan)
    step_key = key[1:]
    for i, k in enumerate(keys):  # one entry per track (not per step)
        mask = key == k
        rows, col = np.nonzero(mask)
        first, last = x[rows.min(), col[0]], x[rows.max(), col[0]]
        travelled = step[(step_key == k) & same].sum()
        if travelled >= min_path_m:
            out[i] = np.linalg.norm(last - first) / travelled
    return out
