"""The simulation's lattice sampled at mesh points: point location in its deformed
triangles, the pith node, and the wood attributes interpolated at each vertex
(radius_norm, ring position and phase, heartwood, the Section a crack opened)."""

from __future__ import annotations

import weakref

import numpy as np

from ._kernels import barycentric_pick
from .labels import CRACK


class _Locator:
    """Point location in the lattice's triangles, for any deformed configuration.

    A KD-tree of the Section-0 triangle centroids is built once per lattice; a
    query point of Section k is first taken back to the Section-0 frame by the
    best-fit affine map of Section k's nodes onto Section 0's (the shrinkage), the
    nearest candidate triangles are found there, and the barycentric coordinates
    are computed with Section k's deformed triangles. A point inside no candidate
    (outside the outline by rounding) takes the best candidate, clamped.
    """

    K = 12

    def __init__(self, lattice):
        from scipy.spatial import cKDTree

        self.tri = np.asarray(lattice.triangles, dtype=np.int64)
        self.p0 = np.asarray(lattice.positions, float)
        self.tree = cKDTree(self.p0[self.tri].mean(axis=1))

    def locate(self, pts: np.ndarray, positions: np.ndarray, k: int | None = None):
        """(triangle (n,), barycentric weights (n, 3)) of points (n, 2) in the
        lattice deformed to ``positions`` (N, 2)."""
        pts = np.asarray(pts, float)
        k = min(self.K if k is None else k, len(self.tri))
        if len(pts) == 0:
            return np.zeros(0, np.int64), np.zeros((0, 3))
        if positions is self.p0 or np.array_equal(positions, self.p0):
            ref = pts
        else:
            A = np.c_[positions, np.ones(len(positions))]
            coef, *_ = np.linalg.lstsq(A, self.p0, rcond=None)
            ref = np.c_[pts, np.ones(len(pts))] @ coef
        _, cand = self.tree.query(ref, k=k)
        cand = np.asarray(cand, dtype=np.int64).reshape(len(pts), k)
        # first candidate that contains the point, else the one it is least outside of
        return barycentric_pick(pts, cand, self.tri, positions)


_LOCATORS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _locator(lattice) -> _Locator:
    loc = _LOCATORS.get(lattice)
    if loc is None:
        loc = _Locator(lattice)
        _LOCATORS[lattice] = loc
    return loc


def _pith_node(lattice) -> int:
    return int(np.argmin(lattice.radius))


def _lattice_attributes(lat, pos: np.ndarray, uvx: np.ndarray, cracks, vlabel: np.ndarray,
                        vcrack: np.ndarray):
    """Attributes from the deformed lattice at each vertex: radius_norm, ring
    position, heartwood, ring phase, and the Section its crack opened (-1 off cracks)."""
    tri, w = _locator(lat).locate(uvx[:, 0:2], pos)
    corners = lat.triangles[tri]
    rn = (lat.radius_norm[corners] * w).sum(axis=1)
    ringpos = ((lat.ring_index[corners] + lat.ring_phase[corners]) * w).sum(axis=1)
    hwood = (lat.heartwood[corners].astype(float) * w).sum(axis=1)
    ring_phase = np.minimum(ringpos - np.floor(ringpos), np.nextafter(np.float32(1), np.float32(0)))
    opened = {int(c.id): int(c.opened_section) for c in cracks}
    crack_section = np.array([opened.get(int(c), -1) for c in vcrack], np.int32)
    crack_section[vlabel != CRACK] = -1
    return rn, ringpos, hwood, ring_phase, crack_section
