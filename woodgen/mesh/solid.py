"""The log solid and the boolean's output mesh.

The uncracked log is the Section's outline extruded along the log axis over the
spec's length (side quads, end faces fanned over concentric loops about the pith),
each vertex with its property row (:mod:`.properties`), as a manifold3d Manifold
with one original id for the side and one for the ends. After the crack boolean,
its mesh is read back with each face's label and crack (from manifold3d's
``run_original_id``) and split into woodgen's vertices: one per (topological
vertex, label, crack, wall side, UV), in an order that depends only on the mesh,
not on the order in which manifold3d emitted it; then the fields of each split
vertex (weld index, label, crack, raw UV, crack centre point and wall offset).
"""

from __future__ import annotations

import numpy as np

from ..errors import WoodgenError
from .labels import CRACK, END, SIDE
from .properties import _NPROP, _P_CRACK, _P_CX, _P_CY, _P_DX, _P_DY, _P_LABEL, _P_SIDE, _P_U, _P_V

#: Concentric loops of vertices on each end face, as fractions of the way from
#: the pith to the outline.
END_LOOPS = (0.25, 0.5, 0.75)

#: Grid (1 / SNAP) to which the boolean's output vertex properties are snapped.
SNAP = float(2 ** 24)


def _log_prism(outline: np.ndarray, pith: np.ndarray, L: float, diameter: float, rings=()):
    """Property vertices, triangles and merge vectors of the extruded outline, and
    the side triangles' strip (0 .. len(rings)): the side is one band of quads
    over the length, or one band between each two of the planes x = ``rings``
    (strictly inside the log) and the ends."""
    n = len(outline)
    seg = np.hypot(*np.diff(np.vstack([outline, outline[:1]]), axis=0).T)
    u_side = np.concatenate([[0.0], np.cumsum(seg)]) / seg.sum()  # n+1 values, seam duplicate
    ring = np.vstack([outline, outline[:1]])  # (n+1, 2)
    blocks = []

    def block(pts, x, label, uvu, uvv):
        b = np.zeros((len(pts), _NPROP))
        b[:, 0:2] = pts
        b[:, 2] = x
        b[:, 3 + _P_LABEL] = label
        b[:, 3 + _P_CRACK] = -1
        b[:, 3 + _P_U] = uvu
        b[:, 3 + _P_V] = uvv
        b[:, 3 + _P_CX:3 + _P_CY + 1] = pts
        blocks.append(b)
        return sum(len(q) for q in blocks) - len(b)

    x0, x1 = -0.5 * L, 0.5 * L
    xr = [float(x) for x in np.sort(np.asarray(rings, float)) if x0 < x < x1]
    sb = block(ring, x0, SIDE, u_side, 0.0)
    mids = [block(ring, x, SIDE, u_side, x - x0) for x in xr]
    st = block(ring, x1, SIDE, u_side, L)
    loops = [pith + a * (outline - pith) for a in END_LOOPS] + [outline]
    end_uv = lambda p: p / diameter + 0.5  # noqa: E731
    eb_c = block(pith[None], x0, END, end_uv(pith[None])[:, 0], end_uv(pith[None])[:, 1])
    eb = [block(lp, x0, END, end_uv(lp)[:, 0], end_uv(lp)[:, 1]) for lp in loops]
    et_c = block(pith[None], x1, END, end_uv(pith[None])[:, 0], end_uv(pith[None])[:, 1])
    et = [block(lp, x1, END, end_uv(lp)[:, 0], end_uv(lp)[:, 1]) for lp in loops]
    props = np.concatenate(blocks)
    i = np.arange(n)
    j = i + 1
    rows = [sb, *mids, st]
    side = np.concatenate([np.concatenate([np.stack([a + i, a + j, b + j], 1), np.stack([a + i, b + j, b + i], 1)])
                           for a, b in zip(rows[:-1], rows[1:])])
    strip = np.repeat(np.arange(len(rows) - 1), 2 * n)
    inext = (i + 1) % n
    # top face (x = +L/2): counter-clockwise in (u, v), normal +x; the bottom one
    # is the same fan, reversed
    top = [np.stack([np.full(n, 0), 1 + i, 1 + inext], 1)]
    for a in range(len(loops) - 1):
        p, q = 1 + a * n, 1 + (a + 1) * n
        top += [np.stack([p + i, q + inext, p + inext], 1), np.stack([p + i, q + i, q + inext], 1)]
    top = np.concatenate(top)
    ends_t = [top + et_c]
    ends_b = [(top + eb_c)[:, ::-1]]
    side_tris = side
    end_tris = np.concatenate(ends_b + ends_t)
    # merges: side rings (and the seam copy) onto the outer end loops
    mf = np.concatenate([sb + np.arange(n + 1), st + np.arange(n + 1)] + [[m + n] for m in mids])
    mt = np.concatenate([eb[-1] + np.r_[np.arange(n), 0], et[-1] + np.r_[np.arange(n), 0]] + [[m] for m in mids])
    # (the rings between: each one's seam copy onto its first point)
    return props, side_tris, end_tris, mf, mt, strip


def _log_solid(outline, pith, L: float, diameter: float, state, rings=()):
    """The uncracked log (the outline extruded over L) as a Manifold, and the
    original ids of its faces: the side's first strip ``base_id``, the end faces
    ``base_id + 1``, the side's later strips ``base_id + 2 ...`` (one per plane of
    ``rings``; each strip its own id, so manifold3d's simplification, which
    collapses edges only inside one original mesh, keeps the planes' vertices
    through the boolean: see :func:`.builder._build`). Returns (log, base_id,
    the side's ids)."""
    import manifold3d as m3

    props, side_tris, end_tris, mf, mt, strip = _log_prism(outline, pith, L, diameter, rings)
    ns = int(strip.max()) + 1
    base_id = m3.Manifold.reserve_ids(1 + ns)
    side_ids = [base_id] + [base_id + 1 + k for k in range(1, ns)]
    # runs: side strip 0, the end faces, side strips 1.. (strip 0 first keeps the
    # ids and run order of a prism without rings)
    tris = [side_tris[strip == 0], end_tris] + [side_tris[strip == k] for k in range(1, ns)]
    counts = np.cumsum([0] + [len(t) for t in tris])
    log_mesh = m3.Mesh64(
        vert_properties=np.ascontiguousarray(props),
        tri_verts=np.ascontiguousarray(np.concatenate(tris), dtype=np.uint32),
        merge_from_vert=mf.astype(np.uint32), merge_to_vert=mt.astype(np.uint32),
        run_index=(3 * counts).astype(np.uint32),
        run_original_id=np.array([base_id, base_id + 1] + side_ids[1:], dtype=np.uint32))
    log = m3.Manifold(log_mesh)
    if log.status() != m3.Error.NoError:
        raise WoodgenError(f"Section {state.index}: the outline does not extrude to a closed solid ({log.status()})")
    return log, base_id, side_ids


def _labelled_mesh(solid, id_to_label: dict, id_to_crack: dict):
    """manifold3d's mesh of the solid with each face's label and crack id (-1 off cracks)."""
    out = solid.to_mesh64()
    vp = np.asarray(out.vert_properties, float)
    tv = np.asarray(out.tri_verts, np.int64)
    run_index = np.asarray(out.run_index, np.int64)
    run_oid = np.asarray(out.run_original_id, np.int64)
    face_label = np.empty(len(tv), np.uint8)
    face_crack = np.full(len(tv), -1, np.int32)
    for r, oid in enumerate(run_oid):
        sl = slice(run_index[r] // 3, run_index[r + 1] // 3)
        face_label[sl] = id_to_label[int(oid)]
        face_crack[sl] = id_to_crack.get(int(oid), -1)
    mfrom = np.asarray(out.merge_from_vert, np.int64)
    mto = np.asarray(out.merge_to_vert, np.int64)
    return vp, tv, face_label, face_crack, mfrom, mto


def _split_vertices(vp, tv, face_label, face_crack, mfrom, mto):
    """manifold3d's output mesh -> woodgen's split vertices, in canonical order.

    Vertices are split by (topological vertex, label, crack, wall side, uv).
    Returns ``faces`` (F, 3) int32, ``face_label``, ``face_crack`` (reordered with
    the faces), ``V`` the property row of each split vertex and its key row
    ``(vertex rank, label, crack, side, u, v)``. The result depends only on the
    mesh, not on the order of manifold3d's vertices and triangles (the tests
    permute them and perturb the properties' last bits).
    """
    # Snap the interpolated properties (uv, crack frames; not the positions, whose
    # tiny slivers must keep their area) to a 2^-24 grid (uv 6e-8, 60 nm):
    # manifold3d interpolates them at the vertices its booleans create in an order
    # that varies between runs, so they differ in the last bits (v = -5.2e-18 or
    # -4.3e-18 for 0 on an end face), and the written bytes would too.
    vp = vp.copy()
    vp[:, 3:] = np.round(vp[:, 3:] * SNAP) / SNAP + 0.0  # + 0.0: no negative zeros
    # manifold3d's merge vectors name the topological vertex of each property
    # vertex; two distinct vertices may share a position (cavities touching along
    # a line), so identity comes from the topology, not from positions.
    root = np.arange(len(vp))
    if len(mfrom):
        root[mfrom] = mto
        for _ in range(8):  # resolve chains (none expected)
            nxt = root[root]
            if np.array_equal(nxt, root):
                break
            root = nxt
    pos_id = _canonical_vertex_rank(root, vp[:, 0:3], tv)
    # one label per property vertex from the faces using it (faces carry the truth;
    # max, not last write, so the face order does not matter); 255 when unused
    used_label = np.full(len(vp), -1, np.int64)
    np.maximum.at(used_label, tv.ravel(), np.repeat(face_label.astype(np.int64), 3))
    used_label[used_label < 0] = 255
    used_crack = np.full(len(vp), -1, np.int64)
    np.maximum.at(used_crack, tv.ravel(), np.repeat(face_crack.astype(np.int64), 3))
    side_sign = np.sign(np.round(vp[:, 3 + _P_SIDE], 6)).astype(np.int64)
    side_sign[used_label != CRACK] = 0
    quv = np.round(vp[:, 3 + _P_U:3 + _P_V + 1] * 1e7).astype(np.int64)
    key = np.stack([pos_id, used_label, used_crack, side_sign, quv[:, 0], quv[:, 1]], axis=1)
    # each split vertex takes the lexicographically smallest property row of its
    # group (not the first in manifold3d's order, which varies from run to run)
    by_row = np.lexsort(vp.T[::-1])
    ukey, first, vid = np.unique(key[by_row], axis=0, return_index=True, return_inverse=True)
    first = by_row[first]
    vid_sorted = vid.reshape(-1)
    vid = np.empty_like(vid_sorted)
    vid[by_row] = vid_sorted
    faces = vid[tv].astype(np.int32)
    # canonical face order (label, crack, then vertices, each triangle rotated to
    # start at its smallest index): the bytes written must not depend on the order
    # in which manifold3d's threads emitted the triangles
    rot = np.argmin(faces, axis=1)
    faces = np.stack([faces[np.arange(len(faces)), (rot + q) % 3] for q in range(3)], axis=1)
    forder = np.lexsort((faces[:, 2], faces[:, 1], faces[:, 0], face_crack, face_label))
    faces, face_label, face_crack = faces[forder], face_label[forder], face_crack[forder]
    # drop unused property vertices (an unreferenced key cannot occur: every key
    # came from some property vertex, but unused ones have label 255)
    used = np.zeros(len(ukey), bool)
    used[faces.ravel()] = True
    remap = np.cumsum(used) - 1
    faces = remap[faces].astype(np.int32)
    src = first[used]
    return faces, face_label, face_crack, vp[src], ukey[used]


def _canonical_vertex_rank(root: np.ndarray, xyz: np.ndarray, tv: np.ndarray) -> np.ndarray:
    """Rank of each property vertex's topological vertex in an order that depends
    only on the geometry, not on manifold3d's output order.

    manifold3d (parallel, TBB) may emit the same mesh with its vertices permuted
    from one run to the next (elalish/manifold#1177, #1320); woodgen's outputs must
    be byte-identical for the same inputs. Topological vertices are ordered by
    position, then (two vertices may share a position where cavities touch) by the
    smallest and largest positions of their neighbours; every key is a min or max,
    so it does not depend on summation order.
    """
    roots, tid = np.unique(root, return_inverse=True)
    tid = tid.reshape(-1)
    nt = len(roots)
    big = np.finfo(float).max
    pos = np.full((nt, 3), big)
    for d in range(3):
        np.minimum.at(pos[:, d], tid, xyz[:, d])
    lo = np.full((nt, 3), big)
    hi = np.full((nt, 3), -big)
    tt = tid[tv]  # (F, 3) topological vertices of each face
    for a in range(3):
        for b in range(3):
            if a == b:
                continue
            for d in range(3):
                nbr = pos[tt[:, b], d]
                np.minimum.at(lo[:, d], tt[:, a], nbr)
                np.maximum.at(hi[:, d], tt[:, a], nbr)
    cols = [pos[:, 0], pos[:, 1], pos[:, 2], lo[:, 0], lo[:, 1], lo[:, 2], hi[:, 0], hi[:, 1], hi[:, 2]]
    order = np.lexsort(cols[::-1])
    rank = np.empty(nt, np.int64)
    rank[order] = np.arange(nt)
    return rank[tid]


def _split_fields(V: np.ndarray, ukey: np.ndarray):
    """Per split vertex: weld index, label, crack, raw uv, crack centre and wall
    offset (own position and 0 off the cracks), and (u, v, x)."""
    weld = np.unique(ukey[:, 0], return_inverse=True)[1].reshape(-1).astype(np.int32)
    vlabel = ukey[:, 1].astype(np.uint8)
    vcrack = ukey[:, 2].astype(np.int32)
    uvs = V[:, 3 + _P_U:3 + _P_V + 1]
    centre = V[:, 3 + _P_CX:3 + _P_CY + 1].copy()
    delta = V[:, 3 + _P_DX:3 + _P_DY + 1].copy()
    noncrack = vlabel != CRACK
    centre[noncrack] = V[noncrack, 0:2]
    delta[noncrack] = 0.0
    uvx = V[:, 0:3]
    return weld, vlabel, vcrack, uvs, centre, delta, uvx
