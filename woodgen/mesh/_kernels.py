"""Small numba kernels of the mesh builder. Their numpy twins are in the tests
(``tests/test_mesh.py`` compares every kernel with its twin)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _pick_nb(pts, cand, tri, positions):  # pragma: no cover - compiled
    n, k = cand.shape
    best = np.empty(n, np.int64)
    w = np.empty((n, 3))
    for i in range(n):
        bs = -np.inf
        b0 = 0.0
        b1 = 0.0
        b2 = 0.0
        bj = cand[i, 0]
        for q in range(k):
            j = cand[i, q]
            ax = positions[tri[j, 0], 0]
            ay = positions[tri[j, 0], 1]
            v0x = positions[tri[j, 1], 0] - ax
            v0y = positions[tri[j, 1], 1] - ay
            v1x = positions[tri[j, 2], 0] - ax
            v1y = positions[tri[j, 2], 1] - ay
            v2x = pts[i, 0] - ax
            v2y = pts[i, 1] - ay
            den = v0x * v1y - v0y * v1x
            if not abs(den) > 1e-300:
                den = 1e-300
            l1 = (v2x * v1y - v2y * v1x) / den
            l2 = (v0x * v2y - v0y * v2x) / den
            l0 = 1.0 - l1 - l2
            s = min(min(l0, l1), l2)
            if s > bs:
                bs = s
                b0, b1, b2 = l0, l1, l2
                bj = j
        b0 = max(b0, 0.0)
        b1 = max(b1, 0.0)
        b2 = max(b2, 0.0)
        tot = b0 + b1 + b2
        best[i] = bj
        w[i, 0] = b0 / tot
        w[i, 1] = b1 / tot
        w[i, 2] = b2 / tot
    return best, w


def barycentric_pick(pts, cand, tri, positions):
    """Among candidate triangles, the one that best contains each point.

    pts (n, 2) float64 query points, m; cand (n, k) int64 candidate triangle
    indices per point (nearest first); tri (T, 3) int64 triangle node indices;
    positions (N, 2) float64 node positions, m. Returns ``best`` (n,) int64, the
    candidate with the largest smallest barycentric coordinate (a containing
    triangle if there is one; the first such on ties), and ``w`` (n, 3) its
    barycentric coordinates, negatives clamped to 0 and renormalised.
    """
    return _pick_nb(np.ascontiguousarray(pts, dtype=np.float64), np.ascontiguousarray(cand, dtype=np.int64),
                    np.ascontiguousarray(tri, dtype=np.int64),
                    np.ascontiguousarray(positions, dtype=np.float64))
