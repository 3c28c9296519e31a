"""Graded quality triangulation of the log's end faces, after the crack boolean.

manifold3d's booleans return each planar end face as whatever triangles its
polygon clipping and simplification leave: long slivers fanning out from the
boundary (91 % of end-grain triangles had an angle under 15 degrees), and from
manifold3d 4.0 on the interior vertices the prism put there (the pith, the ring
loops) are simplified away. Vertex colour interpolated over such slivers makes
radial streaks. So each end face is triangulated again here:

* the boundary of the end face (outline, the mouths of the checks that open
  through it, holes where interior cracks meet it) is taken from the boolean's
  output as it is, so every edge shared with the side or a crack wall is kept and
  the mesh stays closed; no boundary edge is split;
* interior points in layers parallel to the boundary (:func:`_layered_points`):
  each layer takes every 4th (else every 3rd, 2nd) point of the one outside it and
  moves it inward by half the new spacing, so the spacing grows 4 (3, 2) times a
  layer from the boundary's own (outline segments, check mouths, crack holes) up
  to :data:`H_MAX_FRACTION` of the radius: fine at the boundary, coarse inside,
  where the baked texture carries the detail. Taken when at least
  :data:`LAYER_QUALITY` of its triangles have every angle >= 15 degrees; on a
  disk of 256 boundary points 1.70 triangles a boundary point, against 2.72
  for the quadtree below at its coarsest;
* otherwise a sizing field gives the target edge length at each point: as fine as the
  boundary next to it and growing linearly towards the inside, up to
  :data:`H_MAX_FRACTION` of the radius (:class:`_Sizing`); interior points are the
  centres of a quadtree's leaves, each cell split while larger than the target
  size, kept clear of the boundary and the pith (:func:`_graded_points`);
* one constrained Delaunay triangulation (pythoncdt, the CDT library: MPL-2.0,
  deterministic) of the boundary, the pith and those points. No Delaunay
  refinement: Ruppert refinement to 25 degrees cascaded at the sharp crack tips
  (30,000-90,000 triangles an end face) and, capped, left the slivers;
* a hard budget: both end faces together get no more triangles than the side and
  crack walls, or :data:`MIN_BUDGET_PER_BOUNDARY_POINT` per boundary point when
  that is more (an uncracked face). The coarsest triangulation within it of good
  quality is taken: the layered points (spacing x4, x3, x2 a layer), then the
  quadtree's from the largest growth of :data:`GROWTHS` down; when none is of
  good quality, the finest quadtree that fits, then the graded points nearest the
  boundary are dropped. An end face of n boundary points and m
  interior points has about n + 2 m triangles, so two uncracked faces cannot
  hold fewer than the side's 2 n (one row of quads) without slivers: the layers
  bring them to about 1.7 n each;
* where the boolean's boundary crosses itself or its faces are flipped in the
  plane (zero-volume folds of micrometres at crack tips), its faces around them
  are kept and only the rest is triangulated again; the count of kept faces is
  returned (``meta['end_faces_kept']``);
* the new interior vertices get end-grain properties (label, planar UV).

The input order of the CDT is canonical (boundary vertices sorted by position,
interior points by position), so the result does not depend on the order in
which manifold3d emitted its mesh.
"""

from __future__ import annotations

import numpy as np

from .properties import _P_CRACK, _P_CX, _P_CY, _P_LABEL, _P_U, _P_V

#: Growth of the sizing field (target edge length gained per metre from the
#: boundary), tried in turn until the end face fits its triangle budget.
GROWTHS = (0.45, 0.7, 1.0)
#: Floor of an end face's triangle budget, per boundary point: a face with n
#: boundary points has n triangles with the pith alone (all slivers at the
#: pith), so an uncracked log, whose side has 2 n, cannot be held to the side's
#: count; it gets this many per boundary point instead.
MIN_BUDGET_PER_BOUNDARY_POINT = 3.0
#: Spacing ratios of the layered interior points (:func:`_layered_points`), tried
#: in turn (coarsest first), then the quadtree's graded points from the largest of
#: :data:`GROWTHS` down: the first triangulation within the budget with at least
#: :data:`LAYER_QUALITY` of its triangles of every angle >= :data:`QUALITY_ANGLE`
#: is taken. On a disk of 256 boundary points: 1.70 / 2.02 / 2.80 triangles per
#: boundary point (99 / 100 / 100 % good), against 2.72 for the quadtree at growth
#: 1.0; on cracked faces (a few hundred to a thousand boundary points, check
#: mouths) 4 and 3 give 87-93 % good, 2 gives 94-96 %.
LAYER_RATIOS = (4, 3, 2)
#: Share of good triangles a layered end face must reach (the tests ask 90 % at
#: every Section; the stable topology squeezes some at earlier Sections).
LAYER_QUALITY = 0.96
#: The angle of a good triangle, degrees.
QUALITY_ANGLE = 15.0
#: Largest target edge length, as a fraction of the section's radius.
H_MAX_FRACTION = 0.35
#: Graded points keep at least this many target sizes from the boundary and pith.
_BOUNDARY_CLEARANCE = 0.6
#: Boundary vertices whose sizes are looked at for a point's target size.
_SIZING_NEIGHBOURS = 8

#: Rings of the boolean's faces kept around a self-crossing of the face's boundary.
_KEEP_RINGS = 3

# columns of a property row (x, y, z, then the channels of .properties)
_LABEL, _CRACK, _U, _V, _CX, _CY = (3 + c for c in (_P_LABEL, _P_CRACK, _P_U, _P_V, _P_CX, _P_CY))


def _roots(n: int, mfrom: np.ndarray, mto: np.ndarray) -> np.ndarray:
    root = np.arange(n)
    if len(mfrom):
        root[mfrom] = mto
        for _ in range(8):
            nxt = root[root]
            if np.array_equal(nxt, root):
                break
            root = nxt
    return root


def _edge_keys(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a.astype(np.int64) * (1 << 31) + b.astype(np.int64)


def _boundary(faces_root: np.ndarray) -> np.ndarray:
    """Oriented boundary edges (E, 2) of a set of oriented triangles (root ids):
    the edges whose reverse no triangle of the set has."""
    e = np.concatenate([faces_root[:, [0, 1]], faces_root[:, [1, 2]], faces_root[:, [2, 0]]])
    fwd = np.sort(_edge_keys(e[:, 0], e[:, 1]))
    rev = _edge_keys(e[:, 1], e[:, 0])
    pos = np.clip(np.searchsorted(fwd, rev), 0, len(fwd) - 1)
    return e[fwd[pos] != rev]


def _segment_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (m,) of points q (m, 2) to segments a-b ((m, 2) each)."""
    d = b - a
    ln2 = np.maximum((d * d).sum(axis=1), 1e-300)
    t = np.clip(((q - a) * d).sum(axis=1) / ln2, 0.0, 1.0)
    return np.hypot(*(q - a - t[:, None] * d).T)


class _Sizing:
    """The target edge length at a point of the end face, m.

    ``h(q) = min(h_max, min_v (h_v + growth * |q - v|))`` over the boundary
    vertices v, where h_v is the mean length of the boundary edges at v: as fine
    as the boundary next to it (outline segments, check mouths, crack holes), and
    growing linearly, by ``growth`` metres per metre, towards the inside. The
    minimum runs over the :data:`_SIZING_NEIGHBOURS` nearest boundary vertices.
    """

    def __init__(self, xy: np.ndarray, edges: np.ndarray, growth: float, h_max: float):
        from scipy.spatial import cKDTree

        ln = np.hypot(*(xy[edges[:, 1]] - xy[edges[:, 0]]).T)
        tot = np.bincount(edges.ravel(), np.repeat(ln, 2), minlength=len(xy))
        cnt = np.bincount(edges.ravel(), minlength=len(xy))
        self.hv = tot / np.maximum(cnt, 1)
        self.tree = cKDTree(xy)
        self.mid_tree = cKDTree(0.5 * (xy[edges[:, 0]] + xy[edges[:, 1]]))
        self.xy, self.edges, self.growth, self.h_max = xy, edges, float(growth), float(h_max)

    def __call__(self, q: np.ndarray) -> np.ndarray:
        k = min(_SIZING_NEIGHBOURS, len(self.xy))
        d, i = self.tree.query(q, k=k)
        d, i = d.reshape(len(q), k), i.reshape(len(q), k)
        h = (self.hv[i] + self.growth * d).min(axis=1)
        return np.minimum(h, self.h_max)

    def boundary_distance(self, q: np.ndarray) -> np.ndarray:
        """Distance of points q (m, 2) to the nearest boundary edge (of the
        :data:`_SIZING_NEIGHBOURS` with the nearest midpoints) or vertex, m."""
        k = min(_SIZING_NEIGHBOURS, len(self.edges))
        _, j = self.mid_tree.query(q, k=k)
        j = j.reshape(len(q), k)
        a, b = self.xy[self.edges[j, 0]], self.xy[self.edges[j, 1]]
        qq = np.repeat(q[:, None, :], k, axis=1)
        d = _segment_distance(qq.reshape(-1, 2), a.reshape(-1, 2), b.reshape(-1, 2)).reshape(len(q), k).min(axis=1)
        dv, _ = self.tree.query(q)  # a vertex of long edges whose midpoints are far
        return np.minimum(d, dv)


def _inside(q: np.ndarray, xy: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Points q (m, 2) inside the region bounded by the oriented edges (even-odd
    crossings of a ray towards +x; each edge meets only the points in its span
    of y, found by sorting)."""
    if len(q) == 0:
        return np.zeros(0, bool)
    a, b = xy[edges[:, 0]], xy[edges[:, 1]]
    oy = np.argsort(q[:, 1], kind="stable")
    ys = q[oy, 1]
    ylo, yhi = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
    lo, hi = np.searchsorted(ys, ylo, "left"), np.searchsorted(ys, yhi, "left")  # ylo <= y < yhi
    cnt = hi - lo
    e = np.repeat(np.arange(len(edges)), cnt)
    k = oy[np.repeat(lo - np.cumsum(cnt) + cnt, cnt) + np.arange(int(cnt.sum()))]
    ax, ay, bx, by = a[e, 0], a[e, 1], b[e, 0], b[e, 1]
    xc = ax + (q[k, 1] - ay) * (bx - ax) / (by - ay)
    hits = np.bincount(k[q[k, 0] < xc], minlength=len(q))
    return hits % 2 == 1


def _graded_points(size: _Sizing, xy: np.ndarray, edges: np.ndarray, keep_off: np.ndarray) -> np.ndarray:
    """Interior points (m, 2) spaced by the sizing field: the centres of a
    quadtree's leaves, each cell split while it is larger than the target size at
    its centre; only points inside the face, at least :data:`_BOUNDARY_CLEARANCE`
    target sizes from the boundary and from the ``keep_off`` points (the pith)."""
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    s = float((hi - lo).max())
    centres = (0.5 * (lo + hi))[None]
    leaves = []
    while len(centres) and s > 1e-9:
        h = size(centres)
        split = s > h
        # a cell whose centre is outside and farther from the boundary than its
        # diagonal holds nothing of the face
        leaves.append(centres[~split])
        c = centres[split]
        s *= 0.5
        off = 0.5 * s
        centres = np.concatenate([c + [-off, -off], c + [off, -off], c + [-off, off], c + [off, off]])
        if len(centres):
            far = size.boundary_distance(centres) > 0.75 * s * 2.0
            if far.any():
                far_out = far & ~_inside(centres, xy, edges)
                centres = centres[~far_out]
        if len(leaves) > 64:
            break
    pts = np.concatenate(leaves) if leaves else np.zeros((0, 2))
    if len(pts) == 0:
        return pts
    h = size(pts)
    ok = size.boundary_distance(pts) >= _BOUNDARY_CLEARANCE * h
    if len(keep_off):
        from scipy.spatial import cKDTree

        dk, _ = cKDTree(keep_off).query(pts)
        ok &= dk >= _BOUNDARY_CLEARANCE * h
    pts = pts[ok]
    pts = pts[_inside(pts, xy, edges)]
    return pts[np.lexsort((pts[:, 1], pts[:, 0]))]


def _loops(edges: np.ndarray) -> list:
    """The boundary's loops of vertex indices, each in its edges' order."""
    nxt = {}
    for a, b in edges.tolist():
        nxt.setdefault(a, b)
    seen, loops = set(), []
    for a, _ in edges.tolist():
        if a in seen:
            continue
        loop = [a]
        seen.add(a)
        b = nxt.get(a)
        while b is not None and b not in seen:
            loop.append(b)
            seen.add(b)
            b = nxt.get(b)
        if len(loop) >= 3:
            loops.append(np.asarray(loop))
    return loops


def _layered_points(size: "_Sizing", xy: np.ndarray, edges: np.ndarray, ratio: int, keep_off: np.ndarray) -> np.ndarray:
    """Interior points (m, 2) in layers parallel to the boundary, sorted by
    position: each layer takes every ``ratio``-th point of the layer outside it
    (the boundary first; by arc length in units of its spacing) and moves it
    inward along the layer's normal by half the new spacing, so the spacing grows
    ``ratio`` times a layer (between layers of spacing s and ratio s, each inner
    point fans over ratio outer edges: every angle >= 18 degrees up to a ratio of
    4 on a straight boundary), until it reaches the sizing field's ``h_max``;
    then layers at that spacing, 0.87 of it apart, until none fits. A point is
    kept inside the face, at least 0.7 of its depth from the boundary (fronts of
    facing boundaries meet) and 0.4 spacings from every earlier point (other
    loops, the pith ``keep_off``) and 0.6 from its own layer's."""
    h_max = size.h_max
    hv = size.hv
    from scipy.spatial import cKDTree

    accepted = [np.asarray(keep_off, float).reshape(-1, 2)]
    acc_h = [np.full(len(accepted[0]), 0.0)]
    out = []
    for loop in _loops(edges):
        q = xy[loop]
        s = hv[loop]
        depth = np.zeros(len(q))
        for _ in range(64):
            n = len(q)
            if n < 3:
                break
            d = np.roll(q, -1, axis=0) - q
            ln = np.maximum(np.hypot(*d.T), 1e-300)
            left = np.c_[-d[:, 1], d[:, 0]] / ln[:, None]
            nrm = left + np.roll(left, 1, axis=0)
            nrm /= np.maximum(np.hypot(*nrm.T), 1e-300)[:, None]
            r = np.where(s * ratio <= h_max, ratio, np.maximum(1.0, h_max / s))
            s_new = np.minimum(s * r, h_max)
            t = np.concatenate([[0.0], np.cumsum(ln / s_new)])[:-1]
            pick = np.flatnonzero(np.diff(np.floor(t), prepend=-1.0) > 0)
            if len(pick) < 3:
                break
            step = 0.5 * s_new[pick]
            step = np.where(s[pick] >= h_max * 0.999, 0.87 * h_max, step)
            p = q[pick] + nrm[pick] * step[:, None]
            dep = depth[pick] + step
            hp = s_new[pick]
            ok = _inside(p, xy, edges) & (size.boundary_distance(p) >= 0.7 * np.minimum(dep, 10 * hp))
            # not too near earlier points (other loops, earlier layers, the pith)
            prev = np.concatenate(accepted)
            prev_h = np.concatenate(acc_h)
            if len(prev):
                dd, jj = cKDTree(prev).query(p)
                ok &= dd >= 0.4 * np.maximum(hp, prev_h[jj])
            keep = []
            for i in np.flatnonzero(ok):
                if keep and np.hypot(*(p[keep] - p[i]).T).min() < 0.6 * hp[i]:
                    continue
                keep.append(i)
            keep = np.asarray(keep, int)
            if len(keep) < 3:
                break
            accepted.append(p[keep])
            acc_h.append(hp[keep])
            out.append(p[keep])
            q, s, depth = p[keep], hp[keep], dep[keep]
    pts = np.concatenate(out) if out else np.zeros((0, 2))
    return pts[np.lexsort((pts[:, 1], pts[:, 0]))] if len(pts) else pts


def _cdt(pts: np.ndarray, edges: np.ndarray, extra: np.ndarray):
    """Constrained Delaunay triangulation of boundary points (n, 2) with
    constraint edges (E, 2) and ``extra`` interior points (m, 2), outside and
    holes removed: (points (n + m, 2), triangles (T, 3) counter-clockwise)."""
    import pythoncdt as cdt

    t = cdt.Triangulation(cdt.VertexInsertionOrder.AS_PROVIDED,
                          cdt.IntersectingConstraintEdges.NOT_ALLOWED, 0.0)
    t.insert_vertices(np.ascontiguousarray(np.vstack([pts, extra]), dtype=np.float64))
    t.insert_edges(np.ascontiguousarray(edges, dtype=np.uint32))
    t.erase_outer_triangles_and_holes()
    v = t.vertices_array()
    P = np.stack([v["x"], v["y"]], axis=1).astype(float)
    T = t.triangles_array()["vertices"].astype(np.int64).reshape(-1, 3)
    return P, T


def _triangulate(pts: np.ndarray, edges: np.ndarray, extra: np.ndarray, budget: int, radius: float):
    """Graded quality triangulation of the face bounded by ``edges`` (E, 2) over the
    boundary points ``pts`` (n, 2), with the ``extra`` points (the pith); at most
    ``budget`` triangles. Returns (points (P, 2), triangles (T, 3) counter-clockwise),
    the first n points being ``pts`` in order.

    Coarsest first: the layered points at each of :data:`LAYER_RATIOS`, then the
    quadtree's graded points at each of :data:`GROWTHS` from the largest down; the
    first within the budget with :data:`LAYER_QUALITY` of good triangles is taken.
    When none is, the finest quadtree triangulation that fits the budget; when
    even the coarsest does not fit, the graded points nearest the boundary are
    dropped until it does.
    """
    # coarsest first: the layers (spacing x4, x3, x2 a layer), then the quadtree
    # from its largest growth down; the first within the budget and of good quality
    size = _Sizing(pts, edges, GROWTHS[0], H_MAX_FRACTION * radius)
    for ratio in LAYER_RATIOS:
        inner = _layered_points(size, pts, edges, ratio, extra)
        P, T = _cdt(pts, edges, np.vstack([extra, inner]))
        if len(T) <= budget and _good_fraction(P, T) >= LAYER_QUALITY:
            return P, T
    for growth in GROWTHS[::-1]:
        size = _Sizing(pts, edges, growth, H_MAX_FRACTION * radius)
        inner = _graded_points(size, pts, edges, extra)
        P, T = _cdt(pts, edges, np.vstack([extra, inner]))
        if len(T) <= budget and _good_fraction(P, T) >= LAYER_QUALITY:
            return P, T
    # none of good quality within the budget: the finest that fits
    for growth in GROWTHS:
        size = _Sizing(pts, edges, growth, H_MAX_FRACTION * radius)
        inner = _graded_points(size, pts, edges, extra)
        P, T = _cdt(pts, edges, np.vstack([extra, inner]))
        if len(T) <= budget:
            return P, T
    # a CDT of n boundary points and m inner points has n + 2 m + 2 (holes - 1)
    # triangles: keep the m farthest from the boundary that fit
    far = np.argsort(-size.boundary_distance(inner), kind="stable")
    m = len(inner)
    while len(T) > budget and m > 0:
        m = max(0, m - (len(T) - budget + 1) // 2)
        P, T = _cdt(pts, edges, np.vstack([extra, inner[np.sort(far[:m])]]))
    return P, T


def _good_fraction(p: np.ndarray, t: np.ndarray) -> float:
    """Fraction of the triangles ``t`` over the points ``p`` (n, 2) whose every
    angle is at least :data:`QUALITY_ANGLE` degrees."""
    if len(t) == 0:
        return 0.0
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    la, lb, lc = np.hypot(*(b - c).T), np.hypot(*(c - a).T), np.hypot(*(a - b).T)
    # the smallest angle is opposite the shortest edge: sin = 2 area / (product of the others)
    area2 = np.abs(_area2(p, t))
    e = np.sort(np.c_[la, lb, lc], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        sin_min = area2 / (e[:, 1] * e[:, 2])
    return float(np.mean(np.nan_to_num(sin_min) >= np.sin(np.radians(QUALITY_ANGLE))))


def _area2(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def _crossing_vertices(xy: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Indices of the boundary points on edges that cross or touch another,
    non-adjacent boundary edge, and of points that share a position (the
    boolean's output can fold a crack tip over itself by a few micrometres)."""
    from scipy.spatial import cKDTree

    bad = []
    _, inv, cnt = np.unique(xy, axis=0, return_inverse=True, return_counts=True)
    bad.append(np.flatnonzero(cnt[inv.ravel()] > 1))
    a, b = xy[edges[:, 0]], xy[edges[:, 1]]
    ln = np.hypot(*(b - a).T)
    pairs = cKDTree(0.5 * (a + b)).query_pairs(float(ln.max()) * 1.0001, output_type="ndarray")
    if len(pairs):
        i, j = pairs[:, 0], pairs[:, 1]
        ei, ej = edges[i], edges[j]
        adj = ((ei[:, :, None] == ej[:, None, :]).any(axis=(1, 2)))
        i, j = i[~adj], j[~adj]

        def orient(p, q, r):
            return (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])

        p1, p2, q1, q2 = a[i], b[i], a[j], b[j]
        tol = 1e-9 * ln[i] * ln[j]
        d1, d2 = orient(p1, p2, q1), orient(p1, p2, q2)
        d3, d4 = orient(q1, q2, p1), orient(q1, q2, p2)
        hit = (d1 * d2 <= tol * tol) & (d3 * d4 <= tol * tol)
        # collinear-looking pairs must also overlap in extent
        lo_i, hi_i = np.minimum(p1, p2), np.maximum(p1, p2)
        lo_j, hi_j = np.minimum(q1, q2), np.maximum(q1, q2)
        hit &= np.all((lo_i <= hi_j) & (lo_j <= hi_i), axis=1)
        bad.append(edges[i[hit]].ravel())
        bad.append(edges[j[hit]].ravel())
    return np.unique(np.concatenate(bad)).astype(np.int64)


def _face_boundary(vp, tv, sel, root, top):
    """Boundary roots (sorted by position), their points (n, 2), the oriented
    constraint edges (E, 2) into them, and each root's end-grain property row."""
    fr = root[tv[sel]]
    if not top:  # orient counter-clockwise in (u, v)
        fr = fr[:, ::-1]
    bnd = _boundary(fr)
    # each boundary root's end-grain property vertex (the smallest index of those
    # the end faces use, so the choice does not depend on the face order)
    use = tv[sel].ravel()
    order_u = np.lexsort((use, root[use]))  # by root, then property index
    ru, first = np.unique(root[use][order_u], return_index=True)
    prop_of = dict(zip(ru.tolist(), use[order_u][first].tolist()))
    broots = np.unique(bnd)
    xy = vp[[prop_of[int(r)] for r in broots], 0:2] if len(broots) else np.zeros((0, 2))
    order = np.lexsort((xy[:, 1], xy[:, 0]))
    broots, xy = broots[order], xy[order]
    by_root = np.argsort(broots)
    edges = by_root[np.searchsorted(broots[by_root], bnd)] if len(bnd) else np.zeros((0, 2), np.int64)
    edges = edges[np.lexsort((edges[:, 1], edges[:, 0]))]
    return broots, xy, edges, prop_of


def _one_end(vp, tv, sel, root, x_end, top, diameter, pith, label_end, budget, points=None):
    """New property rows and triangles for the end face made of faces ``sel``.

    Returns (rows, triangles, replaced): ``replaced`` are the faces of
    ``sel`` the new triangles stand for. Where the boolean's boundary of the face
    crosses itself (a crack tip folded over by micrometres) or two boundary
    vertices share a position, the boolean's faces within :data:`_KEEP_RINGS`
    rings of the offending vertices are kept as they are and only the rest is
    triangulated again (the caller counts them). None when nothing can be.
    """
    sel = np.asarray(sel)
    kept_roots = np.zeros(0, np.int64)
    for attempt in range(_KEEP_RINGS + 1):
        broots, xy, edges, prop_of = _face_boundary(vp, tv, sel, root, top)
        if len(edges) < 3:
            return None
        # the boolean's faces flipped in the face's plane (a fold of zero volume)
        f = tv[sel] if top else tv[sel][:, ::-1]
        flipped = _area2(vp[:, 0:2], f) <= 0
        bad = np.union1d(broots[_crossing_vertices(xy, edges)], root[tv[sel[flipped]]].ravel())
        if len(bad) == 0:
            break
        if attempt == _KEEP_RINGS:
            return None
        # keep the boolean's faces touching the offending vertices (one more ring
        # of faces at each attempt)
        kept_roots = np.union1d(kept_roots, bad)
        touch = np.isin(root[tv[sel]], kept_roots).any(axis=1)
        kept_roots = np.union1d(kept_roots, root[tv[sel[touch]]].ravel())
        sel = sel[~touch]
    # the area the boundary encloses (the boolean's own faces can fold over by a
    # few square millimetres, so their signed sum is not the reference)
    old_area = 0.5 * float(np.sum(xy[edges[:, 0], 0] * xy[edges[:, 1], 1] - xy[edges[:, 1], 0] * xy[edges[:, 0], 1]))
    try:
        radius = float(np.hypot(*(xy - np.asarray(pith, float)).T).max())
        budget = max(int(budget), int(MIN_BUDGET_PER_BOUNDARY_POINT * len(xy)))
        extra = np.asarray(pith, float)[None]
        if _Sizing(xy, edges, GROWTHS[0], radius).boundary_distance(extra)[0] < 1e-9 * radius:
            extra = extra[:0]  # a pith on the boundary is a boundary point already
        if points is not None and len(points):
            # more vertices (the knots' outlines, woodgen.mesh.knot_faces): inside,
            # clear of the boundary and the pith
            q = np.asarray(points, float)
            bd = _Sizing(xy, edges, GROWTHS[0], radius).boundary_distance(q)
            q = q[_inside(q, xy, edges) & (bd > 0.02 * radius)
                  & (np.hypot(*(q - np.asarray(pith, float)).T) > 0.01 * radius)]
            extra = np.vstack([extra, np.unique(q, axis=0)])
        try:
            P, T = _triangulate(xy, edges, extra, budget, radius)
        except RuntimeError:  # the pith on a boundary vertex it was not found at
            P, T = _triangulate(xy, edges, extra[:0], budget, radius)
    except RuntimeError:
        return None
    if len(T) == 0 or not np.allclose(P[:len(xy)], xy, rtol=0, atol=0):
        return None
    a2 = _area2(P, T)
    if np.any(a2 <= 0) or not np.isclose(0.5 * a2.sum(), old_area, rtol=1e-9, atol=1e-15):
        return None
    # rows: boundary points keep their property vertex; new points get end-grain rows
    used = np.unique(T)
    new = used[used >= len(xy)]
    rows = np.zeros((len(new), vp.shape[1]))
    rows[:, 0:2] = P[new]
    rows[:, 2] = x_end
    rows[:, _LABEL] = label_end
    rows[:, _CRACK] = -1
    rows[:, _U:_V + 1] = P[new] / diameter + 0.5
    rows[:, _CX:_CY + 1] = P[new]
    index = np.empty(len(P), np.int64)
    index[:len(xy)] = [prop_of[int(r)] for r in broots]
    index[new] = len(vp) + np.arange(len(new))
    tris = index[T]
    if not top:
        tris = tris[:, ::-1]
    return rows, tris, sel


def retriangulate_end_faces(vp, tv, face_label, face_crack, mfrom, mto, length, diameter, pith,
                            label_end: int = 1, points=None):
    """Replace the boolean's end-face triangles by a graded quality triangulation.

    Parameters
    ----------
    vp : (n, 12) property vertices of manifold3d's output ((u, v, x) first)
    tv : (F, 3) triangles; face_label (F,), face_crack (F,)
    mfrom, mto : manifold3d's merge vectors (topological identity of vertices)
    length, diameter : m (the end planes are x = +-length/2; planar end UV)
    pith : (2,) the pith's section position (inserted as a vertex)
    points : (P, 2) or None, more section points inserted as vertices of both end
        faces where they lie inside, clear of the boundary (the knots' outlines,
        :func:`woodgen.mesh.knot_faces.knot_outline_points`)

    Returns
    -------
    vp, tv, face_label, face_crack, mfrom, mto with the end faces triangulated
    again, and ``kept``: how many of the boolean's end faces were kept as they
    were (around self-crossings and folds of its end-face boundary, see
    :func:`_one_end`; all of an end face's when it could not be triangulated
    again, or both when the result would not be closed).

    Budget: the two end faces together get at most as many triangles as the
    other faces (side and crack walls) have, or :data:`MIN_BUDGET_PER_BOUNDARY_POINT`
    per boundary point of each face when that is more.
    """
    root = _roots(len(vp), mfrom, mto)
    x = vp[tv, 2].mean(axis=1)
    budget = int(np.count_nonzero(face_label != label_end)) // 2
    rows_all, keep = [vp], np.ones(len(tv), bool)
    new_tris = []
    kept = 0
    for top in (False, True):
        x_end = (0.5 if top else -0.5) * float(length)
        sel = np.flatnonzero((face_label == label_end) & ((x > 0) == top))
        if len(sel) == 0:
            continue
        got = _one_end(np.concatenate(rows_all), tv, sel, root, x_end, top, diameter, pith, label_end,
                       budget, points)
        if got is None:
            kept += len(sel)
            continue
        rows, tris, replaced = got
        kept += len(sel) - len(replaced)
        rows_all.append(rows)
        new_tris.append(tris)
        keep[replaced] = False
    if not new_tris:
        return vp, tv, face_label, face_crack, mfrom, mto, kept
    nt = np.concatenate(new_tris)
    out_tv = np.concatenate([tv[keep], nt])
    out_label = np.concatenate([face_label[keep], np.full(len(nt), label_end, face_label.dtype)])
    out_crack = np.concatenate([face_crack[keep], np.full(len(nt), -1, face_crack.dtype)])
    out_vp = np.concatenate(rows_all)
    if not _closed(_roots(len(out_vp), mfrom, mto)[out_tv]):
        return vp, tv, face_label, face_crack, mfrom, mto, int(np.count_nonzero(face_label == label_end))
    return out_vp, out_tv, out_label, out_crack, mfrom, mto, kept


def _closed(fr: np.ndarray) -> bool:
    """Every directed edge of the triangles (root ids) once, and its reverse too."""
    e = np.concatenate([fr[:, [0, 1]], fr[:, [1, 2]], fr[:, [2, 0]]])
    fwd = np.sort(_edge_keys(e[:, 0], e[:, 1]))
    if np.any(fwd[1:] == fwd[:-1]):
        return False
    rev = _edge_keys(e[:, 1], e[:, 0])
    pos = np.clip(np.searchsorted(fwd, rev), 0, len(fwd) - 1)
    return bool(np.all(fwd[pos] == rev))
