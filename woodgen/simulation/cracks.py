"""Cracks: broken springs grouped into connected runs, ordered and classified.

Grouping
--------
Two broken springs belong to the same crack when their triangles share a node:
this joins the broken edges of one triangle (a crack crossing the lattice cuts a
chain of triangles, each entered through one broken edge and left through
another), springs meeting at a node (a wide crack can run through a node), and a
crack bridged by a single intact spring (a one-cell ligament the linear model
leaves standing across an open crack). Components are found with
``scipy.sparse.csgraph.connected_components``.

A network can hold runs of different kinds: with a weak ring boundary, radial
checks run into ring shakes and join them in one connected network, which a
single kind would misname (a 5.6 m network on a 2,000-node lattice, 23 % of it
radial, was all called a radial check). So every connected run of at least
:data:`SHAKE_MIN_SPRINGS` broken springs whose local direction (below) follows the
ring, and that spans at least :data:`SHAKE_MIN_EXTENT` of the radius (a physical
size, so a finer lattice does not cut out more and shorter shakes), is cut out as a
crack of its own; the rest of its network falls into the
connected pieces left, each a crack.

Identity
--------
A crack's ``id`` is the index of its oldest spring (smallest ``(break_section,
spring index)``). Springs never heal, so a crack keeps its id as it grows; when two
cracks merge, the merged crack has the older one's id.

Ordering and geometry
---------------------
The mouth is the broken outline edge (an edge of a single triangle) if the crack
reaches the surface (the widest one if several), else the spring nearest the
bark. Springs are listed by breadth-first distance from the mouth (ties by index);
the polyline runs from the mouth to the farthest spring along the breadth-first
tree (the main branch), through the broken springs' midpoints in the deformed
section (the thesis's drawing rule: the crack converges at the midpoints).
``length`` is the polyline's length,
``total_length`` adds the side branches. ``depth`` = outer radius - smallest ring
radius of the crack's nodes.

Width
-----
A crack's width at a point of its polyline is the separation of its two flanks
there, measured across the crack: not the broken spring's elongation, which is
the flank separation times the cosine between the spring and the crack's normal
(plus the sliding of the flanks along it) and jumped by a median 54 % between
neighbouring points of one crack (default hinoki, 10,000 nodes, last Section),
reflecting the springs' orientations, not the opening.

At each polyline point ``p`` (green position ``P``, the broken spring's midpoint
in the undeformed section):

1. The crack's direction ``t0`` is the principal axis of the crack's spring
   midpoints within :data:`WINDOW` lattice spacings of ``P`` (green section; the
   chord of the neighbouring points when fewer than three), ``n0`` its normal.
2. The flanks are sampled at the lattice nodes ``A`` and ``B`` nearest to
   ``P -+`` :data:`FLANK_OFFSET` spacings along ``n0``: past the crack's own
   zig-zag and any second strand beside it (a split crack, or damage along a wide
   one), whose opening belongs to the crack's.
3. The flanks' own deformation (shrinkage, elastic strain, rotation) is taken
   out with ``F``, the mean of the deformation gradients of the intact triangles
   (no broken edge) around ``A`` and around ``B``:
   ``jump = (x_B - x_A) - F (X_B - X_A)``, x deformed and X green positions;
   the width is its component on the deformed normal ``n = F^-T n0 / |.|``,
   clipped at 0 (a broken spring carries no compression, so closed flanks may
   overlap a little: the crack is shut there).
4. Light smoothing along the crack: a running median of 3 (one point's outlier,
   where ``A`` or ``B`` lands on another crack), then a moving average over
   +-:data:`SMOOTH` spacings of arc length whose window shrinks to nothing at
   the ends (the mouth and tip values are kept; the area under the width changes
   by -1.6 % to +3.0 % over the Sections of the two runs below, the median's
   removal of outliers).

Measured at the last Section of the default hinoki (0.3 m, 10,000 nodes x 24
Sections, 5 years) / Norway spruce (0.32 m, 4 years): the median relative jump
``|w[i+1] - w[i]| / max(w[i], w[i+1])`` between neighbouring points is 0.066 /
0.051 (0.54 / 0.46 with the elongations; 0.070 / 0.058 over all Sections). The
opening area (trapezoid integral of width along the polyline,
:func:`woodgen.mesh.crack_volumes.crack_opening_area`) is 596 / 1,540 mm^2 (471 / 1,136 with
the elongations, which count each point at the cosine of its spring's angle to
the normal), 1.43 / 1.48 x the sum over broken springs of opening x facet (the
integral of the opening along the crack's true length; the polyline, zig-zagging
between spring midpoints, is 1.15-1.25x longer). The main checks run from 3.7 /
7.1 mm at the bark to 0.28 / 0.20 mm at the tip. Surface checks breathe with
the seasons: while the shell dries and is in tension they are V-shaped,
widest at the bark; after the drying stresses reverse, and in wet Sections, the
shell closes many mouths (width near 0 at the bark, open below, which the
elongations showed as well).

The mechanics never see the widths: node positions, broken springs and the
polylines are those of the simulation, unchanged.

Classification (:data:`woodgen.simulation.states.CRACK_KINDS`)
---------------------------------------------------
Per broken spring, the crack's local direction is the principal axis of the
crack's spring midpoints within :data:`WINDOW` lattice spacings; the fraction of
the crack's springs (= of its broken length) running within 30 degrees of the
local radial direction, and within 30 degrees of the tangential (ring) direction.

- ``ring_shake``: runs along a ring (tangential fraction > radial fraction and
  > :data:`SHAKE_FRACTION`);
- ``surface_check``: otherwise, opens at the bark side and is shallow
  (depth <= :data:`SHALLOW` of the radius);
- ``heart_check``: does not reach the surface and its inner end lies within
  :data:`HEART_ZONE` of the radius from the pith;
- ``radial_check``: all other cracks (deep checks from the surface, interior
  radial cracks).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from . import _crack_kernels as K
from .lattice import Lattice
from .graph import triangle_springs
from .states import CRACK_KINDS, Crack

#: Depth below which a surface-opening crack is a surface check (fraction of R).
SHALLOW = 0.2
#: Radius (fraction of R) within which a crack's inner end makes it a heart check.
HEART_ZONE = 0.25
#: Tangential-running length fraction above which a crack is a ring shake.
SHAKE_FRACTION = 0.5
#: A run of at least this many broken springs along a ring (local direction
#: within 30 degrees of the ring) is a crack of its own, cut out of its network.
SHAKE_MIN_SPRINGS = 6
#: ...and spans at least this fraction of the outer radius (the diagonal of its
#: midpoints' bounding box; 15 mm in a 0.3 m log).
SHAKE_MIN_EXTENT = 0.1
#: Radius (in lattice spacings) of the window of crack midpoints whose principal
#: axis gives the crack's local direction.
WINDOW = 3.0
#: cos(30 degrees)^2 and sin(30 degrees)^2: the "within 30 degrees" test.
_COS2_30 = 0.75
#: Distance (lattice spacings) from the crack's centre line, on either side, of
#: the flank nodes whose separation is the crack's width (module docstring).
FLANK_OFFSET = 2.0
#: Half-width (lattice spacings of arc length) of the moving average smoothing
#: the width along the crack.
SMOOTH = 1.0


class CrackTracker:
    """Builds the per-Section crack lists of one simulation (see module docstring).

    Parameters
    ----------
    lattice : Lattice
    """

    def __init__(self, lattice: Lattice):
        self.lattice = lattice
        self.tri_springs = triangle_springs(lattice)
        ms = lattice.n_springs
        # springs on the outline: edges of a single triangle
        count = np.bincount(self.tri_springs.ravel(), minlength=ms)
        self.outline = count == 1
        self.on_boundary = np.zeros(lattice.n_nodes, dtype=bool)
        self.on_boundary[lattice.boundary] = True
        # spring adjacency through shared triangles (each triangle joins its 3 edges)
        t = self.tri_springs
        a = np.concatenate([t[:, 0], t[:, 1], t[:, 2]])
        b = np.concatenate([t[:, 1], t[:, 2], t[:, 0]])
        self._ea, self._eb = a, b
        # per spring: its two nodes and the opposite vertices of its (1 or 2) triangles
        ms_ = lattice.n_springs
        ext = np.full((ms_, 4), -1, dtype=np.int64)
        ext[:, 0], ext[:, 1] = lattice.springs[:, 0], lattice.springs[:, 1]
        tri = lattice.triangles
        for c in range(3):
            sidx = t[:, c]
            opp = tri[:, (c + 2) % 3]
            first = ext[sidx, 2] < 0
            ext[sidx[first], 2] = opp[first]
            ext[sidx[~first], 3] = opp[~first]
        self.ext_nodes = ext
        sp_ = lattice.springs
        self.mid_radius = 0.5 * (lattice.radius[sp_[:, 0]] + lattice.radius[sp_[:, 1]])
        self.min_radius = np.minimum(lattice.radius[sp_[:, 0]], lattice.radius[sp_[:, 1]])
        rd = lattice.radial_dir[sp_[:, 0]] + lattice.radial_dir[sp_[:, 1]]
        self.radial = rd / np.maximum(np.hypot(rd[:, 0], rd[:, 1]), 1e-300)[:, None]
        self.spacing = float(lattice.meta.get("spacing", np.median(lattice.rest_length)))
        self.mid0 = 0.5 * (lattice.positions[sp_[:, 0]] + lattice.positions[sp_[:, 1]])
        self._flank = None   # node tree, node -> triangle lists, green triangle frames (lazy)
        self._last_n = -1
        self._last = []

    def update(self, section: int, broken: np.ndarray, break_section: np.ndarray,
               positions: np.ndarray, opening: np.ndarray) -> list[Crack]:
        """The cracks at this Section. ``broken`` (M,) bool, ``break_section`` (M,)
        int, ``positions`` (N, 2) deformed, m, ``opening`` (M,) m."""
        return find_cracks(self, broken, break_section, positions, opening)


def classify(result):
    """The cracks stage: fill ``cracks`` of every state of a
    :class:`~woodgen.simulation.states.SimulationResult` that has none yet, from its broken
    springs, node positions and openings (each Section on its own; a crack's id
    and opening Section come from ``result.break_section``). Returns ``result``."""
    todo = [st for st in result.states if st.cracks is None]
    if todo:
        tracker = CrackTracker(result.lattice)
        brk = np.asarray(result.break_section)
        for st in todo:
            st.cracks = tracker.update(st.index, st.broken, brk, np.asarray(st.positions, float),
                                       np.asarray(st.opening, float))
    return result


def _flank_geometry(tr: CrackTracker):
    """The green lattice's data the flank widths need, built once: a KD-tree of
    the nodes and each node's triangles (CSR)."""
    if tr._flank is None:
        from scipy.spatial import cKDTree

        lat = tr.lattice
        node = lat.triangles.ravel()
        own = np.repeat(np.arange(len(lat.triangles), dtype=np.int32), 3)
        o = np.argsort(node, kind="stable")
        ptr = np.searchsorted(node[o], np.arange(lat.n_nodes + 1)).astype(np.int64)
        tr._flank = (cKDTree(lat.positions), ptr, own[o])
    return tr._flank


def _node_gradients(tr: CrackTracker, nodes: np.ndarray, positions: np.ndarray,
                    intact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, 2, 2) area-weighted mean deformation gradient of the intact triangles
    around each of ``nodes``, and whether the node has any."""
    _, ptr, tri_of = _flank_geometry(tr)
    tri = tr.lattice.triangles
    cnt = ptr[nodes + 1] - ptr[nodes]
    own = np.repeat(np.arange(len(nodes)), cnt)
    t = tri_of[np.repeat(ptr[nodes] - (np.cumsum(cnt) - cnt), cnt) + np.arange(int(cnt.sum()))]
    ok = intact[t]
    t, own = t[ok], own[ok]
    p = tr.lattice.positions[tri[t]]
    q = positions[tri[t]]
    dm = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]], axis=2)   # columns: green edges
    ds = np.stack([q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]], axis=2)   # deformed
    area = 0.5 * np.abs(np.linalg.det(dm))
    f = ds @ np.linalg.inv(dm) * area[:, None, None]
    out = np.zeros((len(nodes), 2, 2))
    w = np.bincount(own, area, len(nodes))
    for i in range(2):
        for j in range(2):
            out[:, i, j] = np.bincount(own, f[:, i, j], len(nodes))
    has = w > 0
    out[has] /= w[has, None, None]
    return out, has


def _smooth(w: np.ndarray, s: np.ndarray, half: float) -> np.ndarray:
    """A running median of 3, then a moving average over +-``half`` of arc length
    ``s`` (trapezoid integral of the piecewise linear width), the window shrinking
    to nothing at either end: end values kept."""
    if len(w) < 3:
        return w
    w = w.copy()
    w[1:-1] = np.median(np.stack([w[:-2], w[1:-1], w[2:]]), axis=0)
    h = np.minimum(half, np.minimum(s - s[0], s[-1] - s))
    cw = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(s))])
    area = np.interp(s + h, s, cw) - np.interp(s - h, s, cw)
    return np.where(h > 0, area / np.where(h > 0, 2.0 * h, 1.0), w)


def flank_widths(tr: CrackTracker, idx: np.ndarray, gidx: np.ndarray, paths: list,
                 positions: np.ndarray, broken: np.ndarray) -> list:
    """Width along each crack's polyline: the separation of its two flanks
    (module docstring, "Width"). ``idx`` are the broken springs, ``gidx`` each
    one's crack, ``paths[g]`` the polyline's springs of crack g (indices into
    ``idx``), ``positions`` (N, 2) deformed, m. Returns one (P,) array per crack, m."""
    lat = tr.lattice
    X = lat.positions
    positions = np.asarray(positions, dtype=np.float64)
    m0 = tr.mid0[idx]
    sizes = np.array([len(p) for p in paths], dtype=np.int64)
    pts = np.concatenate(paths).astype(np.int64)
    n_ = len(pts)
    crack_of = np.repeat(np.arange(len(paths)), sizes)
    start = np.cumsum(sizes) - sizes
    # chord of the neighbouring points (a lone spring: across the spring), and arc length
    pos_in = np.arange(n_) - np.repeat(start, sizes)
    last = np.repeat(start + sizes - 1, sizes)
    first = np.repeat(start, sizes)
    lo = np.maximum(np.arange(n_) - 1, first)
    hi = np.minimum(np.arange(n_) + 1, last)
    chord = m0[pts[hi]] - m0[pts[lo]]
    lone = sizes[crack_of] == 1
    if lone.any():
        sp_ = lat.springs[idx[pts[lone]]]
        d = X[sp_[:, 1]] - X[sp_[:, 0]]
        chord[lone] = np.stack([-d[:, 1], d[:, 0]], axis=1)
    seg = np.hypot(*(m0[pts[1:]] - m0[pts[:-1]]).T)
    seg = np.concatenate([[0.0], seg])
    seg[pos_in == 0] = 0.0
    s0 = np.cumsum(seg)
    s0 -= s0[first]
    # principal axis of the crack's midpoints within WINDOW spacings
    from scipy.spatial import cKDTree

    near = cKDTree(m0[pts]).sparse_distance_matrix(cKDTree(m0), WINDOW * tr.spacing, output_type="coo_matrix")
    pi, kj = near.row.astype(np.int64), near.col.astype(np.int64)
    same = gidx[kj] == crack_of[pi]
    pi, kj = pi[same], kj[same]
    o = np.lexsort((kj, pi))          # a fixed summation order: identical widths every run
    pi, kj = pi[o], kj[o]
    cnt = np.bincount(pi, minlength=n_)
    c = np.stack([np.bincount(pi, m0[kj, a], n_) for a in range(2)], axis=1) / np.maximum(cnt, 1)[:, None]
    dx, dy = (m0[kj] - c[pi]).T
    cxx, cxy, cyy = (np.bincount(pi, v, n_) for v in (dx * dx, dx * dy, dy * dy))
    ang = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    t0 = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    few = cnt < 3
    t0[few] = chord[few] / np.maximum(np.hypot(*chord[few].T), 1e-300)[:, None]
    t0 *= np.where((t0 * chord).sum(axis=1) < 0, -1.0, 1.0)[:, None]
    n0 = np.stack([-t0[:, 1], t0[:, 0]], axis=1)
    # flank nodes either side, and the flanks' deformation
    tree = _flank_geometry(tr)[0]
    p0 = m0[pts]
    off = FLANK_OFFSET * tr.spacing
    _, a = tree.query(p0 - off * n0)
    _, b = tree.query(p0 + off * n0)
    intact = ~broken[tr.tri_springs].any(axis=1)
    g, has = _node_gradients(tr, np.concatenate([a, b]).astype(np.int64), positions, intact)
    ga, gb, ha, hb = g[:n_], g[n_:], has[:n_], has[n_:]
    ga = np.where(ha[:, None, None], ga, gb)
    gb = np.where(hb[:, None, None], gb, ga)
    fm = 0.5 * (ga + gb)
    fm[~(ha | hb)] = np.eye(2)
    n = np.einsum("kji,kj->ki", np.linalg.inv(fm), n0)          # F^-T n0
    n /= np.maximum(np.hypot(*n.T), 1e-300)[:, None]
    jump = positions[b] - positions[a] - np.einsum("kij,kj->ki", fm, X[b] - X[a])
    w = np.maximum((n * jump).sum(axis=1), 0.0)
    half = SMOOTH * tr.spacing
    return [_smooth(w[s:s + k], s0[s:s + k], half) for s, k in zip(start, sizes)]


def _mouths(tr: CrackTracker, idx: np.ndarray, gidx: np.ndarray, ngroups: int,
            opening: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per crack: whether it opens at the surface, and its mouth (module
    docstring), as an index into ``idx`` (the broken springs); ``gidx`` is each
    broken spring's crack. A crack opens at the surface through a broken outline
    edge, or else through a boundary node that two of its springs share."""
    lat = tr.lattice
    surf_spring = tr.outline[idx].copy()
    group_surf = np.zeros(ngroups, dtype=bool)
    group_surf[gidx[surf_spring]] = True
    loc = np.flatnonzero(~group_surf[gidx])
    if len(loc):
        ends = lat.springs[idx[loc]].ravel()
        own = np.repeat(loc, 2)
        onb = tr.on_boundary[ends]
        own, key = own[onb], gidx[own[onb]] * lat.n_nodes + ends[onb]
        _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
        surf_spring[own[cnt[inv] >= 2]] = True
        group_surf[gidx[surf_spring]] = True
    # the widest surface spring, else the spring nearest the bark; ties: the
    # smallest spring index
    value = np.where(group_surf[gidx], np.where(surf_spring, opening[idx], -np.inf),
                     tr.mid_radius[idx])
    local = np.arange(len(idx))
    o = np.lexsort((local, -value, gidx))
    first = np.ones(len(o), dtype=bool)
    first[1:] = gidx[o[1:]] != gidx[o[:-1]]
    return group_surf, o[first].astype(np.int64)


def _adjacency(ea: np.ndarray, eb: np.ndarray, nb: int, keep: np.ndarray | None = None):
    """Symmetric (nb, nb) CSR adjacency of the broken springs from the edges
    ``ea``-``eb`` (those where ``keep`` is True)."""
    if keep is not None:
        ea, eb = ea[keep], eb[keep]
    g = sp.coo_matrix((np.ones(len(ea)), (ea, eb)), shape=(nb, nb)).tocsr()
    return g + g.T


def _split_shakes(labels: np.ndarray, graph, ea: np.ndarray, eb: np.ndarray,
                  ring: np.ndarray, mids: np.ndarray, min_extent: float):
    """Cut the ring-running runs out of the crack networks (module docstring,
    "Grouping"): a connected run of at least :data:`SHAKE_MIN_SPRINGS` broken
    springs whose local direction follows the ring, and whose midpoints ``mids``
    span at least ``min_extent`` (m), becomes a crack of its own, and
    the rest of its network falls into the connected pieces left. ``labels`` are
    the networks, ``graph`` their adjacency (edges ``ea``-``eb``), ``ring`` the
    ring-running springs. Returns (number of cracks, labels, adjacency within a
    crack)."""
    nb = len(labels)
    _, lab_r = csgraph.connected_components(_adjacency(ea, eb, nb, ring[ea] & ring[eb]), directed=False)
    size = np.bincount(lab_r)
    n_r = len(size)
    lo = np.full((n_r, 2), np.inf)
    hi = np.full((n_r, 2), -np.inf)
    np.minimum.at(lo, lab_r, mids)
    np.maximum.at(hi, lab_r, mids)
    span = np.hypot(*(hi - lo).T)
    cut = ring & (size[lab_r] >= SHAKE_MIN_SPRINGS) & (span[lab_r] >= min_extent)
    if not cut.any():
        return int(labels.max()) + 1, labels, graph
    n_rest, lab_rest = csgraph.connected_components(_adjacency(ea, eb, nb, ~cut[ea] & ~cut[eb]), directed=False)
    _, lab_cut = np.unique(lab_r[cut], return_inverse=True)
    new = lab_rest.copy()
    new[cut] = n_rest + lab_cut
    _, new = np.unique(new, return_inverse=True)  # dense 0..n-1
    return int(new.max()) + 1, new.astype(labels.dtype), _adjacency(ea, eb, nb, new[ea] == new[eb])


def find_cracks(tr: CrackTracker, broken: np.ndarray, break_section: np.ndarray,
                positions: np.ndarray, opening: np.ndarray) -> list[Crack]:
    """Group, order and classify the broken springs (module docstring)."""
    idx = np.flatnonzero(broken)
    if len(idx) == 0:
        return []
    mids, c2_all, graph, key_age, groups, gidx = _group_broken(tr, idx, break_section, positions)
    surf, mouths = _mouths(tr, idx, gidx, len(groups), opening)
    # breadth-first tree of every crack from its mouth, all at once
    bfs_all, pred_all, dist_all, offs = K.bfs_forest(graph.indptr.astype(np.int64),
                                                     graph.indices.astype(np.int64), mouths)
    cracks = []
    paths = []
    for gi, grp in enumerate(groups):
        c, path = _crack_of_group(tr, idx, grp, key_age, bool(surf[gi]), int(mouths[gi]),
                                  bfs_all[offs[gi]:offs[gi + 1]], pred_all, dist_all,
                                  mids, c2_all, break_section)
        paths.append(path)
        cracks.append(c)
    for c, w in zip(cracks, flank_widths(tr, idx, gidx, paths, positions, broken)):
        c.width = w
    cracks.sort(key=lambda c: (c.opened_section, c.id))
    return cracks


def _adjacent_pairs(tr: CrackTracker, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (local indices into ``idx``) of broken springs whose triangles share a node."""
    # Adjacent: the two springs' triangles share a node. This joins springs of one
    # triangle, springs meeting at a node (a wide crack can run through a node)
    # and a crack bridged by a single intact spring (a ligament one cell long).
    ext = tr.ext_nodes[idx]                       # (B, 4) nodes of the spring's triangles
    nodes = ext.ravel()
    owner = np.repeat(np.arange(len(idx)), ext.shape[1])
    ok = nodes >= 0
    nodes, owner = nodes[ok], owner[ok]
    o = np.lexsort((owner, nodes))
    nodes, owner = nodes[o], owner[o]
    same = (nodes[1:] == nodes[:-1]) & (owner[1:] != owner[:-1])
    ea, eb = owner[:-1][same], owner[1:][same]
    return ea, eb


def _group_broken(tr: CrackTracker, idx: np.ndarray, break_section: np.ndarray,
                  positions: np.ndarray):
    """The broken springs' networks, with the ring shakes cut out, as groups.

    Returns the broken springs' midpoints, their local crack-direction cos^2, the
    adjacency graph (sorted indices), the age key of each broken spring, the groups
    (local indices, in order of their oldest spring) and the group of each spring.
    """
    lat = tr.lattice
    ea, eb = _adjacent_pairs(tr, idx)
    nb = len(idx)
    graph = _adjacency(ea, eb, nb)
    _, labels = csgraph.connected_components(graph, directed=False)
    sp_ = lat.springs
    mids = 0.5 * (positions[sp_[idx, 0]] + positions[sp_[idx, 1]]).astype(np.float64)
    # local crack direction at every broken spring, all networks at once
    c2_all = K.local_axis_cos2(mids, labels.astype(np.int64), (WINDOW * tr.spacing) ** 2, tr.radial[idx],
                               1.0 - lat.cos2_theta[idx])
    ncomp, labels, graph = _split_shakes(labels, graph, ea, eb, c2_all <= 1.0 - _COS2_30, mids,
                                         SHAKE_MIN_EXTENT * lat.outer_radius)
    graph.sort_indices()
    # components in order of their oldest spring: stable ids, stable list order
    key_age = break_section[idx].astype(np.int64) * (lat.n_springs + 1) + idx
    order = np.lexsort((key_age, labels))
    bounds = np.flatnonzero(np.diff(labels[order])) + 1
    groups = np.split(order, bounds)
    comp_of = labels[order[np.concatenate([[0], bounds])]]  # label of each group
    rank_of = np.empty(ncomp, dtype=np.int64)
    rank_of[comp_of] = np.arange(ncomp)
    gidx = rank_of[labels]                                  # group of each broken spring
    return mids, c2_all, graph, key_age, groups, gidx


def _crack_of_group(tr: CrackTracker, idx: np.ndarray, grp: np.ndarray, key_age: np.ndarray,
                    reaches: bool, start: int, bfs: np.ndarray, pred_all: np.ndarray,
                    dist_all: np.ndarray, mids: np.ndarray, c2_all: np.ndarray,
                    break_section: np.ndarray):
    """One group's Crack (width not yet set) and its main path (local indices)."""
    lat = tr.lattice
    R = lat.outer_radius
    grp = np.sort(grp)  # local indices, ascending spring index
    gs = idx[grp]
    oldest = grp[np.argmin(key_age[grp])]
    cid = int(idx[oldest])
    dist = dist_all[grp]
    ordered = np.lexsort((gs, dist))      # positions in grp
    path, poly, length = _main_path(grp, ordered, start, pred_all, mids)
    total_length = _tree_length(bfs, pred_all, mids)
    radial_frac, tang_frac = _direction_fractions(lat, grp, gs, c2_all)
    depth = float(R - tr.min_radius[gs].min())
    inner = float(tr.min_radius[gs].min() / R)
    kind = _crack_kind(radial_frac, tang_frac, reaches, depth, inner, R)
    springs_ordered = gs[ordered].astype(np.int32)
    c = Crack(id=cid, kind=kind, springs=springs_ordered, polyline=poly, width=None,
              length=length, depth=depth, opened_section=int(break_section[idx[oldest]]),
              reaches_surface=reaches)
    rank = np.empty(len(ordered), dtype=np.int64)
    rank[ordered] = np.arange(len(ordered))
    c.path = rank[np.searchsorted(grp, path)]          # indices into c.springs of the polyline's springs
    c.total_length = total_length
    c.radial_fraction = radial_frac
    c.tangential_fraction = tang_frac
    return c, path


def _main_path(grp: np.ndarray, ordered: np.ndarray, start: int, pred_all: np.ndarray,
               mids: np.ndarray):
    """The main branch from the mouth to the farthest spring: local indices, polyline, length."""
    far = int(grp[ordered[-1]])
    path = [far]
    while path[-1] != start:
        path.append(int(pred_all[path[-1]]))
    path = np.array(path[::-1])           # local indices
    poly = mids[path]
    seg = np.diff(poly, axis=0)
    length = float(np.hypot(seg[:, 0], seg[:, 1]).sum()) if len(seg) else 0.0
    return path, poly, length


def _tree_length(bfs: np.ndarray, pred_all: np.ndarray, mids: np.ndarray) -> float:
    """Length of all the breadth-first tree's edges (the side branches included)."""
    child = bfs[1:]
    parent = pred_all[child]
    step = mids[child] - mids[parent]
    dl = np.hypot(step[:, 0], step[:, 1])
    return float(dl.sum())


def _direction_fractions(lat, grp: np.ndarray, gs: np.ndarray,
                         c2_all: np.ndarray) -> tuple[float, float]:
    """Fractions of the crack running radially and along the ring."""
    if len(grp) >= 3:
        # Local direction at each broken spring: principal axis of the crack's
        # midpoints within WINDOW spacings (robust to the ~30 degree zig-zag
        # of a crack across triangles), compared with the local radial.
        c2 = c2_all[grp]
        radial_frac = float(np.mean(c2 >= _COS2_30))
        tang_frac = float(np.mean(c2 <= 1.0 - _COS2_30))
    else:
        # one or two broken springs: the crack runs across the springs
        c2s = float(np.mean(lat.cos2_theta[gs]))
        radial_frac = 1.0 if c2s <= 1.0 - _COS2_30 else 0.0
        tang_frac = 1.0 if c2s >= _COS2_30 else 0.0
    return radial_frac, tang_frac


def _crack_kind(radial_frac: float, tang_frac: float, reaches: bool, depth: float,
                inner: float, R: float) -> str:
    """The crack's kind (one of CRACK_KINDS) from its direction, depth and extent."""
    if tang_frac > max(radial_frac, SHAKE_FRACTION):
        kind = "ring_shake"
    elif reaches and depth <= SHALLOW * R:
        kind = "surface_check"
    elif not reaches and inner <= HEART_ZONE:
        kind = "heart_check"
    else:
        kind = "radial_check"
    assert kind in CRACK_KINDS
    return kind
