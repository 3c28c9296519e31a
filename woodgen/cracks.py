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
section (the thesis's drawing rule: the crack converges at the midpoints). Width
is the opening of those springs. ``length`` is the polyline's length,
``total_length`` adds the side branches. ``depth`` = outer radius - smallest ring
radius of the crack's nodes.

Classification (:data:`woodgen.states.CRACK_KINDS`)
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

from . import _kernels as K
from .lattice import Lattice
from .moisture import triangle_springs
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
        self._last_n = -1
        self._last = []

    def update(self, section: int, broken: np.ndarray, break_section: np.ndarray,
               positions: np.ndarray, opening: np.ndarray) -> list[Crack]:
        """The cracks at this Section. ``broken`` (M,) bool, ``break_section`` (M,)
        int, ``positions`` (N, 2) deformed, m, ``opening`` (M,) m."""
        return find_cracks(self, broken, break_section, positions, opening)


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
    lat = tr.lattice
    idx = np.flatnonzero(broken)
    if len(idx) == 0:
        return []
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
    surf, mouths = _mouths(tr, idx, gidx, len(groups), opening)
    # breadth-first tree of every crack from its mouth, all at once
    bfs_all, pred_all, dist_all, offs = K.bfs_forest(graph.indptr.astype(np.int64),
                                                     graph.indices.astype(np.int64), mouths)
    cracks = []
    R = lat.outer_radius
    for gi, grp in enumerate(groups):
        grp = np.sort(grp)  # local indices, ascending spring index
        gs = idx[grp]
        oldest = grp[np.argmin(key_age[grp])]
        cid = int(idx[oldest])
        reaches = bool(surf[gi])
        start = int(mouths[gi])
        bfs = bfs_all[offs[gi]:offs[gi + 1]]
        dist = dist_all[grp]
        ordered = np.lexsort((gs, dist))      # positions in grp
        far = int(grp[ordered[-1]])
        path = [far]
        while path[-1] != start:
            path.append(int(pred_all[path[-1]]))
        path = np.array(path[::-1])           # local indices
        poly = mids[path]
        width = opening[idx[path]].astype(np.float64)
        seg = np.diff(poly, axis=0)
        length = float(np.hypot(seg[:, 0], seg[:, 1]).sum()) if len(seg) else 0.0
        # classification over all tree edges
        child = bfs[1:]
        parent = pred_all[child]
        step = mids[child] - mids[parent]
        dl = np.hypot(step[:, 0], step[:, 1])
        total_length = float(dl.sum())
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
        depth = float(R - tr.min_radius[gs].min())
        inner = float(tr.min_radius[gs].min() / R)
        if tang_frac > max(radial_frac, SHAKE_FRACTION):
            kind = "ring_shake"
        elif reaches and depth <= SHALLOW * R:
            kind = "surface_check"
        elif not reaches and inner <= HEART_ZONE:
            kind = "heart_check"
        else:
            kind = "radial_check"
        assert kind in CRACK_KINDS
        springs_ordered = gs[ordered].astype(np.int32)
        c = Crack(id=cid, kind=kind, springs=springs_ordered, polyline=poly, width=width,
                  length=length, depth=depth, opened_section=int(break_section[idx[oldest]]),
                  reaches_surface=reaches)
        rank = np.empty(len(ordered), dtype=np.int64)
        rank[ordered] = np.arange(len(ordered))
        c.path = rank[np.searchsorted(grp, path)]          # indices into c.springs of the polyline's springs
        c.total_length = total_length
        c.radial_fraction = radial_frac
        c.tangential_fraction = tang_frac
        cracks.append(c)
    cracks.sort(key=lambda c: (c.opened_section, c.id))
    return cracks
