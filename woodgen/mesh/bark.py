"""Bark geometry: the pieces of :mod:`woodgen.simulation.bark` as closed shells on the log's side.

Scheme. Each bark piece is its own closed shell (every edge shared by exactly
two of its faces) lying on the wood's side surface, appended to the log's mesh
after the boolean and end caps (the log stays one closed solid; the pieces are
more closed components of the same mesh, labelled :data:`~.labels.BARK`):

* **crown**: a grid mapped onto the piece's outline (:mod:`woodgen.simulation.bark`:
  its long edges are the walls of the wandering fissures either side, its
  ends the jagged cross fissures): columns at even fractions across the piece
  (about ``perimeter / ring`` apart, an odd count, so one runs along the
  middle), rows at fixed x at most :data:`ROW_SPACING` and ``L / 12`` apart
  (plus the stem form's slicing planes, so the bark bends with the stem, and
  the plates' fissure kinks), its first and last row on the jagged ends;
  lifted radially off the outline by a profile per pattern: the crown at the
  piece's thickness, falling towards each edge by ``relief`` times that
  fissure's depth there (a furrow that narrows is shallow: ridges merge);
* **walls** round the piece's edge, from the crown's rim down to
  :data:`INNER_OFFSET` below the wood surface (so no gap opens where the wood's
  outline and the bark's chords differ by a fraction of a millimetre);
* **underside** at that depth (never seen): a ladder between the two long
  edges and a fan at each end (:func:`shell_faces`, which also makes the
  coarser shells of the levels of detail from sub-grids of the same vertices).

Lifting: a piece about to fall (:meth:`~woodgen.simulation.bark.BarkLayout.lift_phase`)
is moved out along its rays by :func:`lift_offsets`, rims first, every copy
of a point by the same amount, so the shell stays closed and never enters the wood.

Points follow the wood: a point at ``(u, h, x)`` is the outline point at rest
arc fraction ``u`` (between its two boundary nodes, at this Section's node
positions) moved ``h`` along the ray from the pith, then through the stem
form's map (:mod:`.form`) like every other vertex. Where a check opens the
bark over it splits: pieces are cut at the mouth of every check (outline
segments between two boundary nodes stretched by more than
:data:`MOUTH_STRETCH`), less :data:`MOUTH_MARGIN` either side, so the two
halves part as the check opens.

Topology over time. ``varying``: each Section has the pieces still attached
(cut at its own checks' mouths). ``stable`` (one topology): every piece is in
every Section; a fallen piece is sunk below the wood surface (its points moved
inwards by its thickness plus :data:`SINK`, and in from the log's end faces),
where it is never seen: it vanishes without a change of topology, and the
closed shells stay closed and non-degenerate. The exposed wood where it lay is
the side's, baked weathered by the time since it fell
(:mod:`woodgen.appearance.bark`).

Raw UVs (the bark's atlas island, ``('bark',)``): the crown and the walls' top
at ``(u, x)``, the side's own parametrisation; each wall's bottom pushed away
from the piece by the wall's height into the fissure (so the fissure's texels
are the walls'); the hidden underside shrunk to :data:`UNDERSIDE_UV` of the
piece round its centre (it overwrites a few texels that shade as the crown at
that point would, since the bark texture is a function of ``(u, x)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Bark points below the wood surface at the piece's underside and wall foot, m.
INNER_OFFSET = 0.0005
#: A fallen piece is sunk this far below the wood surface (stable topology), m.
SINK = 0.002
#: Outline segments longer than this times their rest length are check mouths.
MOUTH_STRETCH = 1.25
#: Bark kept back from a check's mouth on either side, m.
MOUTH_MARGIN = 0.0015
#: Largest row spacing of a piece's crown along the log, m.
ROW_SPACING = 0.08
#: Narrowest piece kept after the checks cut it, m.
MIN_WIDTH = 0.004
#: Size of the underside's UV patch relative to the piece.
UNDERSIDE_UV = 0.02


@dataclass
class BarkGeometry:
    """Per vertex of the bark part of a mesh: the parameters that place it at
    any Section (:func:`place`), and the piece each belongs to."""

    u: np.ndarray  # (V,) rest arc fraction
    h: np.ndarray  # (V,) radial offset off the wood surface, m (attached)
    x: np.ndarray  # (V,) along the log, m (straight frame)
    piece: np.ndarray  # (V,) index into the layout's pieces
    depth: np.ndarray  # (V,) m below the crown's top (for the sink: h - depth - SINK)
    faces: np.ndarray  # (F, 3) local
    uv: np.ndarray  # (V, 2) raw UV
    weld: np.ndarray  # (V,) local topological vertex id
    length: float
    q: np.ndarray = None  # (V,) 0 on a piece's rim .. 1 at its middle (lifting: edges first)
    shells: np.ndarray = None  # (S, 3) first local vertex, columns, rows of each shell's crown grid


def mouths(lattice, positions, rest_u, perimeter: float) -> np.ndarray:
    """(M, 2) rest-arc-fraction intervals of the outline open at check mouths at
    ``positions`` (widened by :data:`MOUTH_MARGIN`)."""
    b = lattice.boundary
    rest = np.asarray(lattice.positions, float)[b]
    cur = np.asarray(positions, float)[b]
    l0 = np.hypot(*(np.roll(rest, -1, axis=0) - rest).T)
    l1 = np.hypot(*(np.roll(cur, -1, axis=0) - cur).T)
    i = np.flatnonzero(l1 > MOUTH_STRETCH * l0)
    u0 = rest_u[i]
    u1 = np.where(i + 1 < len(b), rest_u[(i + 1) % len(b)], 1.0)
    m = MOUTH_MARGIN / perimeter
    return np.stack([u0 - m, u1 + m], axis=1) if len(i) else np.zeros((0, 2))


def _cut(left: np.ndarray, right: np.ndarray, holes: np.ndarray, min_du: float) -> list:
    """The band between the edge curves ``left`` and ``right`` (arc fractions at
    each row) less the check mouths ``holes`` (constant arc intervals, also one
    turn on): [(left, right, left is a mouth, right is a mouth)], parts
    narrower than ``min_du`` anywhere dropped."""
    parts = [(left, right, False, False)]
    for a0, b0 in holes:
        for a, b in ((a0, b0), (a0 + 1.0, b0 + 1.0), (a0 - 1.0, b0 - 1.0)):
            nxt = []
            for p, q, mp, mq in parts:
                if b <= p.min() or a >= q.max():
                    nxt.append((p, q, mp, mq))
                    continue
                if a > p.min():
                    nxt.append((p, np.minimum(q, a), mp, True))
                if b < q.max():
                    nxt.append((np.maximum(p, b), q, True, mq))
            parts = nxt
    return [t for t in parts if (t[1] - t[0]).min() >= min_du]


def _profile(pattern: str, d: np.ndarray, width: float, relief) -> np.ndarray:
    """Crown height over the thickness (0..1) at distance d (m) from an edge
    whose fissure is ``relief`` of the thickness deep: strips flat with narrow
    bevels, plates flat-topped with rounded shoulders, ridges blocky (a broad
    top between steep shoulders; the flakes on it are in the textures)."""
    reach = {"strips": 0.18, "plates": 0.3, "ridges": 0.4}[pattern] * width
    s = np.clip(d / max(reach, 1e-9), 0.0, 1.0)
    shape = 1.0 - (1.0 - s) ** 3 if pattern == "ridges" else 1.0 - (1.0 - s) ** 2
    return 1.0 - relief * (1.0 - shape)


def build(layout, lattice, mouth_positions, ring: int, form_planes=(), keep=None) -> BarkGeometry:
    """The bark's shells (module docstring), before placing.

    ``mouth_positions``: node positions whose check mouths cut the pieces (the
    Section's own, or the last Section's in the stable topology). ``ring``:
    columns round the whole log. ``keep``: (P,) bool, pieces to build (all when None).
    """
    from ..simulation.bark import rest_arc

    fig = layout.figures
    perim, L = layout.perimeter, layout.length
    relief, pattern = float(fig["relief"]), fig["pattern"]
    rest_u = rest_arc(lattice)
    holes = mouths(lattice, mouth_positions, rest_u, perim)
    du_grid = 1.0 / max(int(ring), 8)
    planes = np.asarray(form_planes, float)
    out = {n: [] for n in ("u", "h", "x", "depth", "uv", "weld", "faces", "piece", "q", "shells")}
    nv = nw = 0
    step = min(ROW_SPACING, L / 12.0)
    for k in range(len(layout.col)):
        if keep is not None and not keep[k]:
            continue
        j = int(layout.col[k])
        crown = float(layout.crown[k])
        # nominal ends (the cross fissures' mean x) and how far their jags reach
        s_probe = np.linspace(0.0, 1.0, 13)
        xa_s, xb_s = layout.end_x(k, s_probe)
        xa_hi, xb_lo = float(xa_s.max()), float(xb_s.min())
        xa_nom, xb_nom = float(xa_s.mean()), float(xb_s.mean())
        length = xb_lo - xa_hi
        # rows: the ends' jagged lines, then rows at fixed x between their reaches
        ul, ur = layout.piece_u(k, 0.5 * (xa_nom + xb_nom))
        width0 = float(ur - ul) * perim
        bevel = min(0.2 * width0, 0.3 * max(length, 0.0))
        lo, hi = xa_hi + bevel, xb_lo - bevel
        if hi - lo < 1e-4:
            inner_x = np.array([0.5 * (xa_hi + xb_lo)])
        else:
            n_rows = max(int(np.ceil((hi - lo) / step)), 1)
            extra = planes[(planes > lo + 1e-4) & (planes < hi - 1e-4)]
            if not layout.wander_smooth:  # the plates' fissures kink at their nodes
                nodes = -0.5 * L + (np.arange(layout.wander_nodes.shape[1]) - 1) * layout.wander_step
                extra = np.concatenate([extra, nodes[(nodes > lo + 1e-3) & (nodes < hi - 1e-3)]])
            inner_x = np.unique(np.round(np.concatenate([np.linspace(lo, hi, n_rows + 1), extra]), 9))
        x_rows = np.concatenate([[xa_nom], inner_x, [xb_nom]])  # where the edges are evaluated
        left, right = layout.piece_u(k, x_rows)
        for pl, pr, mouth_l, mouth_r in _cut(left, right, holes, MIN_WIDTH / perim):
            wmax = float((pr - pl).max())
            # at least 5 columns for ridges (a broad top between two shoulders; 3 make a saw-tooth)
            nc = max(int(np.ceil(wmax / du_grid)), 4 if pattern == "ridges" else 2)
            nc += nc % 2  # an odd count of columns: one through the middle (a ridge's crest)
            nc += 1
            s = np.linspace(0.0, 1.0, nc)
            uu = pl[None, :] + s[:, None] * (pr - pl)[None, :]  # (nc, nr)
            xx = np.broadcast_to(x_rows[None, :], uu.shape).copy()
            # the end rows on the jagged cross fissures (by the column fraction there)
            for r, which in ((0, 0), (-1, 1)):
                sc = layout.column_s(j, uu[:, r], x_rows[r])
                xx[:, r] = layout.end_x(np.full(nc, k), sc)[which]
            g = _shell(uu, xx, perim, crown, relief, pattern, layout, j, mouth_l, mouth_r, width0)
            out["u"].append(g[0]); out["h"].append(g[1]); out["x"].append(g[2]); out["depth"].append(g[3])
            out["uv"].append(g[4]); out["weld"].append(g[5] + nw); out["faces"].append(g[6] + nv)
            out["q"].append(g[7])
            out["piece"].append(np.full(len(g[0]), k, np.int64))
            out["shells"].append([nv, nc, uu.shape[1]])
            nv += len(g[0])
            nw += int(g[5].max()) + 1
    if not out["u"]:
        z = np.zeros(0)
        return BarkGeometry(z, z, z, np.zeros(0, np.int64), z, np.zeros((0, 3), np.int64),
                            np.zeros((0, 2)), np.zeros(0, np.int64), L, z, np.zeros((0, 3), np.int64))
    cat = {n: np.concatenate(v) for n, v in out.items() if n != "shells"}
    return BarkGeometry(cat["u"], cat["h"], cat["x"], cat["piece"], cat["depth"], cat["faces"].astype(np.int64),
                        cat["uv"], cat["weld"], L, cat["q"], np.asarray(out["shells"], np.int64))


def rim_order(nc: int, nr: int) -> np.ndarray:
    """Grid ids (column-major over nc x nr) of a crown grid's boundary loop,
    counter-clockwise in (u, x)."""
    grid = np.arange(nc * nr).reshape(nc, nr)
    return np.concatenate([grid[:, 0], grid[-1, 1:], grid[-2::-1, -1], grid[0, -2:0:-1]])


def shell_faces(cols: np.ndarray, rows: np.ndarray, nc: int, nr: int) -> np.ndarray:
    """Faces (local to one shell, as :func:`_shell` lays its vertices out) of
    the closed shell over the sub-grid ``cols`` x ``rows`` of its crown grid
    (both ascending, each holding the first and last): crown quads, the walls
    round the sub-grid's rim, the underside a ladder between its two long edges
    and a fan at each end row. Level 0 is every column and row; the levels of
    detail (:mod:`.lod`) take fewer, of the same vertices."""
    cols, rows = np.asarray(cols, np.int64), np.asarray(rows, np.int64)
    m, n = len(cols), len(rows)
    n0 = nc * nr
    rim = rim_order(nc, nr)
    n_rim = len(rim)
    rimpos = np.full(n0, -1, np.int64)
    rimpos[rim] = np.arange(n_rim)
    G = cols[:, None] * nr + rows[None, :]  # (m, n) grid ids of the sub-grid
    a, b, c, e = G[:-1, :-1].ravel(), G[1:, :-1].ravel(), G[1:, 1:].ravel(), G[:-1, 1:].ravel()
    faces = [np.stack([a, b, c], 1), np.stack([a, c, e], 1)]
    sub_rim = np.concatenate([G[:, 0], G[-1, 1:], G[-2::-1, -1], G[0, -2:0:-1]])
    rp = rimpos[sub_rim]
    top, foot = n0 + rp, n0 + n_rim + rp
    nxt = np.roll(np.arange(len(sub_rim)), -1)
    faces += [np.stack([top, foot[nxt], top[nxt]], 1), np.stack([top, foot, foot[nxt]], 1)]
    und = lambda g: n0 + 2 * n_rim + rimpos[g]  # noqa: E731
    mid = (m - 1) // 2
    tri = []
    # bottom end: the jagged row 0 against the corners of the next row
    for i in range(m - 1):
        apex = G[0, 1] if i < mid else G[-1, 1]
        tri.append((G[i, 0], apex, G[i + 1, 0]))
    tri.append((G[mid, 0], G[0, 1], G[-1, 1]))
    # the ladder between the long edges
    for r in range(1, n - 2):
        tri.append((G[0, r], G[0, r + 1], G[-1, r + 1]))
        tri.append((G[0, r], G[-1, r + 1], G[-1, r]))
    # top end
    T = n - 1
    for i in range(m - 1):
        apex = G[0, T - 1] if i < mid else G[-1, T - 1]
        tri.append((apex, G[i, T], G[i + 1, T]))
    tri.append((G[0, T - 1], G[mid, T], G[-1, T - 1]))
    faces.append(und(np.asarray(tri, np.int64)))
    return np.concatenate(faces).astype(np.int64)


def _shell(uu, xx, perim, crown, relief, pattern, layout, j, mouth_l, mouth_r, width0):
    """One piece's closed shell over the mapped grid ``uu``, ``xx`` (nc, nr):
    (u, h, x, depth, uv, weld, faces, q)."""
    nc, nr = uu.shape
    s = np.linspace(0.0, 1.0, nc)[:, None]
    wrow = (uu[-1] - uu[0])[None, :] * perim  # (1, nr) width at each row, m
    d_l, d_r = s * wrow, (1.0 - s) * wrow
    d_a = xx - xx[:, :1]
    d_b = xx[:, -1:] - xx
    x_mid = xx[nc // 2]
    # each edge's fissure depth: its own along x (a broken mouth edge is full depth)
    rl = np.ones(nr) * relief if mouth_l else relief * layout.depth(j, x_mid)
    rr = np.ones(nr) * relief if mouth_r else relief * layout.depth(j + 1, x_mid)
    width = float(np.median(wrow))
    prof = np.minimum.reduce([_profile(pattern, d_l, width, rl[None, :]), _profile(pattern, d_r, width, rr[None, :]),
                              _profile(pattern, d_a, width, relief), _profile(pattern, d_b, width, relief)])
    h = crown * prof
    qd = np.minimum.reduce([d_l, d_r, d_a, d_b]) / max(0.5 * width, 1e-9)
    q_grid = np.clip(qd, 0.0, 1.0)
    rim = rim_order(nc, nr)
    n_rim = len(rim)
    fu, fx, fh, fq = uu.ravel(), xx.ravel(), h.ravel(), q_grid.ravel()
    n0 = nc * nr
    faces = shell_faces(np.arange(nc), np.arange(nr), nc, nr)
    ru, rx = fu[rim], fx[rim]
    ci, ri = rim // nr, rim % nr
    # the wall foot's UV pushed out from the piece by the wall's height, across its edge
    out_u = np.where(ci == 0, -1.0, np.where(ci == nc - 1, 1.0, 0.0))
    out_x = np.where(ri == 0, -1.0, np.where(ri == nr - 1, 1.0, 0.0))
    # pushed at most nine tenths of the half fissure there, so the foot's texels
    # stay in its own fissure (woodgen.appearance.bark shades the wall by it)
    half_l = np.full(n_rim, MOUTH_MARGIN) if mouth_l else layout.half_u(j, rx) * perim
    half_r = np.full(n_rim, MOUTH_MARGIN) if mouth_r else layout.half_u(j + 1, rx) * perim
    half_end = 0.5 * float(layout.figures["fissure_width"])
    room = np.where(ci == 0, half_l, np.where(ci == nc - 1, half_r, np.inf))
    room = np.minimum(room, np.where((ri == 0) | (ri == nr - 1), half_end, np.inf))
    wall_h = np.minimum(fh[rim] + INNER_OFFSET, 0.9 * room)
    u = np.concatenate([fu, ru, ru, ru])
    x = np.concatenate([fx, rx, rx, rx])
    hh = np.concatenate([fh, fh[rim], np.full(2 * n_rim, -INNER_OFFSET)])
    q = np.concatenate([fq, fq[rim], fq[rim], fq[rim]])
    depth = np.zeros(n0 + 3 * n_rim)
    cu, cx = float(fu.mean()), float(fx.mean())
    uv = np.stack([u, x], 1).copy()
    foot = n0 + n_rim + np.arange(n_rim)
    under = n0 + 2 * n_rim + np.arange(n_rim)
    uv[foot, 0] = ru + out_u * wall_h / perim
    uv[foot, 1] = rx + out_x * wall_h
    uv[under, 0] = cu + (ru - cu) * UNDERSIDE_UV
    uv[under, 1] = cx + (rx - cx) * UNDERSIDE_UV
    weld = np.concatenate([np.arange(n0), rim, n0 + np.arange(n_rim), n0 + np.arange(n_rim)])
    return u, hh, x, depth, uv, weld, faces, q


def lift_offsets(geom: BarkGeometry, phase: np.ndarray, lift_max: float) -> np.ndarray:
    """(V,) outward offset (m) of each bark vertex of a loosening piece: its
    piece's phase p (0..1, :meth:`~woodgen.simulation.bark.BarkLayout.lift_phase`)
    lifts a point ``q`` (0 on the rim, 1 in the middle) by ``lift_max * p ** (1 + 2 q)``:
    the edges first and most, the middle later; rising with p at every point,
    and every copy of a point (crown, wall, foot, underside) by the same amount,
    so the shell moves out along its rays, closed, away from the wood."""
    if geom.q is None or not len(geom.u):
        return np.zeros(len(geom.u))
    p = np.asarray(phase, float)[geom.piece]
    return np.where(p > 0, lift_max * p ** (1.0 + 2.0 * geom.q), 0.0)


def place(geom: BarkGeometry, lattice, positions, pith, attached=None, lift=None) -> tuple[np.ndarray, np.ndarray]:
    """(plane points (V, 2), axial positions (V,)) of the bark's vertices at node
    ``positions`` (straight frame, before the stem form). ``attached``: (P,) bool
    per layout piece; pieces not attached are sunk (stable topology). ``lift``:
    (V,) outward offsets of loosening pieces (:func:`lift_offsets`), m."""
    from ..simulation.bark import rest_arc

    b = np.asarray(lattice.boundary)
    rest_u = rest_arc(lattice)
    cur = np.asarray(positions, float)[b]
    nb = len(b)
    uw = np.mod(geom.u, 1.0)  # the pieces across the side's seam wrap round
    i = np.clip(np.searchsorted(rest_u, uw, side="right") - 1, 0, nb - 1)
    u_next = np.where(i + 1 < nb, rest_u[np.minimum(i + 1, nb - 1)], 1.0)
    f = np.clip((uw - rest_u[i]) / np.maximum(u_next - rest_u[i], 1e-15), 0.0, 1.0)
    p = cur[i] * (1.0 - f)[:, None] + cur[(i + 1) % nb] * f[:, None]
    h = geom.h.copy()
    if lift is not None and len(h):
        h = h + np.asarray(lift, float)
    x = geom.x.copy()
    if attached is not None and len(h):
        gone = ~np.asarray(attached, bool)[geom.piece]
        if gone.any():
            top = np.zeros(int(geom.piece.max()) + 1)
            np.maximum.at(top, geom.piece, geom.h)
            h[gone] -= top[geom.piece[gone]] + SINK
            half = 0.5 * geom.length - SINK
            x[gone] = np.clip(x[gone], -half, half)
    r = p - np.asarray(pith, float)
    r /= np.maximum(np.hypot(r[:, 0], r[:, 1]), 1e-12)[:, None]
    return p + h[:, None] * r, x


def orient(verts3: np.ndarray, faces: np.ndarray, piece: np.ndarray) -> np.ndarray:
    """Faces wound outwards: flipped when the shells' signed volume is negative
    (every shell is built with the same winding)."""
    if len(faces) == 0:
        return faces
    a, b, c = verts3[faces[:, 0]], verts3[faces[:, 1]], verts3[faces[:, 2]]
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    return faces if vol > 0 else faces[:, [0, 2, 1]]


def face_attached(bark, faces, t, n_vertices) -> np.ndarray:
    """(F,) bool: faces of bark pieces attached at time t (True off the bark)."""
    geom, lay, first = bark
    piece = np.full(n_vertices, -1, np.int64)
    piece[first:first + len(geom.piece)] = geom.piece
    p = piece[faces[:, 0]]
    att = lay.attached(t)
    return np.where(p >= 0, att[np.maximum(p, 0)], True)


def bark_shells(bark) -> np.ndarray:
    """(S, 3) int: each bark shell's first vertex in the mesh, and its crown
    grid's columns and rows (``meta['bark_shells']``, for :mod:`.lod`)."""
    geom, _, first = bark
    sh = np.asarray(geom.shells if geom.shells is not None else np.zeros((0, 3)), np.int64).reshape(-1, 3).copy()
    sh[:, 0] += int(first)
    return sh
