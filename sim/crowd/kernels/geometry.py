"""Scalar geometry shared by the compiled crowd kernels (same arithmetic as the numpy helpers)."""

from __future__ import annotations

from numba import njit

EPS = 1e-9  # crowd_models.social_force._EPS
SEG_EPS = 1e-12  # closest_on_segment's degenerate-segment threshold


@njit(cache=True)
def closest_point(px, py, ax, ay, bx, by):
    """``closest_on_segment`` for one point (same arithmetic)."""
    abx = bx - ax
    aby = by - ay
    denom = abx * abx + aby * aby
    t = ((px - ax) * abx + (py - ay) * aby) / max(denom, SEG_EPS)
    if not denom > SEG_EPS:
        t = 0.0
    t = min(max(t, 0.0), 1.0)
    return ax + t * abx, ay + t * aby


@njit(cache=True)
def unit_or_x(dx, dy, dist):
    """``unit``: d / |d|, or +x for coincident centres."""
    if dist > EPS:
        return dx / dist, dy / dist
    return 1.0, 0.0
