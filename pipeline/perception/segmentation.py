"""Our default detector: adjacent-beam range-jump segmentation + radius-prior circle fit, merged across sensors (replaces thesis §7.2–7.3 clustering)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from pipeline.perception.common import Detections
from pipeline.perception.scan_points import ScanPoints

__all__ = [
    "SegmentationConfig",
    "segment_labels",
    "fit_circles",
    "detect_segments",
    "detect_segments_array",
]


@dataclass(frozen=True)
class SegmentationConfig:
    """Parameters of the segment detector (our own method; not in the thesis).

    A break is placed between angle-consecutive points of one sensor when a beam is missing
    (more than ``max_beam_gap`` beams apart) or when their distance exceeds
    ``jump_abs_m + jump_rel * range * Δθ``.  Pieces whose initial centre guesses lie within
    ``merge_m`` are merged (same person seen by both LIDARs, or split by an occluder).
    With ``background_fragments`` a straight segment with nearer returns on both sides (a
    piece of wall between two people) is dropped too.
    A segment is also split after an interior range maximum more prominent than ``cusp_m``
    over two beams on each side (two people touching in the view).
    Each merged cluster gets a geometric circle fit with a Gaussian prior on the radius
    (``radius_prior_m`` ± ``radius_prior_sigma_m``): a LIDAR only sees the near side of a person,
    so a free fit of a short arc is ill-conditioned; the prior puts the centre *behind* the arc.
    Segments longer than ``max_width_m`` or straight (minor std < ``line_std_m`` over at least
    ``line_min_width_m``) are walls or furniture, not people: with ``emit_walls`` (default, the
    safe choice: everything the LIDAR sees is avoided) they are passed on to the planner as
    static, untracked ellipses (track_id −1, zero velocity; principal axes of the visible
    points, extended ``wall_depth_m`` behind them since only the near face is seen);
    ``emit_walls=False`` drops them.
    """

    jump_abs_m: float = field(
        default=0.12,
        metadata={
            "doc": "a segment breaks between neighbouring points further apart than jump_abs_m + jump_rel·range·Δθ: the absolute part (m)",
            "range": "[0, 10]",
        },
    )
    jump_rel: float = field(
        default=3.0,
        metadata={
            "doc": "the range-proportional part of the break distance, in beam spacings range·Δθ",
            "range": "[0, 100]",
        },
    )
    max_beam_gap: int = field(
        default=2,
        metadata={
            "doc": "a segment breaks where more than this many beams in a row are missing",
            "range": "[0, 8192]",
        },
    )
    cusp_m: float = field(
        default=0.04,
        metadata={
            "doc": "a segment splits after an interior range maximum more prominent than this over two beams each side (two people touching) (m)",
            "range": "[0, 10]",
        },
    )
    min_points: int = field(
        default=3, metadata={"doc": "segments with fewer points are dropped", "range": "[1, 8192]"}
    )
    merge_m: float = field(
        default=0.3,
        metadata={
            "doc": "pieces whose first centre guesses are within this are merged (one person seen by both LIDARs or split by an occluder) (m)",
            "range": "[0, 10]",
        },
    )
    radius_prior_m: float = field(
        default=0.25,
        metadata={
            "doc": "mean of the Gaussian radius prior of the circle fit (m)",
            "range": "(0, 5]",
        },
    )
    radius_prior_sigma_m: float = field(
        default=0.05,
        metadata={
            "doc": "standard deviation of the radius prior of the circle fit (m)",
            "range": "(0, 5]",
        },
    )
    noise_sigma_m: float = field(
        default=0.02,
        metadata={
            "doc": "range noise assumed by the circle fit; with radius_prior_sigma_m sets the prior's weight (m)",
            "range": "(0, 1]",
        },
    )
    min_radius_m: float = field(
        default=0.08,
        metadata={"doc": "fitted radii are clipped to at least this (m)", "range": "[0, 5]"},
    )
    max_radius_m: float = field(
        default=0.6,
        metadata={"doc": "fitted radii are clipped to at most this (m)", "range": "(0, 10]"},
    )
    max_width_m: float = field(
        default=1.0,
        metadata={
            "doc": "segments longer than this are walls or furniture, not people (m)",
            "range": "(0, 100]",
        },
    )
    line_std_m: float = field(
        default=0.012,
        metadata={
            "doc": "a segment whose spread across its main axis is below this is straight: a wall, not a person (m)",
            "range": "[0, 10]",
        },
    )
    line_min_width_m: float = field(
        default=0.3,
        metadata={
            "doc": "the straightness test applies to segments at least this long (m)",
            "range": "[0, 100]",
        },
    )
    max_rms_m: float = field(
        default=0.08,
        metadata={
            "doc": "circle fits with a larger RMS residual are dropped (m)",
            "range": "(0, 10]",
        },
    )
    wall_min_axis_m: float = field(
        default=0.05,
        metadata={
            "doc": "walls passed on as ellipses get semi-axes of at least this (m)",
            "range": "[0, 10]",
        },
    )
    wall_depth_m: float = field(
        default=0.2,
        metadata={
            "doc": "walls passed on as ellipses extend this far behind the visible face (m)",
            "range": "[0, 10]",
        },
    )
    background_fragments: bool = field(
        default=True,
        metadata={
            "doc": "also drop a straight segment with nearer returns on both sides (wall seen between two people)"
        },
    )
    emit_walls: bool = field(
        default=True,
        metadata={
            "doc": "walls and furniture are passed on as static untracked ellipses (false: dropped)"
        },
    )
    n_iter: int = field(
        default=2,
        metadata={"doc": "Gauss-Newton iterations of the circle fit", "range": "[0, 100]"},
    )


def segment_labels(sp: ScanPoints, cfg: SegmentationConfig = SegmentationConfig()):
    """Segment label of every point (``[M]`` int, contiguous per segment) and the count."""
    m = len(sp)
    if m == 0:
        return np.zeros(0, np.int64), 0
    p = sp.points
    sen = sp.sensor
    beam = sp.beam
    step = sp.beam_step_rad[sen]
    d = np.hypot(p[1:, 0] - p[:-1, 0], p[1:, 1] - p[:-1, 1])
    thr = cfg.jump_abs_m + cfg.jump_rel * np.minimum(sp.ranges_m[1:], sp.ranges_m[:-1]) * step[1:]
    brk = (sen[1:] != sen[:-1]) | ((beam[1:] - beam[:-1]) > cfg.max_beam_gap) | (d > thr)
    if cfg.cusp_m > 0 and m >= 5:
        # Two convex objects touching in the view (people side by side): the range profile has
        # an interior local maximum (the "valley" between them); split after it.
        r = sp.ranges_m
        peak = np.zeros(m, bool)
        same = (sen[4:] == sen[:-4]) & ((beam[4:] - beam[:-4]) <= 4 * cfg.max_beam_gap)
        peak[2:-2] = (
            same
            & (r[2:-2] - r[:-4] > cfg.cusp_m)
            & (r[2:-2] - r[4:] > cfg.cusp_m)
            & (r[2:-2] >= r[1:-3])
            & (r[2:-2] >= r[3:-1])
        )
        brk |= peak[:-1]
    labels = np.empty(m, np.int64)
    labels[0] = 0
    np.cumsum(brk, out=labels[1:])
    n = int(labels[-1]) + 1
    # Wrap-around of 360° scans: the last segment of a sensor continues its first one.
    starts = np.concatenate([[0], np.nonzero(sen[1:] != sen[:-1])[0] + 1])
    ends = np.concatenate([starts[1:] - 1, [m - 1]])
    merged = False
    for s0, s1 in zip(starts, ends):
        si = sen[s0]
        if s1 <= s0 or not sp.full_circle[si] or labels[s0] == labels[s1]:
            continue
        gap = beam[s0] + sp.n_beams[si] - beam[s1]
        dd = np.hypot(*(p[s0] - p[s1]))
        th = (
            cfg.jump_abs_m
            + cfg.jump_rel * min(sp.ranges_m[s0], sp.ranges_m[s1]) * sp.beam_step_rad[si]
        )
        if gap <= cfg.max_beam_gap and dd <= th:
            labels[labels == labels[s1]] = labels[s0]
            merged = True
    if merged:
        _, labels = np.unique(labels, return_inverse=True)
        n = int(labels.max()) + 1
    return labels.astype(np.int64), n


def _nearer_neighbours(sp: ScanPoints, cfg: SegmentationConfig):
    """Per point (in ``sp`` order): is the previous / next beam's return nearer by more than
    ``jump_abs_m`` (this point is occluded on that side)?"""
    r, sen, beam = sp.ranges_m, sp.sensor, sp.beam
    adj = (sen[1:] == sen[:-1]) & ((beam[1:] - beam[:-1]) <= cfg.max_beam_gap)
    before = np.zeros(r.shape[0])
    after = np.zeros(r.shape[0])
    before[1:] = adj & (r[:-1] < r[1:] - cfg.jump_abs_m)
    after[:-1] = adj & (r[1:] < r[:-1] - cfg.jump_abs_m)
    return before, after


def _static_ellipses(wall, p, labels, n, cxx, cxy, cyy, mx, my, org, cnt, cfg) -> Detections:
    """Ellipses covering the rejected (wide or straight) segments ``wall[n]``.

    Major axis along the principal direction, spanning the points' extent; the LIDAR sees only
    the near face, so the ellipse extends ``wall_depth_m`` behind the visible depth: its near
    vertex touches the nearest visible point.
    """
    idx = np.nonzero(wall)[0]
    if idx.size == 0:
        return Detections.empty()
    ang = 0.5 * np.arctan2(2.0 * cxy[idx], cxx[idx] - cyy[idx])
    ux, uy = np.cos(ang), np.sin(ang)
    # Normal pointing away from the sensor.
    vx, vy = -uy, ux
    flip = (mx[idx] - org[idx, 0]) * vx + (my[idx] - org[idx, 1]) * vy < 0
    vx, vy = np.where(flip, -vx, vx), np.where(flip, -vy, vy)
    sel = wall[labels]
    lab = np.full(n, -1, np.int64)
    lab[idx] = np.arange(idx.size)
    pl = lab[labels[sel]]
    q = p[sel] - np.stack([mx[idx], my[idx]], axis=1)[pl]
    pu = q[:, 0] * ux[pl] + q[:, 1] * uy[pl]
    pv = q[:, 0] * vx[pl] + q[:, 1] * vy[pl]
    k = idx.size
    umin, umax, vmin, vmax = (
        np.full(k, np.inf),
        np.full(k, -np.inf),
        np.full(k, np.inf),
        np.full(k, -np.inf),
    )
    if pl.shape[0] and (pl[1:] >= pl[:-1]).all():
        # Points grouped by segment (the usual case): one reduceat per extreme (min/max exact).
        first = np.flatnonzero(np.diff(pl)) + 1
        if first.shape[0] == k - 1:
            first = np.concatenate([[0], first])
            umin, umax = np.minimum.reduceat(pu, first), np.maximum.reduceat(pu, first)
            vmin, vmax = np.minimum.reduceat(pv, first), np.maximum.reduceat(pv, first)
        else:
            np.minimum.at(umin, pl, pu)
            np.maximum.at(umax, pl, pu)
            np.minimum.at(vmin, pl, pv)
            np.maximum.at(vmax, pl, pv)
    else:
        np.minimum.at(umin, pl, pu)
        np.maximum.at(umax, pl, pu)
        np.minimum.at(vmin, pl, pv)
        np.maximum.at(vmax, pl, pv)
    a = np.maximum(0.5 * (umax - umin), cfg.wall_min_axis_m)
    b = np.maximum(0.5 * (vmax - vmin) + 0.5 * cfg.wall_depth_m, cfg.wall_min_axis_m)
    cu = 0.5 * (umax + umin)
    cv = vmin + b
    cxw = mx[idx] + cu * ux + cv * vx
    cyw = my[idx] + cu * uy + cv * vy
    return Detections(
        center=np.stack([cxw, cyw], axis=1),
        axes_m=np.stack([a, b], axis=1),
        angle_rad=ang,
        n_points=cnt[idx].astype(np.int64),
    )


def _contiguous(labels: np.ndarray):
    """Permutation making ``labels`` non-decreasing (None if they already are)."""
    if labels.shape[0] < 2 or (labels[1:] >= labels[:-1]).all():
        return None
    return np.argsort(labels, kind="stable")


def _sorted_groups(labels, n):
    order = np.argsort(labels, kind="stable")
    counts = np.bincount(labels, minlength=n)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return order, counts, starts


def fit_circles(
    points: np.ndarray,
    labels: np.ndarray,
    n: int,
    init_center: np.ndarray,
    cfg: SegmentationConfig = SegmentationConfig(),
    n_iter: int | None = None,
):
    """Geometric circle fit per cluster with a radius prior, vectorised over clusters.

    Minimises Σ(‖p − c‖ − ρ)²/σ_n² + (ρ − ρ₀)²/σ_ρ² from ``init_center[n,2]``.  For a given
    centre the optimal radius is closed-form, ρ*(c) = (Σ dᵢ + λρ₀)/(n + λ) with
    λ = (σ_n/σ_ρ)², so we eliminate it (variable projection) and take ``n_iter`` Gauss–Newton
    steps on the centre alone: with uᵢ the unit vectors from c to the points, the reduced
    normal matrix is H = Σuuᵀ − (Σu)(Σu)ᵀ/(n + λ) and the step δ = H⁻¹ Σuᵢ(dᵢ − ρ*).
    Everything is a per-cluster sum, so all clusters are solved at once (one ``reduceat`` per
    iteration).  Returns ``center[n,2]``, ``radius[n]``, ``rms[n]``.
    """
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    n_iter = cfg.n_iter if n_iter is None else n_iter
    order = _contiguous(labels)
    counts = np.bincount(labels, minlength=n)
    nz = counts > 0
    starts_nz = (np.cumsum(counts) - counts)[nz]
    pts = points if order is None else points[order]
    lab = labels if order is None else labels[order]
    cx = np.array(init_center[:, 0], dtype=float)
    cy = np.array(init_center[:, 1], dtype=float)
    lam = (cfg.noise_sigma_m / cfg.radius_prior_sigma_m) ** 2
    cnt = counts.astype(float)
    mden = cnt + lam
    prior = lam * cfg.radius_prior_m
    px, py = pts[:, 0], pts[:, 1]
    buf = np.empty((pts.shape[0], 8))
    s = np.zeros((n, 8))
    for _ in range(n_iter):
        dx = px - cx[lab]
        dy = py - cy[lab]
        dist = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-9)
        ux = np.divide(dx, dist, out=buf[:, 3])
        uy = np.divide(dy, dist, out=buf[:, 4])
        np.multiply(ux, ux, out=buf[:, 0])
        np.multiply(ux, uy, out=buf[:, 1])
        np.multiply(uy, uy, out=buf[:, 2])
        buf[:, 5] = dist
        np.multiply(ux, dist, out=buf[:, 6])
        np.multiply(uy, dist, out=buf[:, 7])
        s[nz] = np.add.reduceat(buf, starts_nz, axis=0)
        rho = np.minimum(np.maximum((s[:, 5] + prior) / mden, cfg.min_radius_m), cfg.max_radius_m)
        sux, suy = s[:, 3], s[:, 4]
        a = s[:, 6] - rho * sux
        b = s[:, 7] - rho * suy
        h00 = s[:, 0] - sux * sux / mden
        h01 = s[:, 1] - sux * suy / mden
        h11 = s[:, 2] - suy * suy / mden
        det = h00 * h11 - h01 * h01
        inv = np.where(det > 1e-12, 1.0 / np.maximum(det, 1e-12), 0.0)
        cx = cx + (h11 * a - h01 * b) * inv
        cy = cy + (h00 * b - h01 * a) * inv
    dx = px - cx[lab]
    dy = py - cy[lab]
    dist = np.sqrt(dx * dx + dy * dy)
    rho = np.minimum(
        np.maximum((np.bincount(lab, weights=dist, minlength=n) + prior) / mden, cfg.min_radius_m),
        cfg.max_radius_m,
    )
    e = dist - rho[lab]
    rms = np.sqrt(np.bincount(lab, weights=e * e, minlength=n) / np.maximum(cnt, 1.0))
    center = np.empty((n, 2))
    center[:, 0] = cx
    center[:, 1] = cy
    return center, rho, rms


def _components(adj: np.ndarray):
    """Connected components of a small symmetric boolean adjacency matrix (label propagation)."""
    k = adj.shape[0]
    lab = np.arange(k)
    deg = adj.sum(axis=1)
    if (deg <= 1).all():  # nothing to merge
        return k, lab
    big = k + 1
    if (deg <= 2).all():  # only pairs (the usual front/rear duplicates): one step is exact
        lab = np.minimum(np.where(adj, lab[None, :], big).min(axis=1), lab)
        roots = lab == np.arange(k)
        return int(roots.sum()), (np.cumsum(roots) - 1)[lab].astype(np.int64)
    for _ in range(k):
        new = np.where(adj, lab[None, :], big).min(axis=1)
        new = np.minimum(new, lab)
        if np.array_equal(new, lab):
            break
        lab = new
    roots = lab == np.arange(k)
    remap = np.cumsum(roots) - 1
    return int(roots.sum()), remap[lab].astype(np.int64)


def detect_segments(
    sp: ScanPoints, cfg: SegmentationConfig = SegmentationConfig(), walls_out: list | None = None
) -> Detections:
    """Detect round obstacles (people) in ``sp``: segment, reject walls, merge, fit circles.

    If ``walls_out`` is a list, the rejected long/straight segments (walls, furniture) are
    appended to it as one ``Detections`` of ellipses (centre = mean, semi-axes √3·σ along the
    principal axes, at least ``wall_min_axis_m``), so a caller can avoid them untracked.
    """
    m = len(sp)
    if m == 0:
        if walls_out is not None:
            walls_out.append(Detections.empty())
        return Detections.empty()
    labels, n = segment_labels(sp, cfg)
    p = sp.points
    sensor = sp.sensor
    order = _contiguous(labels)  # only when a segment wraps around ±π
    if order is not None:
        p, labels, sensor = p[order], labels[order], sensor[order]
    starts = np.concatenate([[0], np.nonzero(labels[1:] != labels[:-1])[0] + 1])
    cnt = np.empty(starts.shape[0])
    cnt[:-1] = starts[1:] - starts[:-1]
    cnt[-1] = m - starts[-1]
    # Per-segment moments in one pass (centred on the first point for conditioning).
    ref = p[0]
    q = p - ref
    mom = np.empty((m, 5))
    mom[:, 0], mom[:, 1] = q[:, 0], q[:, 1]
    np.multiply(q[:, 0], q[:, 0], out=mom[:, 2])
    np.multiply(q[:, 0], q[:, 1], out=mom[:, 3])
    np.multiply(q[:, 1], q[:, 1], out=mom[:, 4])
    sm = np.add.reduceat(mom, starts, axis=0) / cnt[:, None]
    qx, qy = sm[:, 0], sm[:, 1]
    cxx = np.maximum(sm[:, 2] - qx * qx, 0.0)
    cxy = sm[:, 3] - qx * qy
    cyy = np.maximum(sm[:, 4] - qy * qy, 0.0)
    mx, my = qx + ref[0], qy + ref[1]
    half = 0.5 * (cxx + cyy)
    rad = np.sqrt(np.maximum(0.25 * (cxx - cyy) ** 2 + cxy * cxy, 0.0))
    l1, l2 = half + rad, np.maximum(half - rad, 0.0)
    width = np.sqrt(12.0 * l1)  # length of a straight segment with this spread
    is_line = (cnt >= 5) & (width > cfg.line_min_width_m) & (np.sqrt(l2) < cfg.line_std_m)
    # Segment origin = the sensor of its first point.
    org = sp.origins[sensor[starts]]  # a segment never spans two sensors
    keep = (cnt >= cfg.min_points) & (width <= cfg.max_width_m) & ~is_line
    if cfg.background_fragments and m > 2:
        # A straight fragment with nearer returns on both sides is background (a piece of wall
        # seen between two people), not an object.
        nb_, nf_ = _nearer_neighbours(sp, cfg)
        if order is not None:
            nb_, nf_ = nb_[order], nf_[order]
        occl = (np.bincount(labels, weights=nb_, minlength=n) > 0) & (
            np.bincount(labels, weights=nf_, minlength=n) > 0
        )
        keep &= ~(occl & (np.sqrt(l2) < cfg.line_std_m))
    if walls_out is not None:
        walls_out.append(
            _static_ellipses(
                (cnt >= cfg.min_points) & ~keep, p, labels, n, cxx, cxy, cyy, mx, my, org, cnt, cfg
            )
        )
    if not keep.any():
        return Detections.empty()
    # Initial centre: the arc's mean pushed away from the sensor by the prior radius.
    ux, uy = mx - org[:, 0], my - org[:, 1]
    nrm = np.maximum(np.hypot(ux, uy), 1e-9)
    c0 = np.empty((mx.shape[0], 2))
    c0[:, 0] = mx + cfg.radius_prior_m * ux / nrm
    c0[:, 1] = my + cfg.radius_prior_m * uy / nrm
    kept = np.nonzero(keep)[0]
    nk = kept.shape[0]
    seg_to_k = np.full(n, -1, np.int64)
    seg_to_k[kept] = np.arange(nk)
    plab = seg_to_k[labels]
    use = plab >= 0
    pts, plab = p[use], plab[use]
    w = cnt[kept].astype(float)  # point counts, as weights
    centers = c0[kept]
    # Merge pieces of the same object (seen by both LIDARs, or split by an occluder) and fit
    # them together.  Pass 1 merges on the initial guesses (the LIDAR duplicates), pass 2 on
    # the fitted centres (occlusion splits, whose guesses are off sideways); we refit only if
    # pass 2 merged something.
    center: Optional[np.ndarray] = None
    radius = rms = np.zeros(0)
    for _pass in range(2):
        k = centers.shape[0]
        if k > 1:
            dd = np.hypot(
                centers[:, None, 0] - centers[None, :, 0], centers[:, None, 1] - centers[None, :, 1]
            )
            ncomp, comp = _components(dd < cfg.merge_m)
        else:
            ncomp, comp = k, np.zeros(k, np.int64)
        if center is not None and ncomp == k:
            break
        if ncomp < k:
            ccount = np.bincount(comp, weights=w, minlength=ncomp)
            cinit = (
                np.stack(
                    [
                        np.bincount(comp, weights=w * centers[:, 0], minlength=ncomp),
                        np.bincount(comp, weights=w * centers[:, 1], minlength=ncomp),
                    ],
                    axis=1,
                )
                / ccount[:, None]
            )
            plab = comp[plab]
            w = ccount
        else:
            cinit = centers
        center, radius, rms = fit_circles(pts, plab, ncomp, cinit, cfg)
        centers = center
    ccount = w
    if center is None:  # no pass ran (range(2) always runs: keeps the type checker informed)
        return Detections.empty()
    ok = (rms <= cfg.max_rms_m) & np.isfinite(center).all(axis=1) & np.isfinite(radius)
    return Detections.circles(center[ok], radius[ok], n_points=ccount[ok].astype(np.int64))


def detect_segments_array(
    points: np.ndarray, origin=(0.0, 0.0), cfg: SegmentationConfig = SegmentationConfig()
) -> Detections:
    """``points[M,2]`` (angle-sorted around ``origin``) → detections; convenience for benches."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    org = np.asarray(origin, float)
    ang = np.arctan2(pts[:, 1] - org[1], pts[:, 0] - org[0])
    order = np.argsort(ang)
    pts = pts[order]
    m = pts.shape[0]
    step = 2 * np.pi / max(m, 1)
    sp = ScanPoints(
        points=pts,
        sensor=np.zeros(m, np.int64),
        beam=np.arange(m, dtype=np.int64),
        ranges_m=np.hypot(pts[:, 0] - org[0], pts[:, 1] - org[1]),
        n_beams=np.array([m]),
        full_circle=np.array([True]),
        origins=org.reshape(1, 2),
        beam_step_rad=np.array([step]),
    )
    return detect_segments(sp, cfg)
