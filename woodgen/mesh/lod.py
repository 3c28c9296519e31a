"""Levels of detail: the log's mesh simplified to a chain of triangle budgets.

:func:`build_lods` turns a :class:`~.sequence.MeshSequence` into one sequence per
level: level 0 is the input itself, level k keeps about ``ratios[k]`` of its
triangles (:data:`DEFAULT_RATIOS`: 1, 1/4, 1/16 and :data:`FLOOR_TRIANGLES`, a few
hundred triangles, for the last level).

The floor level (a ratio of 0, the last of the default chain) is the log as a
textured prism (:func:`prism_faces`): k points of the outline on each of the side's
vertex rows (the two rims), joined by strips, and each end rim's polygon filled
with k - 2 triangles, about :data:`FLOOR_TRIANGLES` in all, made of level 0's own
vertices. The simplifier cannot get there: it stopped at 1,086 triangles on the
default asset (17,008 at level 0, 47 cracks), because every crack wall is a UV
island of its own and split vertices are seams it only collapses along the
seam, so each crack keeps its walls' outlines and the side and end faces keep a
vertex at each check mouth: on a synthetic log of 40 cracks (25,990 triangles)
meshoptimizer alone stops at 1,015 triangles for a target of 300, 1,003 without
the error bound (so not the bound), 1,122 after the repairs, 624 of them on the
walls (15.6 a crack). At the floor the checks are drawn by the baked textures
(the side and each end face are one affine UV island each, so level 0's UVs map
them as at level 0), the walls are left out. Where a prism cannot be made (no two
full side rows, an end rim without end-grain copies, a flipped face at some
Section) the floor falls back to the simplifier.

The other levels are meshoptimizer's (``meshopt_simplifyWithAttributes``, edge
collapses under a quadric error with attributes), stopped at the level's
triangle target or at an error of :data:`MAX_ERROR_OF_DIAMETER` of the log's
diameter, whichever comes first. Like the prism, it keeps a subset
of the original vertices and only re-indexes them, so:

* every per-vertex attribute (UV, labels, ring data, the appearance stage's
  vertex colours) of a level is the original's, picked by
  ``meta['lod_source']`` (the original vertex of each kept vertex); textures
  baked for level 0 fit every level;
* split vertices (one position, several copies, where the label, the crack or the
  UV island changes) are seams for meshoptimizer, which collapses seam edges only
  along the seam: UV islands keep their borders and no triangle spans two
  islands or two labels (each kept triangle lies in one label: its corners come
  from one island);
* under the stable topology one simplified face list serves every Section: the
  simplification is computed on the last Section (the one topology holds every
  crack at its final opening) and its index buffer re-indexes every Section's
  positions.

Three repairs follow the simplifier: where a thin crack's two walls collapse onto
each other meshoptimizer can leave pairs of coincident triangles of opposite
orientation (one per wall, distinct split vertices, so its own duplicate filter
does not see them); both of each pair are removed. It checks no link condition,
so it can join two walls along an extra edge (four triangles on one edge): the
original vertices around such edges are locked and the level made again, until
the welded surface is closed. And where a level flips a face at some Section
that level 0 does not flip there (the simplification is computed on one
Section's positions), the face's corners are locked and the level made again
(:func:`_checked_faces`). :func:`lod_report` measures what a level is: its triangles, whether it
is closed, its labels, its deviation from level 0 and its flipped faces at
every Section.
"""

from __future__ import annotations

import ctypes
import numbers

import numpy as np

from ..errors import WoodgenError
from .labels import BARK, CRACK, END, SIDE
from .sequence import MeshSequence, SectionMesh

#: Triangle fractions of the default chain: full, a quarter, a sixteenth, then
#: :data:`FLOOR_TRIANGLES` (a fraction of 0 in a ratio list means "the floor").
DEFAULT_RATIOS = (1.0, 0.25, 0.0625, 0.0)
#: Triangle target of a level whose ratio is 0: "a few hundred triangles", the
#: textured prism of :func:`prism_faces` (4 k - 4 triangles for k outline points on
#: two rims: k = 76).
FLOOR_TRIANGLES = 300
#: Most levels a chain may have.
MAX_LEVELS = 6
#: Attribute weights: UV (atlas units) and normals against positions normalised
#: by the mesh's extent (meshoptimizer's convention).
_UV_WEIGHT, _NORMAL_WEIGHT = 1.0, 0.5
#: Error bound handed to meshoptimizer, a fraction of the log's diameter (the
#: cross-section's extent), absolute (meshopt_SimplifyErrorAbsolute): the
#: simplifier stops at a level's triangle target or where a further collapse would
#: move the surface more than this, whichever comes first. At 1/4 and 1/16 the
#: target comes first (silhouette deviation 0.5 and 4.7 % of the diameter on a
#: 30,096-triangle stable log, 0.5 and 3.3 % varying); it keeps the floor level from cutting chords across the
#: side: there, unbounded, 1,078 triangles and a silhouette deviation of 10 % of
#: the diameter; bounded at 0.05 / 0.08 / 0.1 / 0.2 of the diameter, 1,676 / 1,288
#: / 1,292 / 1,204 triangles, each 2.9 %.
MAX_ERROR_OF_DIAMETER = 0.1
_ERROR_ABSOLUTE = 1 << 2
#: Per-vertex meta arrays re-indexed with the vertices.
_VERTEX_META = ("crack_id", "weld", "uv_raw", "wall_side", "ring_pos", "island_label", "stub_sx")
_FACE_META = ("face_crack", "bark_attached")


def check_ratios(ratios) -> tuple[float, ...]:
    """``ratios`` as a tuple of floats: the first 1, each in [0, 1), strictly
    decreasing (a 0 only last); :class:`WoodgenError` in one line otherwise."""
    try:
        out = tuple(float(r) for r in ratios)
    except (TypeError, ValueError):
        raise WoodgenError(f"LOD ratios must be a sequence of numbers, got {ratios!r}") from None
    if not out or out[0] != 1.0:
        raise WoodgenError(f"LOD ratios must start with 1 (the full mesh), got {list(out)}")
    if len(out) > MAX_LEVELS:
        raise WoodgenError(f"at most {MAX_LEVELS} LOD levels, got {len(out)}")
    for a, b in zip(out, out[1:]):
        if not (0.0 <= b < a) or not np.isfinite(b):
            raise WoodgenError(f"LOD ratios must decrease from 1 towards 0, got {list(out)}")
    return out


def default_ratios(levels: int) -> tuple[float, ...]:
    """The first ``levels`` ratios of the default chain; the last level is the
    floor when ``levels`` is the chain's length (4)."""
    if isinstance(levels, bool) or not isinstance(levels, numbers.Integral) or not 1 <= levels <= 4:
        raise WoodgenError(f"LOD levels must be a whole number in [1, 4], got {levels!r}")
    return DEFAULT_RATIOS[:int(levels)]


def build_lods(meshes: MeshSequence, ratios=DEFAULT_RATIOS) -> list[MeshSequence]:
    """The chain of levels of detail of ``meshes``.

    Parameters
    ----------
    meshes : MeshSequence
        The mesh stage's output (either topology).
    ratios : sequence of float
        Triangle fraction of each level (:func:`check_ratios`): 1 first (level 0
        is ``meshes`` itself), a 0 last means :data:`FLOOR_TRIANGLES` triangles.

    Returns
    -------
    list of MeshSequence
        One per level, in the input's topology; every level's Sections share
        their level's face list under the stable topology. Each level-k mesh
        holds ``meta['lod_level']`` and ``meta['lod_source']`` (index of each
        vertex in the level-0 mesh of its Section), so per-vertex data computed
        for level 0 (vertex colours) applies as ``data[lod_source]``.
    """
    ratios = check_ratios(ratios)
    if not meshes.meshes:
        raise WoodgenError("no Section meshes to simplify")
    out = [meshes]
    for level, ratio in enumerate(ratios[1:], 1):
        if ratio == 0.0:  # the floor: the log as a textured prism (module docstring)
            out.append(_floor_level(meshes, level))
            continue
        if meshes.meshes[-1].meta.get("bark_shells") is not None:  # bark: its shells coarsened apart
            level_meshes = _bark_level(meshes, ratio, level)
        elif meshes.stable:
            faces = _checked_faces(meshes.meshes, _target(meshes.meshes[-1], ratio))
            level_meshes = [_subset(m, faces, level) for m in meshes.meshes]
            for m in level_meshes[1:]:  # one face list for every Section, as in level 0
                m.faces = level_meshes[0].faces
        else:
            level_meshes = [_subset(m, _checked_faces([m], _target(m, ratio)), level)
                            for m in meshes.meshes]
        out.append(MeshSequence(meshes=level_meshes, topology=meshes.topology, times=meshes.times))
    return out


#: A level's triangles over level 0's, at most, with bark: its ratio, or this
#: share for the sixteenth and below (the simplified wood takes its share first,
#: the bark's shells what is left).
BARK_LEVEL_SHARE = {0.25: 0.25, 0.0625: 0.09}


def _wood_only(m: SectionMesh) -> SectionMesh:
    """``m`` with its bark shells' faces left out (same vertices)."""
    from dataclasses import replace

    keep = np.asarray(m.face_label) != BARK
    meta = dict(m.meta)
    for k in _FACE_META:
        if k in meta and meta[k] is not None and len(meta[k]) == len(m.faces):
            meta[k] = np.asarray(meta[k])[keep]
    return replace(m, faces=m.faces[keep], face_label=m.face_label[keep], meta=meta)


def bark_shell_faces(m: SectionMesh, budget: int, coarse: bool) -> np.ndarray:
    """(F', 3) faces over ``m``'s vertices: its bark shells (``meta['bark_shells']``,
    :func:`woodgen.mesh.bark.shell_faces`) on sub-grids of their own crown
    grids, within ``budget`` triangles. Every shell first gets the smallest
    closed shell (its corners and one middle row: 20 triangles), the largest
    pieces first while the budget lasts (pieces left out show as the side's
    texture, which carries their crown); then, unless ``coarse``, the largest
    are refined to their middle column and every third row while it lasts.
    Deterministic (ties by shell order)."""
    from .bark import shell_faces

    shells = np.asarray(m.meta["bark_shells"], np.int64).reshape(-1, 3)
    if not len(shells):
        return np.zeros((0, 3), np.int32)
    uvr = np.asarray(m.meta.get("uv_raw", m.uv), float)
    area = np.array([np.ptp(uvr[o:o + nc * nr, 0]) * np.ptp(uvr[o:o + nc * nr, 1]) for o, nc, nr in shells])
    order = np.argsort(-area, kind="stable")

    def sub(nc, nr, fine):
        mid = np.arange(1, nr - 1)
        if fine:
            cols = np.unique([0, (nc - 1) // 2, nc - 1])
            rows = np.unique(np.concatenate([[0], mid[::3], [nr - 1]]))
        else:
            cols = np.array([0, nc - 1])
            rows = np.array([0, mid[len(mid) // 2], nr - 1])
        return cols, rows

    def cost(nc, nr, fine):
        cols, rows = sub(nc, nr, fine)
        a, b = len(cols), len(rows)
        return 2 * (a - 1) * (b - 1) + 2 * (2 * a + 2 * b - 4) + 2 * (a - 1) + 2 + 2 * (b - 3)

    tier = np.zeros(len(shells), np.int64)  # 0 left out, 1 smallest, 2 refined
    left = int(budget)
    for i in order:
        c = cost(shells[i, 1], shells[i, 2], False)
        if c <= left:
            tier[i], left = 1, left - c
    if not coarse:
        for i in order:
            if tier[i] == 1:
                extra = cost(shells[i, 1], shells[i, 2], True) - cost(shells[i, 1], shells[i, 2], False)
                if extra <= left:
                    tier[i], left = 2, left - extra
    out = [shell_faces(*sub(nc, nr, tier[i] == 2), nc, nr) + o
           for i, (o, nc, nr) in enumerate(shells) if tier[i]]
    if not out:
        return np.zeros((0, 3), np.int32)
    # wound as level 0's shells are (woodgen.mesh.bark.orient flips them all or none)
    f0 = m.faces[np.asarray(m.face_label) == BARK]
    first = shell_faces(np.arange(shells[0, 1]), np.arange(shells[0, 2]), shells[0, 1], shells[0, 2])[0] + shells[0, 0]
    flip = not any((np.roll(first, r) == f0[:1]).all() for r in range(3)) if len(f0) else False
    faces = np.concatenate(out)
    return (faces[:, ::-1] if flip else faces).astype(np.int32)


def _bark_level(meshes: MeshSequence, ratio: float, level: int) -> list:
    """Level ``ratio`` of a log with bark: the wood simplified as without bark
    (its own share of its triangles), the shells by :func:`bark_shell_faces`
    in what is left of :data:`BARK_LEVEL_SHARE` of level 0's triangles."""
    share = BARK_LEVEL_SHARE.get(ratio, ratio)
    secs = meshes.meshes
    groups = [secs] if meshes.stable else [[m] for m in secs]
    out = []
    for group in groups:
        ref = group[-1]
        wood = [_wood_only(m) for m in group]
        wf = _checked_faces(wood, _target(wood[-1], ratio))
        budget = int(share * len(ref.faces)) - len(wf)
        bf = bark_shell_faces(ref, max(budget, 0), coarse=ratio < 0.25)
        faces = np.concatenate([wf, bf]).astype(np.int32)
        lm = [_subset(m, faces, level) for m in group]
        for m in lm[1:]:
            m.faces = lm[0].faces
        out += lm
    return out


def _floor_level(meshes: MeshSequence, level: int) -> MeshSequence:
    """The floor level (ratio 0): :func:`prism_faces` of each Section (stable: of
    the last, one face list for every Section), or the simplifier's faces where a
    prism cannot be made (no side rows) or flips a face at some Section."""
    secs = meshes.meshes
    if meshes.stable:
        faces = prism_faces(secs[-1])
        if faces is None or any((_new_flips(m, faces)).any() for m in secs):
            faces = _checked_faces(secs, FLOOR_TRIANGLES)
        level_meshes = [_subset(m, faces, level) for m in secs]
        for m in level_meshes[1:]:
            m.faces = level_meshes[0].faces
    else:
        level_meshes = []
        for m in secs:
            faces = prism_faces(m)
            if faces is None or _new_flips(m, faces).any():
                faces = _checked_faces([m], FLOOR_TRIANGLES)
            level_meshes.append(_subset(m, faces, level))
    return MeshSequence(meshes=level_meshes, topology=meshes.topology, times=meshes.times)


#: Fewest points round the floor level's outline (its silhouette is a polygon
#: of at least this many sides).
MIN_PRISM_SIDES = 24


def prism_faces(m: SectionMesh, target: int = FLOOR_TRIANGLES):
    """(F', 3) int32 faces over ``m``'s vertices: the log as a prism of about
    ``target`` triangles, made of level 0's own side and end-face vertices.

    The side's vertex rows (the rims at the two ends, and any full rows along the
    log: side vertices sharing one raw v, at least half as many as the sparser
    rim) are each sampled at k points evenly spaced in the side's u (arc length
    round the outline; both copies of the UV seam kept), k such that the side
    strips and the two end polygons hold about ``target`` triangles; consecutive
    rows are joined by a strip of triangles, each end rim's polygon is filled by a
    constrained Delaunay triangulation of its end-grain copies (pythoncdt, no new
    points). The crack walls and the end faces' inner vertices are left out: at
    this level the checks are what the baked textures show (every kept vertex
    carries its level-0 UV, and the side and each end face are one affine UV
    island each, so the texture maps as on level 0). None when ``m`` has no two
    such rows or the result is not a closed surface.
    """
    lab = np.asarray(m.vertex_label)
    uvr = np.asarray(m.meta.get("uv_raw", m.uv), float)
    weld = _weld_ids(m)
    side = np.flatnonzero(lab == SIDE)
    if len(side) < 2 * MIN_PRISM_SIDES:
        return None
    length = float(np.ptp(uvr[side, 1])) or 1.0
    vkey = np.round(uvr[side, 1] / length * 1e6).astype(np.int64)
    keys, counts = np.unique(vkey, return_counts=True)
    # the two rims (the side's first and last v) and every row at least half as
    # full as the sparser rim (a stem-form slicing plane's row holds more points
    # than a rim: it crosses the side's triangles, so it is measured by the rims)
    full = counts >= 0.5 * min(counts[0], counts[-1])
    full[[0, -1]] = True
    rows = keys[full]
    if len(rows) < 2:
        return None
    # rows kept so that k stays >= MIN_PRISM_SIDES (evenly spaced, both rims kept)
    most = max(2, int((target + 4) // (2 * MIN_PRISM_SIDES)))
    if len(rows) > most:
        rows = rows[np.unique(np.round(np.linspace(0, len(rows) - 1, most)).astype(int))]
    k = max(MIN_PRISM_SIDES, int(round((target + 4) / (2 * len(rows)))))
    picks = []
    for r in rows:
        vs = side[vkey == r]
        vs = vs[np.lexsort((vs, uvr[vs, 0]))]
        u = uvr[vs, 0]
        span = u[-1] - u[0]
        if span <= 0:
            return None
        want = u[0] + span * np.arange(k + 1) / k
        j = np.clip(np.searchsorted(u, want), 1, len(u) - 1)
        j = np.where(np.abs(u[j - 1] - want) <= np.abs(u[j] - want), j - 1, j)
        pick = vs[np.unique(j)]  # in u order, duplicates dropped
        # and consecutive picks that weld to one point (a narrow check's two lips
        # cut by a slicing plane): a strip edge from a point to itself is no edge
        keep = np.r_[True, weld[pick[1:]] != weld[pick[:-1]]]
        picks.append(pick[keep])
    faces = []
    for a, b in zip(picks, picks[1:]):
        faces.append(_strip(a, b, uvr[:, 0]))
        # the strip does not wrap round: where a row's two ends are not one point
        # (a check's mouth at the UV seam: its two lips), the quad between the two
        # rows' ends closes the band (a triangle of it where one row's ends weld)
        close = [t for t, degenerate in (((a[-1], a[0], b[0]), weld[a[-1]] == weld[a[0]]),
                                          ((a[-1], b[0], b[-1]), weld[b[-1]] == weld[b[0]]))
                 if not degenerate]
        if close:
            faces.append(np.asarray(close, np.int64))
    # end caps: the end-grain copy (same weld id) of each rim vertex
    end_of = {}
    for i in np.flatnonzero(lab == END)[::-1]:  # the smallest index wins
        end_of[int(weld[i])] = int(i)
    v = np.asarray(m.vertices, float)
    for rim in (picks[0], picks[-1]):
        ring = [end_of.get(int(weld[i])) for i in rim]
        if any(e is None for e in ring):
            return None
        ring = np.asarray(ring, np.int64)
        if weld[ring[0]] == weld[ring[-1]]:  # the seam's two copies are one point
            ring = ring[:-1]
        cap = _cap(v[ring][:, 1:], ring)
        if cap is None:
            return None
        faces.append(cap)
    faces = np.concatenate(faces).astype(np.int32)
    # orient: every rim edge of a cap the reverse of the side's, outward overall
    faces = _orient(faces, weld, v)
    if faces is None:
        return None
    return faces if _closed_welded(weld[faces]) else None


def _strip(a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Triangles joining two vertex rows ``a`` and ``b`` (each in increasing u):
    advance along the row whose next vertex has the smaller u."""
    out, i, j = [], 0, 0
    while i < len(a) - 1 or j < len(b) - 1:
        if j == len(b) - 1 or (i < len(a) - 1 and u[a[i + 1]] <= u[b[j + 1]]):
            out.append((a[i], a[i + 1], b[j]))
            i += 1
        else:
            out.append((a[i], b[j + 1], b[j]))
            j += 1
    return np.asarray(out, np.int64)


def _cap(yz: np.ndarray, ring: np.ndarray):
    """Triangles (over ``ring``'s vertex ids) filling the polygon ``yz`` (its
    corners in order): a constrained Delaunay triangulation, no new points."""
    import pythoncdt as cdt

    n = len(ring)
    if n < 3 or len(np.unique(yz, axis=0)) != n:
        return None
    t = cdt.Triangulation(cdt.VertexInsertionOrder.AS_PROVIDED,
                          cdt.IntersectingConstraintEdges.NOT_ALLOWED, 0.0)
    try:
        t.insert_vertices(np.ascontiguousarray(yz, dtype=np.float64))
        t.insert_edges(np.ascontiguousarray(np.c_[np.arange(n), (np.arange(n) + 1) % n], dtype=np.uint32))
        t.erase_outer_triangles_and_holes()
    except RuntimeError:
        return None
    tri = t.triangles_array()["vertices"].astype(np.int64).reshape(-1, 3)
    if len(tri) != n - 2:
        return None
    return ring[tri]


def _orient(faces: np.ndarray, weld: np.ndarray, v: np.ndarray):
    """``faces`` with each cap (the triangles after the side strips, found as the
    connected sets of triangles) wound against the side along their shared rim,
    then every face flipped when the enclosed volume is negative."""
    w = weld[faces]
    # directed welded edges of every triangle
    n = int(weld.max()) + 1
    e = np.stack([w, w[:, [1, 2, 0]]], axis=2).reshape(-1, 2)
    code = e[:, 0] * n + e[:, 1]
    rev = e[:, 1] * n + e[:, 0]
    owner = np.repeat(np.arange(len(faces)), 3)
    # flood fill of orientation over shared edges
    from collections import defaultdict

    by_edge = defaultdict(list)
    for c, r, f in zip(np.minimum(code, rev).tolist(), (code < rev).tolist(), owner.tolist()):
        by_edge[c].append((f, r))
    sign = np.zeros(len(faces), np.int8)
    sign[0] = 1
    stack = [0]
    adj = defaultdict(list)
    for lst in by_edge.values():
        if len(lst) != 2:
            return None
        (f1, r1), (f2, r2) = lst
        same = r1 == r2  # both use the edge in one direction: one of them must flip
        adj[f1].append((f2, same))
        adj[f2].append((f1, same))
    while stack:
        f = stack.pop()
        for g, same in adj[f]:
            want = -sign[f] if same else sign[f]
            if sign[g] == 0:
                sign[g] = want
                stack.append(g)
            elif sign[g] != want:
                return None
    if (sign == 0).any():
        return None
    faces = np.where(sign[:, None] > 0, faces, faces[:, ::-1])
    t = v[faces]
    vol = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum()
    return faces if vol > 0 else faces[:, ::-1].copy()


def _checked_faces(sections: list, target: int) -> np.ndarray:
    """Simplified faces for the meshes ``sections`` (one topology; varying: one
    Section, stable: every Section), made on the last: where a kept triangle points
    against level 0's surface at some Section although no level-0 triangle at its
    corners does there (a flip the simplification made, not one the stable
    topology already has), its corners and their ring are locked and it is made
    again, up to :data:`_FLIP_REPAIRS` times."""
    ref = sections[-1]
    weld = _weld_ids(ref)
    lock = np.zeros(len(ref.vertices), bool)
    faces = simplify_faces(ref, target)
    for _ in range(_FLIP_REPAIRS):
        new = np.zeros(len(ref.vertices), bool)
        for m in sections:
            new |= _new_flips(m, faces)
        if not (new & ~lock).any():
            break
        lock |= _rings(ref.faces, weld, np.unique(weld[new]), 1)
        faces = simplify_faces(ref, target, lock)
    return faces


_FLIP_REPAIRS = 4


def _flipped_mask(v: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> np.ndarray:
    n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    area = np.linalg.norm(n, axis=1)
    extent = float(np.ptp(v, axis=0).max())
    ref_n = normals[faces].sum(axis=1)
    return ((n * ref_n).sum(axis=1) < 0) & (area > 1e-12 * extent ** 2)


def _new_flips(m: SectionMesh, faces: np.ndarray) -> np.ndarray:
    """(V,) mask of the corners of ``faces`` (over ``m``'s vertices) flipped at
    ``m``'s positions where no level-0 triangle touching the corner is flipped."""
    v = np.asarray(m.vertices, float)
    nrm = np.asarray(m.normals, float)
    weld = _weld_ids(m)
    bad0 = np.zeros(int(weld.max()) + 1, bool)
    bad0[weld[m.faces[_flipped_mask(v, m.faces, nrm)]].reshape(-1)] = True
    flipped = _flipped_mask(v, faces, nrm)
    fresh = flipped & ~bad0[weld[faces]].any(axis=1)
    out = np.zeros(len(v), bool)
    out[faces[fresh].reshape(-1)] = True
    return out


def _target(m: SectionMesh, ratio: float) -> int:
    return FLOOR_TRIANGLES if ratio == 0.0 else max(FLOOR_TRIANGLES, int(round(len(m.faces) * ratio)))


def lods_for(meshes: MeshSequence, ratios) -> list[MeshSequence]:
    """:func:`build_lods`, computed once per sequence and ratio list (the USD and
    glTF writers of one run share it)."""
    ratios = check_ratios(ratios)
    cache = meshes.__dict__.setdefault("_lod_cache", {})
    if ratios not in cache:
        cache[ratios] = build_lods(meshes, ratios)
    return cache[ratios]


# simplification ----------------------------------------------------------------


def check_simplifier() -> None:
    """:class:`WoodgenError` in one line when meshoptimizer (the ``meshopt`` extra)
    is not installed: called before a run that asks for levels of detail."""
    import importlib

    try:
        importlib.import_module("meshoptimizer._loader")
    except ImportError:
        raise WoodgenError("levels of detail (--lods) need meshoptimizer: "
                           "pip install 'woodgen[meshopt]' (a C++ compiler builds it)") from None


def _simplifier():
    """meshoptimizer's ``meshopt_simplifyWithAttributes`` with its C signature.

    The PyPI wrapper (0.2.30a0, meshoptimizer 0.22) declares no argument types for
    this entry, so its Python function cannot pass the float error bound; the
    library it ships is called here with the header's signature.
    """
    from meshoptimizer._loader import lib

    fn = lib.meshopt_simplifyWithAttributes
    if fn.restype is not ctypes.c_size_t:
        P = ctypes.POINTER
        fn.argtypes = [P(ctypes.c_uint), P(ctypes.c_uint), ctypes.c_size_t, P(ctypes.c_float),
                       ctypes.c_size_t, ctypes.c_size_t, P(ctypes.c_float), ctypes.c_size_t,
                       P(ctypes.c_float), ctypes.c_size_t, P(ctypes.c_ubyte), ctypes.c_size_t,
                       ctypes.c_float, ctypes.c_uint, P(ctypes.c_float)]
        fn.restype = ctypes.c_size_t
    return fn


def simplify_faces(m: SectionMesh, target: int, lock=None) -> np.ndarray:
    """(F', 3) int32 faces over ``m``'s vertices with about ``target`` triangles.

    meshoptimizer's attribute-aware simplifier (positions, UV, normals), then
    :func:`_drop_fins`. meshoptimizer checks no link condition, so a collapse
    can join a thin crack's two walls along an extra edge (an edge of four
    triangles); where the welded result is not a closed manifold, the
    original vertices around each such edge (two rings, every split copy) are
    locked and the simplification is run again, up to :data:`_REPAIRS` times.
    ``lock``: (V,) bool, vertices that must not move (more are added).
    Deterministic: the same mesh gives the same faces.
    """
    if target >= len(m.faces):
        return np.asarray(m.faces, np.int32).copy()
    weld = _weld_ids(m)
    lock = np.zeros(len(m.vertices), np.uint8) if lock is None else np.asarray(lock, np.uint8).copy()
    faces = None
    for _ in range(_REPAIRS + 1):
        faces = _drop_fins(_meshopt(m, target, lock), weld)
        bad = _bad_edges(weld[faces])
        if not len(bad):
            return faces
        lock[_rings(m.faces, weld, np.unique(bad), 2)] = 1
    raise WoodgenError(f"the LOD simplifier left an open mesh at Section {m.section} "
                       f"({len(bad)} edges not shared by two triangles) after {_REPAIRS} repairs")


_REPAIRS = 8


def _meshopt(m: SectionMesh, target: int, lock: np.ndarray) -> np.ndarray:
    P = ctypes.POINTER
    idx = np.ascontiguousarray(m.faces, np.uint32).reshape(-1)
    pos = np.ascontiguousarray(m.vertices, np.float32)
    attrs = np.ascontiguousarray(np.hstack([m.uv, m.normals]), np.float32)
    weights = np.array([_UV_WEIGHT] * 2 + [_NORMAL_WEIGHT] * 3, np.float32)
    lock = np.ascontiguousarray(lock, np.uint8)
    dest = np.empty_like(idx)
    err = ctypes.c_float(0.0)
    n = _simplifier()(dest.ctypes.data_as(P(ctypes.c_uint)), idx.ctypes.data_as(P(ctypes.c_uint)),
                      idx.size, pos.ctypes.data_as(P(ctypes.c_float)), len(pos), 12,
                      attrs.ctypes.data_as(P(ctypes.c_float)), attrs.shape[1] * 4,
                      weights.ctypes.data_as(P(ctypes.c_float)), len(weights),
                      lock.ctypes.data_as(P(ctypes.c_ubyte)),
                      int(target) * 3, _error_bound(pos), _ERROR_ABSOLUTE, ctypes.byref(err))
    return dest[:n].reshape(-1, 3).astype(np.int32)


def _error_bound(pos: np.ndarray) -> float:
    """:data:`MAX_ERROR_OF_DIAMETER` times the log's diameter (its largest extent
    across the axis, X), in the mesh's units."""
    return float(MAX_ERROR_OF_DIAMETER * np.ptp(pos[:, 1:], axis=0).max())


def _bad_edges(w: np.ndarray) -> np.ndarray:
    """Welded vertex ids on edges not used exactly once in each direction."""
    w = np.asarray(w, np.int64)
    a = w.reshape(-1)
    b = w[:, [1, 2, 0]].reshape(-1)
    n = int(w.max()) + 1 if len(w) else 1
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    und, counts = np.unique(lo * n + hi, return_counts=True)
    directed, dcounts = np.unique(a * n + b, return_counts=True)
    keys = np.concatenate([und[counts != 2], directed[dcounts > 1]])
    lo_d, hi_d = keys // n, keys % n
    return np.concatenate([lo_d, hi_d])


def _rings(faces: np.ndarray, weld: np.ndarray, seeds: np.ndarray, rings: int) -> np.ndarray:
    """Mask of the original vertices within ``rings`` triangle rings of the welded
    vertices ``seeds`` (every split copy)."""
    w = weld[faces]
    hit = np.zeros(int(weld.max()) + 1, bool)
    hit[seeds] = True
    for _ in range(rings):
        touched = hit[w].any(axis=1)
        hit[w[touched].reshape(-1)] = True
    return hit[weld]


def _weld_ids(m: SectionMesh) -> np.ndarray:
    weld = m.meta.get("weld")
    if weld is not None:
        return np.asarray(weld, np.int64)
    _, inv = np.unique(m.vertices, axis=0, return_inverse=True)
    return inv.reshape(-1).astype(np.int64)


def _drop_fins(faces: np.ndarray, weld: np.ndarray) -> np.ndarray:
    """``faces`` without the triangles whose welded corners another triangle of
    the opposite orientation also has (both go): collapsed pairs of crack walls."""
    for _ in range(8):
        w = weld[faces]
        key = np.sort(w, axis=1)
        _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        dup = counts[inv.reshape(-1)] > 1
        if not dup.any():
            return faces
        faces = faces[~dup]
    return faces


def _subset(m: SectionMesh, faces: np.ndarray, level: int) -> SectionMesh:
    """``m`` with ``faces`` (over its vertices), its unused vertices dropped."""
    used = np.unique(faces)
    remap = np.full(len(m.vertices), -1, np.int64)
    remap[used] = np.arange(len(used))
    new_faces = remap[faces].astype(np.int32)
    # per-face data: each kept triangle takes the label and crack of an original
    # triangle at its first corner (all its corners lie in one island)
    src_face = _source_faces(m, faces)
    meta = dict(m.meta)
    for k in _VERTEX_META:
        if k in meta and meta[k] is not None and len(meta[k]) == len(m.vertices):
            meta[k] = np.asarray(meta[k])[used]
    if meta.get("weld") is not None:  # keep weld ids compact (0..W'-1)
        _, meta["weld"] = np.unique(meta["weld"], return_inverse=True)
        meta["weld"] = meta["weld"].reshape(-1).astype(np.int32)
    for k in _FACE_META:
        if k in meta and meta[k] is not None:
            meta[k] = np.asarray(meta[k])[src_face]
    meta["lod_level"] = int(level)
    meta["lod_source"] = used.astype(np.int32)
    meta.pop("bark_shells", None)  # indices of level 0's vertices
    return SectionMesh(section=m.section, time=m.time, vertices=m.vertices[used], faces=new_faces,
                       normals=m.normals[used], uv=m.uv[used], face_label=m.face_label[src_face],
                       vertex_label=m.vertex_label[used], radius_norm=m.radius_norm[used],
                       ring_phase=m.ring_phase[used], heartwood=m.heartwood[used],
                       crack_section=m.crack_section[used], meta=meta)


def _source_faces(m: SectionMesh, faces: np.ndarray) -> np.ndarray:
    """For each simplified triangle, an original triangle holding its first corner
    (the label and crack of a triangle are those of its corners' island)."""
    corner_face = np.zeros(len(m.vertices), np.int64)
    flat = m.faces.reshape(-1)
    corner_face[flat] = np.repeat(np.arange(len(m.faces)), 3)
    return corner_face[faces[:, 0]]


# measurement --------------------------------------------------------------------


def is_closed(m: SectionMesh) -> bool:
    """Whether the welded mesh (split copies merged) is a closed, consistently
    wound 2-manifold: every edge used twice, once in each direction."""
    return _closed_welded(_weld_ids(m)[m.faces])


def _closed_welded(w: np.ndarray) -> bool:
    """:func:`is_closed` of the welded faces ``w`` (F, 3)."""
    e = np.concatenate([w[:, [0, 1]], w[:, [1, 2]], w[:, [2, 0]]])
    if (e[:, 0] == e[:, 1]).any():
        return False
    directed, counts = np.unique(e, axis=0, return_counts=True)
    if (counts != 1).any():
        return False
    und, ucounts = np.unique(np.sort(e, axis=1), axis=0, return_counts=True)
    return bool((ucounts == 2).all())


def flipped_faces(m: SectionMesh, ref: SectionMesh) -> tuple[int, float]:
    """(count, area fraction) of the triangles of ``m`` (a level of ``ref``'s
    Section, vertices from ``ref``'s via ``meta['lod_source']``) whose normal
    points against ``ref``'s surface there (the sum of ``ref``'s vertex normals
    at its corners). Degenerate triangles (area under 1e-12 of the mesh's
    squared extent: collinear corners along an end face's rim) have no normal
    and are not counted."""
    src = m.meta.get("lod_source")
    src = np.arange(len(m.vertices)) if src is None else np.asarray(src)
    v = np.asarray(m.vertices, float)
    f = m.faces
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    area = np.linalg.norm(n, axis=1)
    extent = float(np.ptp(v, axis=0).max())
    ref_n = np.asarray(ref.normals, float)[src[f]].sum(axis=1)
    bad = ((n * ref_n).sum(axis=1) < 0) & (area > 1e-12 * extent ** 2)
    return int(bad.sum()), float(area[bad].sum() / max(area.sum(), 1e-300))


def deviation(m: SectionMesh, ref: SectionMesh, samples: int = 4000, seed: int = 0,
              labels=None) -> float:
    """Symmetric Hausdorff distance between ``m`` and ``ref``, m, estimated from
    the vertices and ``samples`` area-weighted surface points (seeded) of each
    (of its triangles with a label in ``labels`` when given: ``(SIDE, END)``
    measures the silhouette, the outer surface, against the whole other mesh),
    to the nearest of the other's triangles among the 24 whose centroids are
    closest (so never below the true distance to those triangles: an upper
    estimate of the point's distance to the surface)."""
    worst = 0.0
    for src, dst in ((m, ref), (ref, m)):
        pts = _surface_points(src, samples, seed, labels)
        keep = np.ones(len(src.vertices), bool) if labels is None else np.isin(src.vertex_label, labels)
        pts = np.vstack([pts, np.asarray(src.vertices, float)[keep]])
        worst = max(worst, float(_distance_to_surface(pts, dst).max()))
    return worst


def _surface_points(m: SectionMesh, n: int, seed: int, labels=None) -> np.ndarray:
    v = np.asarray(m.vertices, float)
    faces = m.faces if labels is None else m.faces[np.isin(m.face_label, labels)]
    tri = v[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(tri), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    t = tri[pick]
    return t[:, 0] + r1[:, None] * (t[:, 1] - t[:, 0]) + r2[:, None] * (t[:, 2] - t[:, 0])


def _distance_to_surface(pts: np.ndarray, m: SectionMesh, k: int = 16) -> np.ndarray:
    """Distance of each point to the nearest of ``m``'s candidate triangles: the
    triangles of the ``k`` nearest of points strewn over every triangle (its
    corners, its edges and its inside at spacing extent / 200)."""
    from scipy.spatial import cKDTree

    v = np.asarray(m.vertices, float)
    tri = v[m.faces]
    h = float(np.ptp(v, axis=0).max()) / 200.0
    rng = np.random.default_rng(1)
    seeds, owner = [tri.mean(axis=1)], [np.arange(len(tri))]
    for i, j in ((0, 1), (1, 2), (2, 0)):
        n = np.maximum(1, np.ceil(np.linalg.norm(tri[:, j] - tri[:, i], axis=1) / h)).astype(int)
        f = np.repeat(np.arange(len(tri)), n)
        t = (np.arange(len(f)) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
        seeds.append(tri[f, i] + t[:, None] * (tri[f, j] - tri[f, i]))
        owner.append(f)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    n = np.minimum(np.ceil(area / h ** 2), 2000).astype(int)
    f = np.repeat(np.arange(len(tri)), n)
    r1, r2 = rng.random(len(f)), rng.random(len(f))
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    seeds.append(tri[f, 0] + r1[:, None] * (tri[f, 1] - tri[f, 0]) + r2[:, None] * (tri[f, 2] - tri[f, 0]))
    owner.append(f)
    owner = np.concatenate(owner)
    _, near = cKDTree(np.vstack(seeds)).query(pts, k=k)
    cand = owner[np.asarray(near).reshape(len(pts), -1)]
    best = np.full(len(pts), np.inf)
    for j in range(cand.shape[1]):
        best = np.minimum(best, _point_triangle(pts, tri[cand[:, j]]))
    return best


def _point_triangle(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Distance of each point to its triangle (Ericson, Real-Time Collision
    Detection 5.1.5: the closest point by Voronoi region)."""
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = va + vb + vc
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        q = a + ab * v[:, None] + ac * w[:, None]  # interior
        # edges
        t_ab = np.clip(d1 / np.where(d1 - d3 != 0, d1 - d3, 1), 0, 1)
        t_ac = np.clip(d2 / np.where(d2 - d6 != 0, d2 - d6, 1), 0, 1)
        t_bc = np.clip((d4 - d3) / np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) + (d5 - d6), 1), 0, 1)
    q_ab = a + ab * t_ab[:, None]
    q_ac = a + ac * t_ac[:, None]
    q_bc = b + (c - b) * t_bc[:, None]
    inside = (va >= 0) & (vb >= 0) & (vc >= 0) & (denom > 0)
    d_in = np.where(inside, np.linalg.norm(p - q, axis=1), np.inf)
    d_edge = np.minimum.reduce([np.linalg.norm(p - q_ab, axis=1), np.linalg.norm(p - q_ac, axis=1),
                                np.linalg.norm(p - q_bc, axis=1)])
    return np.minimum(d_in, d_edge)


def lod_report(levels: list[MeshSequence], sections=None) -> list[dict]:
    """Per level: triangles of each Section (``triangles``), closed at every
    Section (``closed``), triangles per label of the last Section (``labels``:
    side, end, crack), and the flipped faces at each Section against level 0's
    surface (``flipped``) next to level 0's own count there (``flipped_lod0``)."""
    idx = range(len(levels[0].meshes)) if sections is None else sections
    out = []
    for level, seq in enumerate(levels):
        last = seq.meshes[-1]
        out.append({
            "level": level,
            "triangles": [len(seq.meshes[i].faces) for i in idx],
            "closed": all(is_closed(seq.meshes[i]) for i in idx),
            "labels": {name: int((last.face_label == lab).sum())
                       for name, lab in (("side", SIDE), ("end", END), ("crack", CRACK))},
            "flipped": [flipped_faces(seq.meshes[i], levels[0].meshes[i]) for i in idx],
            "flipped_lod0": [flipped_faces(levels[0].meshes[i], levels[0].meshes[i]) for i in idx],
        })
    return out
