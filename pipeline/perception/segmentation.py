"""Our default detector: adjacent-beam range-jump segmentation + radius-prior circle fit, merged across sensors (replaces thesis §7.2–7.3 clustering)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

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
    A segment is also split after an interior range maximum more prominent than ``cusp_m``
    over two beams on each side (two people touching in the view).
    Each merged cluster gets a geometric circle fit with a Gaussian prior on the radius
    (``radius_prior_m`` ± ``radius_prior_sigma_m``): a LIDAR only sees the near side of a person,
    so a free fit of a short arc is ill-conditioned; the prior puts the centre *behind* the arc.
    Segments longer than ``max_width_m`` or straight (minor std < ``line_std_m`` over at least
    ``line_min_width_m``) are walls, not people, and are dropped.
    """

    jump_abs_m: float = 0.12
    jump_rel: float = 3.0
    max_beam_gap: int = 2
    cusp_m: float = 0.04
    min_points: int = 3
    merge_m: float = 0.3
    radius_prior_m: float = 0.25
    radius_prior_sigma_m: float = 0.05
    noise_sigma_m: float = 0.02
    min_radius_m: float = 0.08
    max_radius_m: float = 0.6
    max_width_m: float = 1.0
    line_std_m: float = 0.012
    line_min_width_m: float = 0.3
    max_rms_m: float = 0.08
    n_iter: int = 4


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
        peak[2:-2] = (same & (r[2:-2] - r[:-4] > cfg.cusp_m) & (r[2:-2] - r[4:] > cfg.cusp_m)
                      & (r[2:-2] >= r[1:-3]) & (r[2:-2] >= r[3:-1]))
        brk |= peak[:-1]
    labels = np.concatenate([[0], np.cumsum(brk)]).astype(np.int64)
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
        th = cfg.jump_abs_m + cfg.jump_rel * min(sp.ranges_m[s0], sp.ranges_m[s1]) * sp.beam_step_rad[si]
        if gap <= cfg.max_beam_gap and dd <= th:
            labels[labels == labels[s1]] = labels[s0]
            merged = True
    if merged:
        _, labels = np.unique(labels, return_inverse=True)
        n = int(labels.max()) + 1
    return labels.astype(np.int64), n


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
):
    """Geometric circle fit per cluster with a radius prior, vectorised over clusters.

    Minimises Σ(‖p − c‖ − ρ)²/σ_n² + (ρ − ρ₀)²/σ_ρ² by a few Gauss–Newton steps from
    ``init_center[n,2]``.  Returns ``center[n,2]``, ``radius[n]``, ``rms[n]``.
    """
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    order, counts, starts = _sorted_groups(labels, n)
    pts = points[order]
    lab = labels[order]
    nz = counts > 0
    starts_nz = starts[nz]
    c = np.array(init_center, dtype=float, copy=True)
    rho = np.full(n, cfg.radius_prior_m)
    lam = (cfg.noise_sigma_m / cfg.radius_prior_sigma_m) ** 2
    eye_reg = np.zeros((n, 3, 3))
    eye_reg[:, 2, 2] = lam
    eye_reg[:, 0, 0] = eye_reg[:, 1, 1] = 1e-9
    for _ in range(cfg.n_iter):
        dx = pts - c[lab]
        dist = np.hypot(dx[:, 0], dx[:, 1])
        dist = np.maximum(dist, 1e-9)
        ux, uy = dx[:, 0] / dist, dx[:, 1] / dist
        e = dist - rho[lab]
        # J = [-ux, -uy, -1]; accumulate JᵀJ and Jᵀe per cluster in one reduceat.
        stack = np.stack([ux * ux, ux * uy, uy * uy, ux, uy, np.ones_like(ux),
                          -ux * e, -uy * e, -e], axis=1)
        s = np.zeros((n, 9))
        s[nz] = np.add.reduceat(stack, starts_nz, axis=0)
        a = np.empty((n, 3, 3))
        a[:, 0, 0], a[:, 0, 1], a[:, 1, 1] = s[:, 0], s[:, 1], s[:, 2]
        a[:, 1, 0] = s[:, 1]
        a[:, 0, 2] = a[:, 2, 0] = s[:, 3]
        a[:, 1, 2] = a[:, 2, 1] = s[:, 4]
        a[:, 2, 2] = s[:, 5]
        a += eye_reg
        g = np.stack([s[:, 6], s[:, 7], s[:, 8] - lam * (rho - cfg.radius_prior_m)], axis=1)
        try:
            delta = np.linalg.solve(a, g[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            delta = np.zeros((n, 3))
        delta = np.where(np.isfinite(delta), delta, 0.0)
        # g = Jᵀe + Λ(θ − θ₀); the Gauss–Newton step is θ ← θ − A⁻¹g.
        c = c - delta[:, :2]
        rho = np.clip(rho - delta[:, 2], cfg.min_radius_m, cfg.max_radius_m)
    dx = pts - c[lab]
    e = np.hypot(dx[:, 0], dx[:, 1]) - rho[lab]
    rms = np.sqrt(np.bincount(lab, weights=e * e, minlength=n) / np.maximum(counts, 1))
    return c, rho, rms


def detect_segments(sp: ScanPoints, cfg: SegmentationConfig = SegmentationConfig()) -> Detections:
    """Detect round obstacles (people) in ``sp``: segment, reject walls, merge, fit circles."""
    m = len(sp)
    if m == 0:
        return Detections.empty()
    labels, n = segment_labels(sp, cfg)
    p = sp.points
    cnt = np.bincount(labels, minlength=n).astype(float)
    sx = np.bincount(labels, weights=p[:, 0], minlength=n)
    sy = np.bincount(labels, weights=p[:, 1], minlength=n)
    mx, my = sx / cnt, sy / cnt
    dx, dy = p[:, 0] - mx[labels], p[:, 1] - my[labels]
    cxx = np.bincount(labels, weights=dx * dx, minlength=n) / cnt
    cxy = np.bincount(labels, weights=dx * dy, minlength=n) / cnt
    cyy = np.bincount(labels, weights=dy * dy, minlength=n) / cnt
    half = 0.5 * (cxx + cyy)
    rad = np.sqrt(np.maximum(0.25 * (cxx - cyy) ** 2 + cxy * cxy, 0.0))
    l1, l2 = half + rad, np.maximum(half - rad, 0.0)
    width = np.sqrt(12.0 * l1)  # length of a straight segment with this spread
    is_line = (cnt >= 5) & (width > cfg.line_min_width_m) & (np.sqrt(l2) < cfg.line_std_m)
    # Segment origin = the sensor of its first point.
    first = np.full(n, m, np.int64)
    np.minimum.at(first, labels, np.arange(m))
    org = sp.origins[sp.sensor[first]]
    keep = (cnt >= cfg.min_points) & (width <= cfg.max_width_m) & ~is_line
    if not keep.any():
        return Detections.empty()
    # Initial centre: the arc's mean pushed away from the sensor by the prior radius.
    ux, uy = mx - org[:, 0], my - org[:, 1]
    nrm = np.maximum(np.hypot(ux, uy), 1e-9)
    c0 = np.stack([mx + cfg.radius_prior_m * ux / nrm, my + cfg.radius_prior_m * uy / nrm], axis=1)
    kept = np.nonzero(keep)[0]
    nk = kept.shape[0]
    seg_to_k = np.full(n, -1, np.int64)
    seg_to_k[kept] = np.arange(nk)
    plab = seg_to_k[labels]
    use = plab >= 0
    pts, plab = p[use], plab[use]
    w = cnt[kept]
    center, radius, rms = fit_circles(pts, plab, nk, c0[kept], cfg)
    # Merge pieces whose fitted circles coincide (same person seen by both LIDARs, or split by
    # an occluder), then refit them together.
    if nk > 1:
        dd = np.hypot(center[:, None, 0] - center[None, :, 0], center[:, None, 1] - center[None, :, 1])
        ncomp, comp = connected_components(csr_matrix(dd < cfg.merge_m), directed=False)
        if ncomp < nk:
            ccount = np.bincount(comp, weights=w, minlength=ncomp)
            cinit = np.stack([np.bincount(comp, weights=w * center[:, 0], minlength=ncomp),
                              np.bincount(comp, weights=w * center[:, 1], minlength=ncomp)], axis=1)
            cinit /= ccount[:, None]
            plab = comp[plab]
            center, radius, rms = fit_circles(pts, plab, ncomp, cinit, cfg)
            w = ccount
    ccount = w
    ok = (rms <= cfg.max_rms_m) & np.isfinite(center).all(axis=1) & np.isfinite(radius)
    return Detections.circles(center[ok], radius[ok], n_points=ccount[ok].astype(np.int64))


def detect_segments_array(points: np.ndarray, origin=(0.0, 0.0),
                          cfg: SegmentationConfig = SegmentationConfig()) -> Detections:
    """``points[M,2]`` (angle-sorted around ``origin``) → detections; convenience for benches."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    org = np.asarray(origin, float)
    ang = np.arctan2(pts[:, 1] - org[1], pts[:, 0] - org[0])
    order = np.argsort(ang)
    pts = pts[order]
    m = pts.shape[0]
    step = 2 * np.pi / max(m, 1)
    sp = ScanPoints(points=pts, sensor=np.zeros(m, np.int64), beam=np.arange(m, dtype=np.int64),
                    ranges_m=np.hypot(pts[:, 0] - org[0], pts[:, 1] - org[1]),
                    n_beams=np.array([m]), full_circle=np.array([True]),
                    origins=org.reshape(1, 2), beam_step_rad=np.array([step]))
    return detect_segments(sp, cfg)
