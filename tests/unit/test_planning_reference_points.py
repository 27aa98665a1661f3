"""Exact ellipse overlap tests and shared reference points of clusters (§5.8)."""

from __future__ import annotations

import numpy as np

from pipeline.planning import cluster_reference_points, pairwise_overlap
from pipeline.planning.reference_points import _pair_overlap_exact, ellipse_matrices, points_in_ellipses


def _dense_overlap(c1, a1, t1, c2, a2, t2, n=4000):
    """Sampling check: boundary of 1 inside 2, or either centre inside the other."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    out = []
    A1 = ellipse_matrices(a1, t1)
    A2 = ellipse_matrices(a2, t2)
    for k in range(len(c1)):
        R = np.array([[np.cos(t1[k]), -np.sin(t1[k])], [np.sin(t1[k]), np.cos(t1[k])]])
        pts = np.stack([a1[k, 0] * np.cos(th), a1[k, 1] * np.sin(th)], 1) @ R.T + c1[k]
        d = pts - c2[k]
        q = np.einsum("ni,ij,nj->n", d, A2[k], d)
        d0 = c1[k] - c2[k]
        d1 = c2[k] - c1[k]
        out.append((q.min(), d0 @ A2[k] @ d0 <= 1 or d1 @ A1[k] @ d1 <= 1))
    return out


def test_exact_overlap_agrees_with_dense_sampling():
    rng = np.random.default_rng(7)
    P = 600
    c1, c2 = rng.uniform(-2, 2, (P, 2)), rng.uniform(-2, 2, (P, 2))
    a1, a2 = rng.uniform(0.1, 1.5, (P, 2)), rng.uniform(0.1, 1.5, (P, 2))
    t1, t2 = rng.uniform(-3, 3, P), rng.uniform(-3, 3, P)
    exact = _pair_overlap_exact(c1, a1, t1, c2, a2, t2)
    checked = 0
    for k, (qmin, contained) in enumerate(_dense_overlap(c1, a1, t1, c2, a2, t2)):
        if contained:
            assert exact[k]
        elif qmin < 0.999:
            assert exact[k], k
        elif qmin > 1.001:  # sampled boundary clearly outside: disjoint
            assert not exact[k], k
        else:
            continue  # near-touching: sampling is not precise enough to judge
        checked += 1
    assert checked > 590
    assert 0.1 < exact.mean() < 0.9


def test_overlap_of_circles_and_touching_cases():
    c = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [2.0, 0.0]])
    ax = np.array([[0.5, 0.5], [0.5, 0.5], [0.4, 0.4], [0.59, 0.59]])
    i, j, ov = pairwise_overlap(c, ax, np.zeros(4))
    got = {(a, b): o for a, b, o in zip(i, j, ov)}
    assert got[(0, 1)]  # touching counts as overlapping
    assert not got[(0, 2)] and not got[(1, 2)]
    assert got[(1, 3)]  # distance 1 < 0.5 + 0.59
    assert not got[(2, 3)]  # distance 1 > 0.4 + 0.59
    assert not got[(0, 3)]


def test_thin_crossing_ellipses_overlap_without_containing_centres():
    c = np.array([[0.0, 0.0], [2.0, 2.0]])
    ax = np.array([[2.5, 0.1], [2.5, 0.1]])
    ang = np.array([0.0, np.pi / 2])  # a horizontal and a vertical bar crossing near (2, 0)
    _, _, ov = pairwise_overlap(c, ax, ang)
    assert ov[0]
    ang2 = np.array([0.0, 0.0])  # both horizontal, 2 apart vertically: disjoint
    _, _, ov2 = pairwise_overlap(c, ax, ang2)
    assert not ov2[0]


def test_shared_reference_point_lies_inside_union_of_every_cluster():
    rng = np.random.default_rng(11)
    for trial in range(30):
        n = int(rng.integers(2, 25))
        c = rng.uniform(-3, 3, (n, 2))
        ax = rng.uniform(0.1, 1.0, (n, 2))
        ang = rng.uniform(-3, 3, n)
        refs, labels = cluster_reference_points(c, ax, ang)
        inside = points_in_ellipses(refs, c, ax, ang, tol=1e-9)  # (N, N)
        _, _, ov = pairwise_overlap(c, ax, ang)
        for lab in np.unique(labels):
            members = np.flatnonzero(labels == lab)
            assert np.all(refs[members] == refs[members[0]])  # one shared point
            assert inside[members[0], members].any()  # inside the union of the cluster
        # clusters are exactly the connected components of the exact overlap graph
        i, j, ov = pairwise_overlap(c, ax, ang)
        for a, b, o in zip(i, j, ov):
            if o:
                assert labels[a] == labels[b]


def test_pair_reference_point_is_inside_both_when_segment_crosses_intersection():
    c = np.array([[0.0, 0.0], [1.2, 0.0], [10.0, 0.0]])
    ax = np.array([[1.0, 0.5], [0.5, 0.5], [0.3, 0.3]])
    refs, labels = cluster_reference_points(c, ax, np.zeros(3))
    assert labels[0] == labels[1] != labels[2]
    assert points_in_ellipses(refs[:1], c[:2], ax[:2], np.zeros(2)).all()
    np.testing.assert_array_equal(refs[2], c[2])


def test_connected_components_match_scipy_csgraph():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from pipeline.planning.reference_points import _components

    rng = np.random.default_rng(0)
    for n in (2, 5, 17, 60, 120):
        for _ in range(10):
            m = int(rng.integers(0, 2 * n))
            ei, ej = rng.integers(0, n, m), rng.integers(0, n, m)
            _, ref = connected_components(coo_matrix((np.ones(m), (ei, ej)), shape=(n, n)), directed=False)
            np.testing.assert_array_equal(_components(n, ei, ej), ref)


def test_baseline_sampling_search_finds_same_clusters_on_clear_cases():
    from pipeline.planning.baseline import sampling_reference_points

    c = np.array([[0.0, 0.0], [0.8, 0.0], [5.0, 5.0], [5.5, 5.2], [9.0, 0.0]])
    ax = np.full((5, 2), 0.5)
    _, lab_ours = cluster_reference_points(c, ax, np.zeros(5))
    _, lab_base = sampling_reference_points(c, ax, np.zeros(5))
    # same partition (labels may be permuted)
    assert len({(a, b) for a, b in zip(lab_ours, lab_base)}) == len(set(lab_ours)) == 3
