"""Numpy twins of the mesh stage's numba kernels (woodgen/mesh/_kernels.py)."""

import numpy as np


def barycentric_pick_np(pts, cand, tri, positions):
    """Among candidate triangles, the one that best contains each point.

    Parameters
    ----------
    pts : (n, 2) float64
        Query points, m.
    cand : (n, k) int64
        Candidate triangle indices per point (nearest first).
    tri : (T, 3) int64
        Triangle node indices.
    positions : (N, 2) float64
        Node positions, m.

    Returns
    -------
    best : (n,) int64
        The candidate with the largest smallest barycentric coordinate (a
        containing triangle if there is one; the first such on ties).
    w : (n, 3) float64
        Its barycentric coordinates, negatives clamped to 0 and renormalised.
    """
    t = tri[cand]  # (n, k, 3)
    a, b, c = positions[t[..., 0]], positions[t[..., 1]], positions[t[..., 2]]
    v0x, v0y = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    v1x, v1y = c[..., 0] - a[..., 0], c[..., 1] - a[..., 1]
    v2x, v2y = pts[:, None, 0] - a[..., 0], pts[:, None, 1] - a[..., 1]
    den = v0x * v1y - v0y * v1x
    den = np.where(np.abs(den) > 1e-300, den, 1e-300)
    l1 = (v2x * v1y - v2y * v1x) / den
    l2 = (v0x * v2y - v0y * v2x) / den
    l0 = 1.0 - l1 - l2
    score = np.minimum(np.minimum(l0, l1), l2)
    k = np.argmax(score, axis=1)
    rows = np.arange(len(pts))
    w = np.stack([l0[rows, k], l1[rows, k], l2[rows, k]], axis=1)
    w = np.clip(w, 0.0, None)
    w /= w.sum(axis=1, keepdims=True)
    return cand[rows, k], w
