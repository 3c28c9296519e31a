"""Knots on the log's side: each knot's oval imprinted into the side mesh and its
faces labelled :data:`.labels.KNOT`.

Where a branch's cone meets the side (:meth:`woodgen.simulation.knots.KnotField.surface_ovals`)
the side shows an oval of the branch's wood. The side mesh is a ring of long
quads between the outline's points (one column per outline segment), so the oval
needs rows: the side triangles within the oval's angular window are cut at the
two planes across the log that bound the oval (:data:`ROWS`), and every side face
whose centroid lies in the oval is then labelled KNOT: an outline of the
side's columns (one per outline segment) in one row, which the baked texture
draws as the exact oval. More rows would round it, but each plane cut through
the same long side triangles adds more edges than the last (the diagonals of
the earlier cuts reach the far end): four rows cost 370 triangles a knot on the
default spruce log, two cost 126. The cuts are local edge splits:
an edge crossing a plane inside the window gets one new vertex (one per split
copy of the edge, one topological vertex per edge), and every face that has a
split edge is re-triangulated (one split edge: two triangles, two: three), so
the mesh stays closed and conforming.
Edges shared with anything but side faces (a crack's mouth) are not split, so the
crack walls are never touched. The knot's faces get their own copies of their
corners, labelled KNOT (split vertices, as where the side meets an end face or a
crack wall: every corner carries its face's label), with the side's UVs (the
knots lie in the side's UV island: the bake paints them there,
:mod:`woodgen.appearance.knots`) and attributes; everything that shades or lays
out the side treats KNOT as side (the atlas, the bake, the vertex colours). A knot lying across the
side's seam (u = 0/1) or an end is imprinted on the part the side faces reach.

Why a face label and not an attribute: the USD ``surface`` partition gains a
``knot`` GeomSubset a studio can bind a material to, the face-label primvar
carries it, and glTF gets the per-vertex ``_KNOT`` attribute from the same labels.
"""

from __future__ import annotations

import numpy as np

from .labels import KNOT, SIDE

#: Planes across the log through each oval, as fractions of its half-length.
ROWS = (-1.0, 1.0)
#: The window (around the oval) in which edges are split, over the oval's half-width.
WINDOW = 1.25


def imprint_knots(V, faces, face_label, face_crack, ukey, ovals, length: float, angle_of):
    """Imprint knot ovals into the side faces and label them KNOT.

    Parameters
    ----------
    V, faces, face_label, face_crack, ukey
        The split mesh as :func:`woodgen.mesh.form.slice_at_knots` takes and returns it.
    ovals : list of dict
        :meth:`KnotField.surface_ovals` (``z`` from the -X end, ``phi``, ``half_z``, ``half_t``).
    length : float
        Log length, m (the mesh's x runs from -L/2 to L/2).
    angle_of : callable
        (N, 2) section positions -> (N,) ring-coordinate angles (the growth field's).

    Returns
    -------
    V, faces, face_label, face_crack, ukey, with the faces in canonical order.
    """
    V = np.asarray(V, float)
    faces = np.asarray(faces, np.int64)
    ukey = np.asarray(ukey, np.int64)
    face_label = np.asarray(face_label).copy()
    face_crack = np.asarray(face_crack)
    if not ovals or not (face_label == SIDE).any():
        return V, faces.astype(np.int32), face_label, face_crack, ukey
    L = float(length)
    R = float(np.median(np.hypot(V[ukey[:, 1] == SIDE, 0], V[ukey[:, 1] == SIDE, 1])))
    for ov in ovals:
        xc = ov["z"] - 0.5 * L
        win = WINDOW * ov["half_t"] / max(R, 1e-9)
        for q in ROWS:
            X = xc + q * ov["half_z"]
            if not -0.5 * L < X < 0.5 * L:
                continue
            V, faces, face_label, face_crack, ukey = _split_plane(
                V, faces, face_label, face_crack, ukey, X, ov["phi"], win, angle_of, L)
    # label: side faces whose centroid lies in an oval, but none on the side's rims
    # or its UV seam (those stay side: the rims' and the seam's side vertices are
    # what the end faces and the floor level of detail join, woodgen.mesh.lod)
    from .form import SLIVER
    from .properties import _P_U

    cen = V[faces].mean(axis=1)
    ang = angle_of(cen[:, 0:2])
    x = V[faces, 2]
    u = V[faces, 3 + _P_U]
    edge = (np.abs(x) >= 0.5 * L - SLIVER * L).any(1) | ((u < 1e-9) | (u > 1.0 - 1e-9)).any(1)
    side = (face_label == SIDE) & ~edge
    for ov in ovals:
        d = np.mod(ang - ov["phi"] + np.pi, 2 * np.pi) - np.pi
        e = (d * R / ov["half_t"]) ** 2 + ((cen[:, 2] - (ov["z"] - 0.5 * L)) / ov["half_z"]) ** 2
        face_label[side & (e < 1.0)] = KNOT
    V, faces, ukey = _split_knot_vertices(V, faces, face_label, ukey)
    return _canonical(V, faces, face_label, face_crack, ukey)


def _split_knot_vertices(V, faces, face_label, ukey, only=None):
    """Give the KNOT faces (or the faces ``only``) their own copies of their
    corners (label KNOT, the same topological vertex, position, UV and
    attributes), so every corner carries its face's label as everywhere else in
    the mesh; side-only vertices the knots took over are dropped and the rest
    renumbered in order."""
    from .properties import _P_LABEL

    kf = np.flatnonzero(face_label == KNOT) if only is None else np.asarray(only)
    if len(kf) == 0:
        return V, faces, ukey
    verts = np.unique(faces[kf])
    copy = np.full(len(V), -1, np.int64)
    copy[verts] = len(V) + np.arange(len(verts))
    faces = faces.copy()
    faces[kf] = copy[faces[kf]]
    newV = V[verts].copy()
    newV[:, 3 + _P_LABEL] = KNOT
    newkey = ukey[verts].copy()
    newkey[:, 1] = KNOT
    V = np.concatenate([V, newV])
    ukey = np.concatenate([ukey, newkey])
    used = np.zeros(len(V), bool)
    used[faces.ravel()] = True
    new_index = np.cumsum(used) - 1
    return V[used], new_index[faces], ukey[used]


def _split_plane(V, faces, face_label, face_crack, ukey, X, phi0, win, angle_of, L):
    """Split the side edges crossing x = X within ``win`` radians of ``phi0``."""
    from .form import SLIVER
    from .properties import _P_U, _P_V

    rank = ukey[:, 0]
    ur, first = np.unique(rank, return_index=True)
    rank_row = np.searchsorted(ur, rank)
    pos = V[first, 0:3][rank_row]
    eps = SLIVER * L
    side_of = np.where(pos[:, 2] > X + eps, 1, np.where(pos[:, 2] < X - eps, -1, 0))
    F = len(faces)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])  # edge k of face f at k*F + f
    s0, s1 = side_of[e[:, 0]], side_of[e[:, 1]]
    crossing = s0 * s1 < 0
    # topological edge (rank pair) of each face edge; only pairs whose faces are all side faces
    ra, rb = rank[e[:, 0]], rank[e[:, 1]]
    lo, hi = np.minimum(ra, rb), np.maximum(ra, rb)
    code = lo * (int(rank.max()) + 1) + hi
    flab = np.tile(face_label, 3)
    bad_codes = np.unique(code[flab != SIDE])
    ok = crossing & ~np.isin(code, bad_codes)
    if ok.any():
        # both ends inside the window: the edges a cut adds to the triangles on the
        # window's border reach outside it, so later cuts do not widen the window
        inside = np.abs(np.mod(angle_of(pos[:, 0:2]) - phi0 + np.pi, 2 * np.pi) - np.pi) < win
        ok &= inside[e[:, 0]] & inside[e[:, 1]]
    if not ok.any():
        return V, faces, face_label, face_crack, ukey
    # one new vertex per split-vertex edge (either direction), one rank per topological edge
    ei = np.flatnonzero(ok)
    a, b = e[ei, 0], e[ei, 1]
    swap = (rank[a] > rank[b]) | ((rank[a] == rank[b]) & (a > b))
    a2, b2 = np.where(swap, b, a), np.where(swap, a, b)
    pairs, inv = np.unique(np.stack([a2, b2], 1), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    i, j = pairs[:, 0], pairs[:, 1]
    pi, pj = pos[i], pos[j]
    t = (X - pi[:, 2]) / (pj[:, 2] - pi[:, 2])
    newV = V[i] + t[:, None] * (V[j] - V[i])
    newV[:, 0:3] = pi + t[:, None] * (pj - pi)
    newV[:, 2] = X
    rp = np.stack([rank[i], rank[j]], 1)
    _, rinv = np.unique(rp, axis=0, return_inverse=True)
    new_rank = int(rank.max()) + 1 + rinv.reshape(-1)
    quv = np.round(newV[:, 3 + _P_U:3 + _P_V + 1] * 1e7).astype(np.int64)
    newkey = np.column_stack([new_rank, ukey[i, 1], ukey[i, 2], ukey[i, 3], quv[:, 0], quv[:, 1]])
    base = len(V)
    # new vertex of each face edge (-1: not split)
    m = np.full(3 * F, -1, np.int64)
    m[ei] = base + inv
    m = m.reshape(3, F).T  # m[f, k]: new vertex on edge k (corner k -> corner k+1)
    nsplit = (m >= 0).sum(1)
    keep = nsplit == 0
    tris, lab, crk = [faces[keep]], [face_label[keep]], [face_crack[keep]]
    for k in range(3):
        # one split edge k: corners c0 = k, c1 = k+1, c2 = k+2
        sel = np.flatnonzero((nsplit == 1) & (m[:, k] >= 0))
        if len(sel):
            c0, c1, c2 = faces[sel, k], faces[sel, (k + 1) % 3], faces[sel, (k + 2) % 3]
            mm = m[sel, k]
            tris += [np.stack([c0, mm, c2], 1), np.stack([mm, c1, c2], 1)]
            lab += [face_label[sel]] * 2
            crk += [face_crack[sel]] * 2
        # two split edges: the lone corner is k when edges k (k->k+1) and k+2 (k+2->k) are split
        sel = np.flatnonzero((nsplit == 2) & (m[:, k] >= 0) & (m[:, (k + 2) % 3] >= 0))
        if len(sel):
            c0, c1, c2 = faces[sel, k], faces[sel, (k + 1) % 3], faces[sel, (k + 2) % 3]
            m01, m20 = m[sel, k], m[sel, (k + 2) % 3]
            tris += [np.stack([c0, m01, m20], 1), np.stack([m01, c1, c2], 1), np.stack([m01, c2, m20], 1)]
            lab += [face_label[sel]] * 3
            crk += [face_crack[sel]] * 3
    faces = np.concatenate(tris)
    face_label = np.concatenate(lab)
    face_crack = np.concatenate(crk)
    return np.concatenate([V, newV]), faces, face_label, face_crack, np.concatenate([ukey, newkey])


def _canonical(V, faces, face_label, face_crack, ukey):
    """The faces in the canonical order of :func:`.solid._split_vertices`."""
    rot = np.argmin(faces, axis=1)
    faces = np.stack([faces[np.arange(len(faces)), (rot + q) % 3] for q in range(3)], axis=1)
    order = np.lexsort((faces[:, 2], faces[:, 1], faces[:, 0], face_crack, face_label))
    return V, faces[order].astype(np.int32), face_label[order], face_crack[order], ukey


def label_end_knots(V, faces, face_label, face_crack, ukey, knot_field, growth, length: float):
    """Label KNOT the end-face triangles most of which lies in a knot where it
    crosses the simulated section (both end faces show it, as the bake draws
    them: :func:`woodgen.appearance.knots._end`); triangles touching anything
    but end faces (the rim, a crack's mouth) stay END, so the side, the crack
    walls and the floor level of detail (:mod:`.lod`) keep their END copies.
    The triangulation is not changed: the knot's outline is the end-cap
    triangles' (about 2 mm at the rim of a 0.3 m log), the bake draws its exact
    outline. The KNOT triangles get their own corners (label KNOT); their
    island stays the end face's (the builder's ``meta['island_label']``).

    Parameters and returns as :func:`imprint_knots` (``V`` before the stem
    form, section coordinates in its first two columns), plus ``knot_field``
    and ``growth`` (:class:`~woodgen.simulation.growth.GrowthField`: section
    points to ring coordinates).
    """
    from ..simulation.knots import SECTION_Z
    from .labels import END

    face_label = np.asarray(face_label).copy()
    if knot_field is None or len(knot_field) == 0 or growth is None:
        return V, faces, face_label, face_crack, ukey
    end = face_label == END
    if not end.any():
        return V, faces, face_label, face_crack, ukey
    rank = np.asarray(ukey)[:, 0]
    other = np.zeros(int(rank.max()) + 1, bool)
    other[rank[faces[~end]].ravel()] = True
    cand = np.flatnonzero(end & ~other[rank[faces]].any(axis=1))
    if len(cand) == 0:
        return V, faces, face_label, face_crack, ukey
    # a triangle is the knot's when most of it is: of 7 points (corners, edge
    # midpoints, centroid; weights 1, 1, 1, 2, 2, 2, 3 of 12) more than half in a knot
    tri = np.asarray(V, float)[faces[cand], 0:2]
    bary = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [.5, .5, 0], [0, .5, .5], [.5, 0, .5], [1 / 3, 1 / 3, 1 / 3]])
    wts = np.array([1, 1, 1, 2, 2, 2, 3]) / 12.0
    pts = np.einsum("kc,fcd->fkd", bary, tri).reshape(-1, 2)
    r, phi = growth.from_xy(pts)
    knot, _, _ = knot_field.locate(r, phi, SECTION_Z)
    hit = cand[((knot >= 0).reshape(-1, len(wts)) * wts).sum(axis=1) > 0.5]
    if len(hit) == 0:
        return V, faces, face_label, face_crack, ukey
    face_label[hit] = KNOT
    V, faces, ukey = _split_knot_vertices(V, faces, face_label, ukey, only=hit)
    return _canonical(V, faces, face_label, face_crack, ukey)


def end_knot_faces(mesh) -> np.ndarray:
    """(F,) bool: a mesh's KNOT faces on its end faces (:func:`label_end_knots`;
    their island is the end face's)."""
    from .labels import END

    isl = mesh.meta.get("island_label")
    if isl is None:
        return np.zeros(len(mesh.faces), bool)
    return (np.asarray(mesh.face_label) == KNOT) & (np.asarray(isl)[np.asarray(mesh.faces)[:, 0]] == END)


def end_faces(mesh) -> np.ndarray:
    """(F,) bool: every triangle of a mesh's end faces: END, and KNOT where a knot
    crosses them."""
    from .labels import END

    return (np.asarray(mesh.face_label) == END) | end_knot_faces(mesh)


#: Points on each knot's outline in the simulated section, put into the end caps'
#: triangulation (:func:`knot_outline_points`).
OUTLINE_POINTS = 10


def knot_outline_points(lattice) -> np.ndarray:
    """(P, 2) section points on the outline of every knot that crosses the
    simulated section, and its centre: :data:`OUTLINE_POINTS` a knot, found by
    marching out from the centroid of the knot's lattice nodes along evenly
    spread directions to the last point :meth:`KnotField.locate` puts in the
    knot. The end caps (:func:`woodgen.mesh.endcaps.retriangulate_end_faces`)
    take them as extra vertices, so their triangles follow the outline that
    :func:`label_end_knots` then labels (about 2 triangles a point)."""
    from ..simulation.knots import SECTION_Z

    kf = getattr(lattice, "knots", None)
    growth = getattr(lattice, "growth", None)
    if kf is None or len(kf) == 0 or growth is None or getattr(lattice, "knot", None) is None:
        return np.zeros((0, 2))
    knot = np.asarray(lattice.knot)
    pos = np.asarray(lattice.positions, float)
    out = []
    psi = 2 * np.pi * (np.arange(OUTLINE_POINTS) + 0.5) / OUTLINE_POINTS
    dirs = np.stack([np.cos(psi), np.sin(psi)], 1)
    for b in np.unique(knot[knot >= 0]):
        c0 = pos[knot == b].mean(axis=0)
        reach = 3.0 * float(kf.diameter[b]) / max(np.cos(kf.angle[b]), 0.2)
        t = np.linspace(0.0, reach, 96)
        q = c0[None, None, :] + t[None, :, None] * dirs[:, None, :]
        r, phi = growth.from_xy(q.reshape(-1, 2))
        k = kf.locate(r, phi, SECTION_Z)[0].reshape(len(psi), len(t))
        own = k == b
        if not own[:, 0].all():
            continue
        # the first step out of the knot along each direction
        last = np.argmin(np.c_[own, np.zeros((len(psi), 1), bool)], axis=1) - 1
        out.append(q[np.arange(len(psi)), np.clip(last, 0, len(t) - 1)])
        out.append(c0[None])
    if not out:
        return np.zeros((0, 2))
    return np.round(np.concatenate(out), 9)
