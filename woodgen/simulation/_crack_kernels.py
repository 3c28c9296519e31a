"""Kernels of the crack geometry (:mod:`woodgen.simulation.cracks`): breadth-first trees of
the cracks and their local direction. numpy twins in ``tests/twins/simulation.py``."""

from __future__ import annotations

import numpy as np
import numba as nb


@nb.njit(cache=True)
def bfs_forest(indptr, indices, sources):
    """Breadth-first trees of a graph's components, one from each source (one
    source per component): neighbours are visited in CSR order, like
    ``scipy.sparse.csgraph.breadth_first_order``. Returns ``order`` (visiting
    order, component after component), ``pred`` (-1 at the roots and unvisited
    nodes), ``dist`` (hops from the root) and ``offsets`` (component c is
    ``order[offsets[c]:offsets[c + 1]]``)."""
    nv = len(indptr) - 1
    order = np.empty(nv, dtype=np.int64)
    pred = np.full(nv, -1, dtype=np.int64)
    dist = np.zeros(nv, dtype=np.int64)
    seen = np.zeros(nv, dtype=np.bool_)
    offsets = np.empty(len(sources) + 1, dtype=np.int64)
    cnt = 0
    for c in range(len(sources)):
        offsets[c] = cnt
        s = sources[c]
        seen[s] = True
        order[cnt] = s
        cnt += 1
        head = offsets[c]
        while head < cnt:
            a = order[head]
            head += 1
            for e in range(indptr[a], indptr[a + 1]):
                b = indices[e]
                if not seen[b]:
                    seen[b] = True
                    pred[b] = a
                    dist[b] = dist[a] + 1
                    order[cnt] = b
                    cnt += 1
    offsets[len(sources)] = cnt
    return order[:cnt].copy(), pred, dist, offsets

@nb.njit(cache=True)
def local_axis_cos2(mids, group, win2, radial, fallback):
    """cos^2 of the angle between a crack's local direction and the local radial
    at each broken spring: the principal axis of the midpoints ``mids`` (B, 2) of
    the same crack (``group``) within ``sqrt(win2)`` of it, from their 2x2
    covariance in closed form; ``fallback`` where fewer than 3 are near or they
    coincide. Neighbours are found on a grid of cells ``sqrt(win2)`` wide (the
    3 x 3 cells around a point hold every midpoint within the window)."""
    nb_ = mids.shape[0]
    out = np.empty(nb_)
    if nb_ == 0:
        return out
    h = np.sqrt(win2)
    x0 = mids[:, 0].min()
    y0 = mids[:, 1].min()
    cx = np.empty(nb_, dtype=np.int64)
    cy = np.empty(nb_, dtype=np.int64)
    for a in range(nb_):
        cx[a] = int((mids[a, 0] - x0) / h)
        cy[a] = int((mids[a, 1] - y0) / h)
    ny = cy.max() + 3
    key = (cx + 1) * ny + (cy + 1)
    order = np.argsort(key, kind="mergesort")
    skey = key[order]
    for a in range(nb_):
        px = mids[a, 0]
        py = mids[a, 1]
        cnt = 0.0
        sx = 0.0
        sy = 0.0
        sxx = 0.0
        syy = 0.0
        sxy = 0.0
        for ddx in range(-1, 2):
            for ddy in range(-1, 2):
                kk = (cx[a] + 1 + ddx) * ny + (cy[a] + 1 + ddy)
                lo = np.searchsorted(skey, kk)
                for q in range(lo, nb_):
                    if skey[q] != kk:
                        break
                    b = order[q]
                    if group[b] != group[a]:
                        continue
                    dx = mids[b, 0] - px
                    dy = mids[b, 1] - py
                    if dx * dx + dy * dy <= win2:
                        cnt += 1.0
                        sx += dx
                        sy += dy
                        sxx += dx * dx
                        syy += dy * dy
                        sxy += dx * dy
        cxx = sxx - sx * sx / cnt
        cyy = syy - sy * sy / cnt
        cxy = sxy - sx * sy / cnt
        if cnt < 3.0 or cxx + cyy <= 0.0:
            out[a] = fallback[a]
            continue
        phi = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
        c = np.cos(phi) * radial[a, 0] + np.sin(phi) * radial[a, 1]
        out[a] = c * c
    return out
