"""The footprint speed governor (ours; the thesis has none): a command (v, ω) scaled down so that
no point of the robot's real outline approaches a person faster than a rate times the gap.

The thesis models the robot as a disc of r_robot = 0.3 m inside the obstacles' enlargement
(Eq. 8.4); Qolo's outline is a 0.8 m × 1.35 m capsule that reaches 0.9 m behind the wheel axle
(:data:`pipeline.types.QOLO_FOOTPRINT`), so a turn on the spot swings its rear through people the
planner thinks are clear.  For each obstacle capsule i the governor takes the footprint point q_i
nearest to it and the obstacle's axis point p_i nearest to q_i, the gap h_i = ‖p_i − q_i‖ − R_f −
r_i (r_i the obstacle's radius without the planner's enlargement r_robot + ε_safe) and the
approach speed of q_i, a_i = (v t + ω ẑ × (q_i − c)) · (p_i − q_i)/‖p_i − q_i‖ (t the heading, c
the reference point), linear in (v, ω).  The command becomes s (v, ω) with the largest s ∈ [0, 1]
such that s a_i ≤ α max(h_i, 0) for all i — a first-order control-barrier condition (Ames et al.
2019) on the footprint, which keeps the path's curvature and only slows along it.  The obstacles'
own motion is left out on purpose: the robot answers for its own approach speed (the at-fault
rule of ``experiments.social_metrics``), and counting a crosser's walk would stop the robot in
front of everyone who crosses (the freezing-robot problem).
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

from crowd_models.social_force import closest_on_segment
from pipeline.policy.common import Capsules
from pipeline.types import Footprint

__all__ = ["footprint_speed_scale"]


def footprint_speed_scale(
    pose: np.ndarray,
    v_mps: float,
    omega_radps: float,
    caps: Capsules,
    obstacle_radius: np.ndarray,
    footprint: Footprint,
    rate_per_s: float,
) -> Tuple[float, float]:
    """(s, the smallest gap h_i in metres) for the command (v, ω); s = 1 when nothing bounds it,
    always finite in [0, 1].

    ``obstacle_radius`` (K,) is each capsule's radius without the planner's enlargement.
    """
    if len(caps) == 0 or not (np.all(np.isfinite(pose)) and np.isfinite(v_mps + omega_radps)):
        return 1.0, float("inf")
    finite = (
        np.isfinite(caps.a).all(axis=1)
        & np.isfinite(caps.b).all(axis=1)
        & np.isfinite(caps.radius)
        & np.isfinite(obstacle_radius)
    )
    if not finite.all():  # perception sanitises obstacles; this is the last line: stop
        return 0.0, float("nan")
    seg = footprint.segment(pose)
    fa, fb = seg[0][None], seg[1][None]
    # nearest points of the two segments: the obstacle axis point nearest the robot's reference
    # point, the footprint point nearest that, then the obstacle point nearest that (one
    # alternation: exact for discs, within millimetres for people's short capsules)
    p = closest_on_segment(np.asarray(pose[:2], float)[None], caps.a, caps.b)
    q = closest_on_segment(p, fa, fb)
    p = closest_on_segment(q, caps.a, caps.b)
    d = p - q
    dist = np.hypot(d[:, 0], d[:, 1])
    u = d / np.maximum(dist, 1e-9)[:, None]
    h = dist - footprint.radius_m - obstacle_radius
    r = q - np.asarray(pose[:2], float)[None]
    heading = np.array([np.cos(pose[2]), np.sin(pose[2])])
    approach = v_mps * (u @ heading) + omega_radps * (u[:, 1] * r[:, 0] - u[:, 0] * r[:, 1])
    h_min = float(h.min())
    closing = approach > 1e-9
    if not closing.any():
        return 1.0, h_min
    bound = rate_per_s * np.maximum(h[closing], 0.0) / approach[closing]
    return float(np.clip(bound.min(), 0.0, 1.0)), h_min
