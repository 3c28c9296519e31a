"""Lattice topology helpers several stages share (lattice, moisture, softening,
cracks): which spring is which triangle edge, and each spring's facet. Pure
numpy on the lattice's arrays; no stage imports another stage for them."""

from __future__ import annotations

import numpy as np


def triangle_springs(lattice) -> np.ndarray:
    """(T, 3) int64: spring index of triangle edge (v0,v1), (v1,v2), (v2,v0)."""
    n = lattice.n_nodes
    code = lattice.springs[:, 0].astype(np.int64) * n + lattice.springs[:, 1]
    tri = lattice.triangles.astype(np.int64)
    out = np.empty(tri.shape, dtype=np.int64)
    for c in range(3):
        a, b = tri[:, c], tri[:, (c + 1) % 3]
        q = np.minimum(a, b) * n + np.maximum(a, b)
        idx = np.searchsorted(code, q)
        out[:, c] = idx
    return out


def spring_facets(positions: np.ndarray, springs: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(M,) facet length of each spring, m: ``2 A / L``, ``A`` a third of the area
    of the triangles on either side (the dual Voronoi edge on an equilateral
    lattice, ``h / sqrt(3)``)."""
    n = len(positions)
    p = positions[triangles]
    area = 0.5 * np.abs((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                        - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    e = np.sort(e, axis=1).astype(np.int64)
    code = e[:, 0] * n + e[:, 1]
    scode = springs[:, 0].astype(np.int64) * n + springs[:, 1]
    order = np.argsort(scode, kind="stable")
    idx = order[np.searchsorted(scode, code, sorter=order)]
    share = np.bincount(idx, weights=np.tile(area / 3.0, 3), minlength=len(springs))
    d = positions[springs[:, 1]] - positions[springs[:, 0]]
    return 2.0 * share / np.hypot(d[:, 0], d[:, 1])
