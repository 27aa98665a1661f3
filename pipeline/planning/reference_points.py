"""Shared reference points of intersecting obstacles (thesis §5.8), exact and vectorised.

The thesis (§5.8, ch. 8 Test 1) found the reference library's ``update_reference_points`` the
bottleneck ("unusable in real time", tenths of a second at 10 obstacles).  Here:

1. **Exact overlap test of every pair of ellipses**, all pairs at once.  Ellipse i is the conic
   Xᵀ Qi X ≤ 0 (X = (x, y, 1)).  Writing everything in the frame where ellipse i is the unit
   circle (an affine map preserves intersection), the characteristic polynomial
   p(λ) = det(λ Q1 − Q2) = −λ³ + c2 λ² + c1 λ + c0 always has a positive root, and the two
   ellipses are *separated* iff p has two distinct negative roots (Wang, Wang & Kim 2001;
   Wang, Choi & Kim 2006 for elliptic disks); touching ellipses (a double root) count as
   overlapping.  With three distinct real roots (discriminant Δ > 0) Descartes' rule of signs is
   exact, so "two negative roots" ⇔ Δ > 0 and the coefficient signs (−, c2, c1, c0 > 0) change
   once, i.e. not (c2 > 0 and c1 < 0).  No root finding, no sampling, no iteration.
   Bounding circles settle most pairs first (disjoint if ‖Δc‖ > a1max + a2max, overlapping if
   ‖Δc‖ ≤ a1min + a2min); only the remaining pairs pay the cubic test.
2. **Clusters** = connected components of the overlap graph (``scipy.sparse.csgraph``).
3. **One reference point per cluster**, inside the union: for every overlapping pair the
   candidate is the midpoint of the part of the centre-to-centre segment inside both ellipses
   (when the segment crosses the intersection), else a point just inside the first ellipse at
   its exit along that segment (always inside the union).  Each cluster takes the candidate that
   lies inside the most of its members (ties: the deepest).  Singletons keep their centre.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

__all__ = [
    "ellipse_matrices",
    "pairwise_overlap",
    "points_in_ellipses",
    "cluster_reference_points",
]


def ellipse_matrices(axes, angles) -> np.ndarray:
    """Shape matrices A (N, 2, 2) with (x − c)ᵀ A (x − c) ≤ 1 inside."""
    axes = np.asarray(axes, float).reshape(-1, 2)
    th = np.asarray(angles, float).reshape(-1)
    c, s = np.cos(th), np.sin(th)
    ia = 1.0 / axes[:, 0] ** 2
    ib = 1.0 / axes[:, 1] ** 2
    a = c * c * ia + s * s * ib
    b = c * s * (ia - ib)
    d = s * s * ia + c * c * ib
    return np.stack([np.stack([a, b], -1), np.stack([b, d], -1)], -2)


def points_in_ellipses(points, centers, axes, angles, tol: float = 0.0) -> np.ndarray:
    """(P, N) bool: point p inside (or on, within ``tol`` of q = 1) ellipse n."""
    pts = np.asarray(points, float).reshape(-1, 2)
    A = ellipse_matrices(axes, angles)
    d = pts[:, None, :] - np.asarray(centers, float).reshape(-1, 2)[None]
    q = (
        A[:, 0, 0] * d[..., 0] ** 2
        + 2.0 * A[:, 0, 1] * d[..., 0] * d[..., 1]
        + A[:, 1, 1] * d[..., 1] ** 2
    )
    return q <= 1.0 + tol


def _pair_overlap_exact(c1, ax1, th1, c2, ax2, th2) -> np.ndarray:
    """Exact overlap (touching counts) of ellipse pairs given as arrays (P, ...)."""
    # map ellipse 1 to the unit circle: x = c1 + R1 diag(ax1) y
    co, si = np.cos(th1), np.sin(th1)
    dc = c2 - c1
    # centre of ellipse 2 in the y frame: diag(1/ax1) R1ᵀ dc
    e0 = (co * dc[:, 0] + si * dc[:, 1]) / ax1[:, 0]
    e1 = (-si * dc[:, 0] + co * dc[:, 1]) / ax1[:, 1]
    # A' = Mᵀ A2 M, M = R1 diag(ax1); with R = R1ᵀ R2 (rotation by th2 − th1)
    dth = th2 - th1
    cr, sr = np.cos(dth), np.sin(dth)
    ia = 1.0 / ax2[:, 0] ** 2
    ib = 1.0 / ax2[:, 1] ** 2
    # B = R diag(ia, ib) Rᵀ (ellipse 2 matrix in ellipse-1-rotated frame)
    b00 = cr * cr * ia + sr * sr * ib
    b01 = cr * sr * (ia - ib)
    b11 = sr * sr * ia + cr * cr * ib
    s0, s1 = ax1[:, 0], ax1[:, 1]
    a = b00 * s0 * s0
    b = b01 * s0 * s1
    d = b11 * s1 * s1
    g1 = -(a * e0 + b * e1)
    g2 = -(b * e0 + d * e1)
    h = a * e0 * e0 + 2.0 * b * e0 * e1 + d * e1 * e1 - 1.0
    # p(λ) = det(λ diag(1, 1, −1) − Q2) = c3 λ³ + c2 λ² + c1 λ + c0
    c3 = -1.0
    c2 = a + d - h
    c1 = (d * h - g2 * g2) + (a * h - g1 * g1) - (a * d - b * b)
    c0 = a * d - b * b
    disc = (
        18.0 * c3 * c2 * c1 * c0
        - 4.0 * c2**3 * c0
        + c2 * c2 * c1 * c1
        - 4.0 * c3 * c1**3
        - 27.0 * c3 * c3 * c0 * c0
    )
    # relative threshold: Δ is a degree-4 form in the coefficients
    scale = (np.abs(c2) + np.abs(c1) + np.abs(c0) + 1.0) ** 4
    three_real = disc > 1e-14 * scale
    one_change = ~((c2 > 0.0) & (c1 < 0.0))
    separated = three_real & one_change
    return ~separated


def pairwise_overlap(centers, axes, angles) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact overlap of all pairs i < j: returns (i, j, overlaps) with ``overlaps`` bool (P,)."""
    centers = np.asarray(centers, float).reshape(-1, 2)
    axes = np.asarray(axes, float).reshape(-1, 2)
    angles = np.asarray(angles, float).reshape(-1)
    n = centers.shape[0]
    ii, jj = np.triu_indices(n, 1)
    if ii.size == 0:
        return ii, jj, np.zeros(0, dtype=bool)
    dist = np.hypot(*(centers[jj] - centers[ii]).T)
    amax = axes.max(axis=1)
    amin = axes.min(axis=1)
    surely_apart = dist > amax[ii] + amax[jj]
    surely_touch = dist <= amin[ii] + amin[jj]
    overlaps = surely_touch.copy()
    todo = np.flatnonzero(~surely_apart & ~surely_touch)
    if todo.size:
        a, b = ii[todo], jj[todo]
        overlaps[todo] = _pair_overlap_exact(
            centers[a], axes[a], angles[a], centers[b], axes[b], angles[b]
        )
    return ii, jj, overlaps


def _components(n: int, ei: np.ndarray, ej: np.ndarray) -> np.ndarray:
    """Connected-component labels (0..K-1, ordered by smallest member) of an undirected graph.

    Small graphs: transitive closure by repeated boolean squaring of the adjacency matrix
    (⌈log2 n⌉ tiny matmuls, no Python loop over nodes or edges); large graphs:
    ``scipy.sparse.csgraph.connected_components``.
    """
    if n > _CLOSURE_MAX_N:
        from scipy.sparse import coo_matrix  # scipy.sparse costs a second to import
        from scipy.sparse.csgraph import connected_components

        graph = coo_matrix((np.ones(ei.size), (ei, ej)), shape=(n, n))
        _, labels = connected_components(graph, directed=False)
        return labels.astype(np.int64)
    reach = np.eye(n)
    reach[ei, ej] = 1.0
    reach[ej, ei] = 1.0
    for _ in range(int(np.ceil(np.log2(max(n, 2)))) + 1):
        nxt = np.minimum(reach @ reach, 1.0)
        if np.array_equal(nxt, reach):
            break
        reach = nxt
    root = np.argmax(reach > 0.0, axis=1)  # smallest member of the component
    _, labels = np.unique(root, return_inverse=True)
    return labels.astype(np.int64)


_CLOSURE_MAX_N = 96


def cluster_reference_points(centers, axes, angles) -> Tuple[np.ndarray, np.ndarray]:
    """Shared reference point per cluster of overlapping ellipses (see module docstring).

    ``centers``/``axes`` (N, 2) (semi-axes, margins included), ``angles`` (N,).  Returns
    ``reference_points`` (N, 2) (members of a cluster share one point, which lies inside the
    union of the cluster) and ``cluster_labels`` (N,) int.
    """
    centers = np.asarray(centers, float).reshape(-1, 2)
    axes = np.asarray(axes, float).reshape(-1, 2)
    angles = np.asarray(angles, float).reshape(-1)
    n = centers.shape[0]
    refs = centers.copy()
    if n < 2:
        return refs, np.zeros(n, dtype=np.int64)
    ii, jj, ov = pairwise_overlap(centers, axes, angles)
    if not np.any(ov):
        return refs, np.arange(n, dtype=np.int64)
    ei, ej = ii[ov], jj[ov]
    labels = _components(n, ei, ej)

    # candidate point per overlapping edge on the centre-to-centre segment
    A = ellipse_matrices(axes, angles)
    a00, a01, a11 = A[:, 0, 0], A[:, 0, 1], A[:, 1, 1]
    dx, dy = (centers[ej] - centers[ei]).T
    qa = a00[ei] * dx * dx + 2.0 * a01[ei] * dx * dy + a11[ei] * dy * dy
    qb = a00[ej] * dx * dx + 2.0 * a01[ej] * dx * dy + a11[ej] * dy * dy
    t1 = np.minimum(1.0 / np.sqrt(np.maximum(qa, 1e-300)), 1.0)  # exit of ellipse i
    t2 = np.maximum(1.0 - 1.0 / np.sqrt(np.maximum(qb, 1e-300)), 0.0)  # entry of ellipse j
    crosses = t2 <= t1
    t = np.where(crosses, 0.5 * (t1 + t2), 0.999 * t1)
    cand = centers[ei] + t[:, None] * np.stack([dx, dy], 1)
    depth = np.where(crosses, t1 - t2, -1.0)
    px = cand[:, 0:1] - centers[:, 0]
    py = cand[:, 1:2] - centers[:, 1]
    inside = a00 * px * px + 2.0 * a01 * px * py + a11 * py * py <= 1.0 + 1e-9  # (P, N)
    lab_e = labels[ei]
    count = np.sum(inside & (labels[None, :] == lab_e[:, None]), axis=1)
    # best candidate per cluster: max count, then max depth (lexsort: last key primary)
    order = np.lexsort((depth, count, lab_e))
    lo = lab_e[order]
    last = np.r_[lo[1:] != lo[:-1], True]
    best = order[last]
    k = labels.max() + 1
    cluster_point = np.zeros((k, 2))
    has = np.zeros(k, dtype=bool)
    cluster_point[lab_e[best]] = cand[best]
    has[lab_e[best]] = True
    member = has[labels]
    refs[member] = cluster_point[labels[member]]
    return refs, labels
