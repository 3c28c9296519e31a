"""Quality triangulation of the log's end faces, after the crack boolean.

manifold3d's booleans return each planar end face as whatever triangles its
polygon clipping and simplification leave: long slivers fanning out from the
boundary (91 % of end-grain triangles had an angle under 15 degrees), and from
manifold3d 4.0 on the interior vertices the prism put there (the pith, the ring
loops) are simplified away. Vertex colour interpolated over such slivers makes
radial streaks. So each end face is triangulated again here:

* the boundary of the end face (outline, the mouths of the checks that open
  through it, holes where interior cracks meet it) is taken from the boolean's
  output as it is, so every edge shared with the side or a crack wall is kept and
  the mesh stays closed;
* a constrained Delaunay triangulation of those edges (pythoncdt, the CDT
  library: MPL-2.0, deterministic, with Delaunay refinement) is refined until
  every triangle's smallest angle is at least :data:`MIN_ANGLE_DEG`, inserting
  points only inside the face (refinement does not split the fixed boundary
  edges), with the pith as one more vertex;
* the new interior vertices get end-grain properties (label, planar UV).

The input order of the CDT is canonical (boundary vertices sorted by position), so
the result does not depend on the order in which manifold3d emitted its mesh.
"""

from __future__ import annotations

import numpy as np

from .properties import _P_CRACK, _P_CX, _P_CY, _P_LABEL, _P_U, _P_V

#: Smallest angle the refinement aims for, degrees (Ruppert-style refinement
#: terminates for thresholds up to about 25-30 degrees in practice).
MIN_ANGLE_DEG = 25.0
#: Cap on the inserted vertices, as a multiple of the boundary vertices.
MAX_INSERT_FACTOR = 40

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


def _triangulate(pts: np.ndarray, edges: np.ndarray, extra: np.ndarray):
    """CDT of boundary points (n, 2) with constraint edges (E, 2), plus ``extra``
    points (m, 2) inserted before refinement; returns (points (P, 2), triangles
    (T, 3) counter-clockwise), the first n points being ``pts`` in order."""
    import pythoncdt as cdt

    t = cdt.Triangulation(cdt.VertexInsertionOrder.AS_PROVIDED,
                          cdt.IntersectingConstraintEdges.NOT_ALLOWED, 0.0)
    t.insert_vertices([cdt.V2d(float(x), float(y)) for x, y in np.vstack([pts, extra])])
    t.insert_edges([cdt.Edge(int(a), int(b)) for a, b in edges])
    erase = t.collect_outer_triangles_and_holes()
    t.refine_triangles(MAX_INSERT_FACTOR * len(pts), cdt.RefinementCriterion.SMALLEST_ANGLE,
                       cdt.deg_to_rad(MIN_ANGLE_DEG), to_erase=erase)
    t.erase_outer_triangles_and_holes()
    P = np.array([[v.x, v.y] for v in t.vertices], float)
    T = np.array([tr.vertices for tr in t.triangles], np.int64).reshape(-1, 3)
    return P, T


def _area2(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def _one_end(vp, tv, sel, root, x_end, top, diameter, pith, label_end):
    """New property rows and triangles for the end face made of faces ``sel``;
    None when the face cannot be triangulated again (the old faces are kept)."""
    fr = root[tv[sel]]
    if not top:  # orient counter-clockwise in (u, v)
        fr = fr[:, ::-1]
    bnd = _boundary(fr)
    if len(bnd) < 3:
        return None
    # each boundary root's end-grain property vertex (the smallest index of those
    # the end faces use, so the choice does not depend on the face order)
    use = tv[sel].ravel()
    order_u = np.lexsort((use, root[use]))  # by root, then property index
    ru, first = np.unique(root[use][order_u], return_index=True)
    prop_of = dict(zip(ru.tolist(), use[order_u][first].tolist()))
    broots = np.unique(bnd)
    xy = vp[[prop_of[int(r)] for r in broots], 0:2]
    order = np.lexsort((xy[:, 1], xy[:, 0]))
    broots, xy = broots[order], xy[order]
    if len(np.unique(xy, axis=0)) != len(xy):
        return None  # two boundary vertices at one point: keep manifold3d's faces
    idx = {int(r): k for k, r in enumerate(broots)}
    edges = np.array([[idx[int(a)], idx[int(b)]] for a, b in bnd], np.int64)
    edges = edges[np.lexsort((edges[:, 1], edges[:, 0]))]
    old_area = 0.5 * _area2(vp[:, 0:2], tv[sel] if top else tv[sel][:, ::-1]).sum()
    try:
        P, T = _triangulate(xy, edges, np.asarray(pith, float)[None])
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
    # Refinement splits boundary edges that a new point would encroach on; the
    # face on the other side of such an edge (side or crack wall) is split at the
    # same points, so the mesh stays closed.
    splits = []
    for a, b in edges:
        pa, pb = xy[a], xy[b]
        d = pb - pa
        ln2 = float(d @ d)
        q = P[new] - pa
        t = (q @ d) / ln2
        off = np.abs(q[:, 0] * d[1] - q[:, 1] * d[0]) / np.sqrt(ln2)
        on = (t > 0) & (t < 1) & (off <= 1e-9 * np.sqrt(ln2))
        if on.any():
            k = np.flatnonzero(on)
            k = k[np.argsort(t[k])]
            ra, rb, tk, rows_k = int(broots[a]), int(broots[b]), t[k], index[new[k]]
            if not top:  # the mesh has this face clockwise in (u, v): its edge is b -> a
                ra, rb, tk, rows_k = rb, ra, (1.0 - tk)[::-1], rows_k[::-1]
            splits.append((ra, rb, tk, rows_k))
    return rows, tris, splits


def retriangulate_end_faces(vp, tv, face_label, face_crack, mfrom, mto, length, diameter, pith,
                            label_end: int = 1):
    """Replace the boolean's end-face triangles by a quality triangulation.

    Parameters
    ----------
    vp : (n, 12) property vertices of manifold3d's output ((u, v, x) first)
    tv : (F, 3) triangles; face_label (F,), face_crack (F,)
    mfrom, mto : manifold3d's merge vectors (topological identity of vertices)
    length, diameter : m (the end planes are x = +-length/2; planar end UV)
    pith : (2,) the pith's section position (inserted as a vertex)

    Returns
    -------
    vp, tv, face_label, face_crack, mfrom, mto with the end faces triangulated
    again (both left as they were when the result would not be closed).
    """
    root = _roots(len(vp), mfrom, mto)
    x = vp[tv, 2].mean(axis=1)
    rows_all, keep = [vp], np.ones(len(tv), bool)
    new_tris, splits = [], []
    for top in (False, True):
        x_end = (0.5 if top else -0.5) * float(length)
        sel = np.flatnonzero((face_label == label_end) & ((x > 0) == top))
        if len(sel) == 0:
            continue
        got = _one_end(np.concatenate(rows_all), tv, sel, root, x_end, top, diameter, pith, label_end)
        if got is None:
            continue
        rows, tris, sp = got
        rows_all.append(rows)
        new_tris.append(tris)
        splits += sp
        keep[sel] = False
    if not new_tris:
        return vp, tv, face_label, face_crack, mfrom, mto
    nt = np.concatenate(new_tris)
    out_tv = np.concatenate([tv[keep], nt])
    out_label = np.concatenate([face_label[keep], np.full(len(nt), label_end, face_label.dtype)])
    out_crack = np.concatenate([face_crack[keep], np.full(len(nt), -1, face_crack.dtype)])
    out_vp = np.concatenate(rows_all)
    got = _split_neighbours(out_vp, out_tv, out_label, out_crack, mfrom, mto, splits)
    if got is None:
        return vp, tv, face_label, face_crack, mfrom, mto
    return got


def _split_neighbours(vp, tv, label, crack, mfrom, mto, splits):
    """Split the faces across the split boundary edges; new property rows for
    the split points (interpolated from the face's own corners) are merged onto
    the end face's rows. None when the result is not closed (the caller keeps
    the boolean's own end faces)."""
    root = _roots(len(vp), mfrom, mto)
    fr = root[tv]
    keys = np.concatenate([_edge_keys(fr[:, c], fr[:, (c + 1) % 3]) for c in range(3)])
    fids = np.tile(np.arange(len(tv)), 3)
    ko = np.argsort(keys, kind="stable")
    keys, fids = keys[ko], fids[ko]

    class _Owner:
        def get(self, edge):
            k = _edge_keys(np.array([edge[0]]), np.array([edge[1]]))[0]
            i = int(np.searchsorted(keys, k))
            return int(fids[i]) if i < len(keys) and keys[i] == k else None

    owner = _Owner()
    rows, faces, flab, fcr, mf, mt = [], [], [], [], [], []
    dead = np.zeros(len(tv), bool)
    n = len(vp)
    for ra, rb, t, end_rows in splits:
        f = owner.get((rb, ra))  # the neighbour has the edge the other way round
        if f is None or dead[f]:
            return None
        c = [int(x) for x in fr[f]].index(rb)
        pb, pa, pc = tv[f, c], tv[f, (c + 1) % 3], tv[f, (c + 2) % 3]
        new = vp[pb][None] + (1.0 - t)[:, None] * (vp[pa] - vp[pb])[None]  # from b to a
        new[:, 0:3] = vp[end_rows, 0:3]  # exactly the end face's points
        ids = n + sum(len(r) for r in rows) + np.arange(len(new))
        rows.append(new)
        mf += list(ids)
        mt += list(end_rows)
        chain = [pb, *ids[::-1], pa]
        for p, q in zip(chain[:-1], chain[1:]):
            faces.append((p, q, pc))
            flab.append(label[f])
            fcr.append(crack[f])
        dead[f] = True
    if not splits:
        out = vp, tv, label, crack, mfrom, mto
    else:
        out = (np.concatenate([vp, *rows]), np.concatenate([tv[~dead], np.array(faces, np.int64)]),
               np.concatenate([label[~dead], np.array(flab, label.dtype)]),
               np.concatenate([crack[~dead], np.array(fcr, crack.dtype)]),
               np.concatenate([mfrom, np.array(mf, np.int64)]), np.concatenate([mto, np.array(mt, np.int64)]))
    r = _roots(len(out[0]), out[4], out[5])[out[1]]
    e = np.concatenate([r[:, [0, 1]], r[:, [1, 2]], r[:, [2, 0]]])
    if len(np.unique(e, axis=0)) != len(e) or len(np.unique(np.sort(e, axis=1), axis=0)) * 2 != len(e):
        return None
    return out
