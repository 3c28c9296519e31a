"""The 3D mesh builder: extrude the cracked cross-section and cut crack volumes.

Pipeline, per Section (:func:`build_section_mesh`):

1. **Outline.** The boundary nodes of the lattice at the Section's node positions,
   resampled to ``spec.segments`` points evenly by arc length (starting at boundary
   node 0, counter-clockwise). The simulation moves the nodes on either side of an
   open crack apart, so this outline already carries the crack gaps (bridged by
   straight chords); the crack volumes below cut them open.
2. **Log prism.** The outline extruded along the log axis over ``spec.length``:
   side quads and end faces (their triangles are replaced in step 4).
3. **Crack volumes**, closed meshes subtracted from the prism with
   ``manifold3d``. In the section plane a crack is the thesis's drawing
   (METHOD.md step 8): its walls pass through the cut points at the broken
   springs' midpoints (the crack polyline), offset by +-width/2, so it is wide at
   the mouth on the bark side and closes to a point at the tip; a lone broken
   spring gives a 4-point lens across the spring. Its half-widths are scaled so
   the section polygon's area equals the simulated opening area
   (:func:`crack_opening_area`). **Both end faces show the simulated section**
   (the ends dry first and fastest, which is where checks open widest): each
   crack is cut as two lobes, one from each end face, with width factor
   ``f = (1 - (d/E)^p)^q`` and depth factor ``g = g0 + (1 - g0)(1 - (d/E)^p)^(q/2)``
   at distance ``d`` from the end, ``f = g = 1`` at the face; the lobe lengths
   ``E`` (4-14x the crack's depth), exponents and ``g0`` are drawn from
   ``(spec.seed, crack.id)``, so no two cracks look copied and the same inputs
   give the same mesh; lobes that meet make one check the whole length. The
   crack follows spiral grain: each row is rotated about the pith by
   ``x tan(beta) / radius`` (beta within +-:data:`SPIRAL_GRAIN_DEG`, none at the
   middle; ``meta['cracks'][i]['end_rotation']``). Cracks narrower than
   :data:`MIN_VISIBLE_WIDTH` everywhere are not cut. Cutters whose bounding boxes
   overlap are unioned, the rest composed, and the whole set subtracted in one
   boolean.
4. **End grain.** Each end face is triangulated again after the boolean
   (:mod:`woodgen._endcaps`: constrained Delaunay with refinement to a
   25-degree smallest angle, the pith a vertex, edges the refinement splits
   split in the neighbouring faces too), instead of the boolean's slivers.
5. **Labels and attributes.** Every input vertex carries manifold3d vertex
   properties (surface label, crack id, UV, crack centre point and wall offset,
   wall side) that manifold3d interpolates onto the vertices its booleans create;
   face labels come from the original mesh ID of each output triangle run
   (manifold3d's ``run_original_id``). Vertices are split where label, crack, wall
   side or UV change, so each vertex has one label and one normal. radius_norm,
   ring_phase and heartwood are interpolated barycentrically from the lattice
   triangle containing the vertex's section position in that Section's deformed
   lattice.

Frame: metres, +Y up, the log's axis along +X, centred on the origin. A point
``(u, v)`` of the 2D cross-section at axial position ``x`` maps to
``(X, Y, Z) = (x, v, -u)`` (:data:`SECTION_TO_3D`, a proper rotation of the
right-handed frame ``(u, v, x)``), so a counter-clockwise section outline extruded
along +X gives outward normals. Faces are counter-clockwise seen from outside.

Topology over time (:func:`build_meshes`):

* ``varying``: each Section meshed from its own state.
* ``stable``: the last Section's mesh (every crack that ever opens) is the one
  topology; for Section k every vertex is moved by a continuous map of the final
  section onto Section k: points off the cracks follow the lattice's motion
  (barycentric coordinates in the final deformed lattice, re-evaluated with
  Section k's node positions); crack-wall points go to the crack's centre surface
  mapped the same way, plus their wall offset scaled by the crack's opening at
  Section k relative to the final one (per broken spring; 0 before it broke). So
  not-yet-open cracks have zero width and Section 0 is the uncracked log. Vertices
  at the same final position get the same image, so the mesh stays closed. The
  opening ratio is clipped to [0, 1]: a crack that was wider earlier than at the
  end is shown at its final width (wider walls could cut through neighbours the
  final topology does not know about). ``welded()`` merges by the final mesh's
  topological vertices (``meta['weld']``), since closed walls make points coincide.

Speed: ``benchmarks/bench_mesh.py`` times one Section with 100 cracks and whole
sequences in both topology modes.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np

from .endcaps import retriangulate_end_faces
from ._kernels import barycentric_pick
from .uvatlas import build_atlas, shared_atlas
from .labels import CRACK, END, SIDE
from ..errors import WoodgenError

#: (X, Y, Z) = SECTION_TO_3D @ (u, v, x): section coordinates (u, v) and axial
#: position x to the 3D frame (log axis +X, +Y up). det = +1 (right-handed).
SECTION_TO_3D = np.array([[0.0, 0.0, 1.0],
                          [0.0, 1.0, 0.0],
                          [-1.0, 0.0, 0.0]])
#: Concentric loops of vertices on each end face, as fractions of the way from
#: the pith to the outline.
END_LOOPS = (0.25, 0.5, 0.75)
#: Cracks whose widest opening is below this are not cut, m: hairlines under
#: 0.05 mm are invisible at asset scale (a 4k texture over a 0.3 m end face has
#: 0.07 mm texels); they hold a fraction of a percent of the opening area.
MIN_VISIBLE_WIDTH = 5e-5
#: Minimum half-width of an open crack's interior, m (keeps the walls apart).
MIN_HALF_WIDTH = 5e-6
#: Fraction of the cracks that reach the bark which are end checks.
END_CHECK_FRACTION = 0.5
#: Spiral grain: maximum angle of the grain to the log axis, degrees.
SPIRAL_GRAIN_DEG = 1.5

#: Grid (1 / SNAP) to which the boolean's output vertex properties are snapped.
SNAP = float(2 ** 24)

# manifold3d vertex property channels after x, y, z (in the (u, v, x) frame)
_P_LABEL, _P_CRACK, _P_U, _P_V, _P_CX, _P_CY, _P_DX, _P_DY, _P_SIDE = range(9)
_NPROP = 3 + 9


@dataclass(eq=False)
class SectionMesh:
    """The log at one Section: a closed, oriented, manifold triangle mesh.

    Frame: metres, +Y up, the log's axis along X, centred on the origin; the
    cross-section's 2D coordinates (u, v) map to (Z, Y) = (-u, v), see
    :data:`SECTION_TO_3D`. Vertices are split where the surface label (or crack,
    or UV seam) changes, so every vertex has one label and one normal; the
    welded mesh (:meth:`welded`) is watertight.

    Attributes
    ----------
    section : int
        Section index.
    time : float
        Years since felling.
    vertices : (V, 3) float64
    faces : (F, 3) int32
        Counter-clockwise seen from outside (outward normals).
    normals : (V, 3) float32
        Unit vertex normals.
    uv : (V, 2) float32
        Side: cylindrical, u = arc length around the outline / perimeter (0..1,
        seam at boundary node 0), v = distance along the log from its -X end, m.
        Ends: planar, (section u, v) / green diameter + 0.5 (0..1 across the log).
        Crack walls: u = distance from the crack mouth along the crack, m;
        v = distance along the log from the -X end, m.
    face_label : (F,) uint8
        SIDE, END or CRACK.
    vertex_label : (V,) uint8
    radius_norm : (V,) float32
        Normalised ring radius (0 pith, 1 bark) of the wood at the vertex.
    ring_phase : (V,) float32
        Position within the growth ring, 0..1 (earlywood to latewood).
    heartwood : (V,) float32
        1.0 in heartwood, 0.0 in sapwood (linear across the one lattice cell
        that straddles the boundary).
    crack_section : (V,) int32
        For crack-wall vertices, the Section the crack opened; -1 elsewhere.
    meta : dict
        ``crack_id`` (V,) int32 (crack of each crack-wall vertex, -1 elsewhere),
        ``face_crack`` (F,) int32, ``cracks`` (one dict per crack cut: id, kind,
        opened_section, x_widest, x_extent, reaches_ends, opening_area, drift),
        ``weld`` (V,) int32 topological vertex of each (split) vertex, ``length``,
        ``outline`` (segments, 2) section outline, ``uncracked_volume``.
    """

    section: int
    time: float
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    uv: np.ndarray
    face_label: np.ndarray
    vertex_label: np.ndarray
    radius_norm: np.ndarray
    ring_phase: np.ndarray
    heartwood: np.ndarray
    crack_section: np.ndarray
    meta: dict = field(default_factory=dict)

    def to_trimesh(self, welded: bool = False):
        """A ``trimesh.Trimesh`` (process=False: vertex order kept).

        ``welded=True`` merges the split vertices (same position) so the result is
        the closed surface (is_watertight); normals are then recomputed by trimesh.
        """
        import trimesh

        if welded:
            v, f = self.welded()
            return trimesh.Trimesh(v, f, process=False)
        return trimesh.Trimesh(self.vertices, self.faces, vertex_normals=self.normals, process=False)

    def welded(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (W, 3), faces (F, 3)) with the split copies of each surface
        vertex merged: by the topological vertex id (``meta['weld']``, from
        manifold3d's merge vectors; distinct vertices may share a position, e.g.
        where two cavities touch or, in stable mode, on closed crack walls), else
        by equal position."""
        weld = self.meta.get("weld")
        if weld is None:
            uniq, inv = np.unique(self.vertices, axis=0, return_inverse=True)
            return uniq, inv.reshape(-1)[self.faces].astype(np.int32)
        weld = np.asarray(weld)
        _, first = np.unique(weld, return_index=True)  # weld ids are 0..W-1
        return self.vertices[first], weld[self.faces].astype(np.int32)

    def volume(self) -> float:
        """Enclosed volume, m^3 (divergence theorem over the faces)."""
        return float(_signed_volume(self.vertices, self.faces))

    @property
    def n_triangles(self) -> int:
        return len(self.faces)


@dataclass(eq=False)
class MeshSequence:
    """The meshes of every Section, with the topology mode that made them.

    In 'stable' mode every mesh shares one ``faces`` array and vertex identity.
    """

    meshes: list
    topology: str
    times: np.ndarray  # (S,) years

    @property
    def stable(self) -> bool:
        return self.topology == "stable"


# --------------------------------------------------------------------------
# public API


def build_section_mesh(result, section: int, spec, stable_cracks=None) -> SectionMesh:
    """Mesh one Section of a simulation.

    Parameters
    ----------
    result : SimulationResult
        The simulation (lattice and per-Section states).
    section : int
        Section index, 0 <= section < len(result.states).
    spec : Spec
        Uses ``length`` (m), ``segments`` (outline points), ``crack_detail`` (max
        points along a crack's section) and ``seed`` (crack shapes along the log).
    stable_cracks : list[Crack] or None
        Cut these cracks instead of the Section's own (the stable-topology builder
        passes the last Section's cracks).

    Returns
    -------
    SectionMesh
    """
    nsec = len(result.states)
    if not 0 <= int(section) < nsec:
        raise WoodgenError(f"section {section} out of range (the simulation has {nsec} Sections)")
    state = result.states[int(section)]
    cracks = state.cracks if stable_cracks is None else stable_cracks
    built = _build(result, state, cracks, spec)
    return built.mesh


def build_meshes(result, spec, topology: str | None = None, sections=None) -> MeshSequence:
    """Mesh every (or the selected) Section(s).

    Parameters
    ----------
    result : SimulationResult
    spec : Spec
    topology : 'varying', 'stable' or None (``spec.topology``)
    sections : iterable of int or None (all Sections)

    Returns
    -------
    MeshSequence
        ``varying``: each mesh built from its own Section. ``stable``: one topology
        (the last Section's, with every crack that ever opens), per-Section vertex
        positions; cracks not yet open have zero width.
    """
    topology = spec.topology if topology is None else topology
    if topology not in ("varying", "stable"):
        raise WoodgenError(f"topology must be 'varying' or 'stable', got '{topology}'")
    nsec = len(result.states)
    secs = list(range(nsec)) if sections is None else [int(s) for s in sections]
    for s in secs:
        if not 0 <= s < nsec:
            raise WoodgenError(f"section {s} out of range (the simulation has {nsec} Sections)")
    times = np.array([result.states[s].time for s in secs], dtype=float)
    if topology == "varying":
        meshes = [build_section_mesh(result, s, spec) for s in secs]
        shared_atlas(meshes)  # one UV layout for every Section (textures fit any frame)
    else:
        meshes = _build_stable(result, spec, secs)
    return MeshSequence(meshes=meshes, topology=topology, times=times)


def crack_opening_area(crack) -> float:
    """Area of a crack in its section, m^2: the trapezoid integral of its width
    along its polyline (the region the mesh cuts at the crack's widest point)."""
    p = np.asarray(crack.polyline, float)
    w = np.asarray(crack.width, float)
    if len(p) < 2:
        return 0.0
    ds = np.hypot(*np.diff(p, axis=0).T)
    return float(np.sum(0.5 * (w[1:] + w[:-1]) * ds))


def to_3d(uv: np.ndarray, x: np.ndarray | float) -> np.ndarray:
    """Section points (n, 2) at axial position(s) x -> 3D points (n, 3)."""
    uv = np.asarray(uv, float)
    x = np.broadcast_to(np.asarray(x, float), (len(uv),))
    return np.stack([x, uv[:, 1], -uv[:, 0]], axis=1)


def to_section(p3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """3D points (n, 3) -> (section points (n, 2), axial positions (n,))."""
    p3 = np.asarray(p3, float)
    return np.stack([-p3[:, 2], p3[:, 1]], axis=1), p3[:, 0].copy()


def slice_section(mesh: SectionMesh, x: float) -> list:
    """Cross-section of the mesh at axial position x: a list of (n, 2) polygons in
    section coordinates (outer counter-clockwise, holes clockwise), via manifold3d's
    ``slice``."""
    import manifold3d as m3

    v, f = mesh.welded()
    uvx = np.stack([-v[:, 2], v[:, 1], v[:, 0]], axis=1)
    man = m3.Manifold(m3.Mesh64(vert_properties=np.ascontiguousarray(uvx),
                                tri_verts=np.ascontiguousarray(f, dtype=np.uint32)))
    return [np.asarray(p) for p in man.slice(float(x)).to_polygons()]


# --------------------------------------------------------------------------
# geometry helpers


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _polygon_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def resample_outline(points: np.ndarray, n: int) -> np.ndarray:
    """Resample a closed polygon (B, 2) to n points evenly spaced by arc length,
    starting at its first point; returns (n, 2), counter-clockwise."""
    p = np.asarray(points, float)
    if _polygon_area(p) < 0:
        p = p[::-1]
    closed = np.vstack([p, p[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(n) * (cum[-1] / n)
    return np.stack([np.interp(t, cum, closed[:, 0]), np.interp(t, cum, closed[:, 1])], axis=1)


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


# --------------------------------------------------------------------------
# crack shapes


@dataclass
class _CrackShape:
    """One crack's cutter, in the (u, v, x) frame."""

    id: int
    mesh_props: np.ndarray  # (n, _NPROP)
    tris: np.ndarray  # (t, 3)
    merge_from: np.ndarray
    merge_to: np.ndarray
    info: dict


def _prep_polyline(crack, positions, lattice, detail: int, ds_target: float):
    """Centre line (K, 2) from the mouth to the tip, half-widths (K,) and
    arc length (K,), resampled to at most ``detail`` points and lightly smoothed.
    Returns None for a crack with nothing to cut."""
    pw = _polyline_points(crack)
    if pw is None:
        return None
    p, w = pw
    spacing = float(lattice.meta.get("spacing", 2.0 * lattice.outer_radius / np.sqrt(lattice.n_nodes)))
    if len(p) == 1:
        pw = _lone_spring_points(crack, p, w, positions, lattice, spacing)
        if pw is None:
            return None
        p, w = pw
    seg = np.hypot(*np.diff(p, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    S = cum[-1]
    if S <= 0 or w.max() < MIN_VISIBLE_WIDTH:
        return None
    p, w, cum, S = _close_crack_ends(crack, p, w, seg, cum, S, spacing)
    c, hw = _resample_centre_line(p, w, cum, S, ds_target, detail)
    _match_opening_area(crack, c, hw)
    # open everywhere between its closed ends (a zero width mid-crack would pinch
    # the cavity into pieces that touch along a line)
    inner = np.ones(len(hw), bool)
    inner[-1] = False
    if not crack.reaches_surface:
        inner[0] = False
    hw[inner] = np.maximum(hw[inner], MIN_HALF_WIDTH)
    seg = np.hypot(*np.diff(c, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return c, hw, s


def _polyline_points(crack):
    """The crack's polyline points and widths (>= 0) without repeated points, or
    None when they are missing, mismatched or not finite."""
    p = np.asarray(crack.polyline, float).reshape(-1, 2)
    w = np.maximum(np.asarray(crack.width, float).reshape(-1), 0.0)
    if len(p) != len(w) or len(p) == 0 or not np.all(np.isfinite(p)) or not np.all(np.isfinite(w)):
        return None
    if len(p) >= 2:
        keep = np.concatenate([[True], np.hypot(*np.diff(p, axis=0).T) > 1e-12])
        p, w = p[keep], w[keep]
    return p, w


def _lone_spring_points(crack, p, w, positions, lattice, spacing: float):
    """Points and widths of a crack of one broken spring, or None when too narrow."""
    # A lone broken spring (METHOD.md step 8, case 1): a 4-point region across
    # the spring, one cell long, its width the spring's opening.
    if w[0] < MIN_VISIBLE_WIDTH:
        return None
    if len(crack.springs):
        i, j = lattice.springs[int(crack.springs[0])]
        d = positions[j] - positions[i]
        ln = float(np.hypot(*d))
    else:
        d, ln = np.array([1.0, 0.0]), spacing
    t = np.array([-d[1], d[0]]) / max(np.hypot(*d), 1e-300)
    if crack.reaches_surface:  # mouth = the end nearest the outline
        r = p[0] - positions[_pith_node(lattice)]
        if np.dot(t, r) < 0:
            t = -t
    half = 0.5 * max(ln, spacing * 0.5)
    if crack.reaches_surface:  # open through the bark, closing one half cell in
        p = np.array([p[0], p[0] - half * t])
        w = np.array([w[0], 0.0])
    else:
        p = np.array([p[0] + half * t, p[0], p[0] - half * t])
        w = np.array([0.0, w[0], 0.0])
    return p, w


def _close_crack_ends(crack, p, w, seg, cum, S, spacing: float):
    """Extend an open tip (and an interior crack's open mouth) half a cell to a
    zero width: points, widths, arc length and total length."""
    # Close the tip: extend half a cell beyond the last cut point when the
    # simulation's last point is still open (the crack closes at the next node).
    if w[-1] > 0:
        tdir = (p[-1] - p[-2]) / max(seg[-1], 1e-300)
        p = np.vstack([p, p[-1] + 0.5 * spacing * tdir])
        w = np.append(w, 0.0)
        cum = np.append(cum, S + 0.5 * spacing)
        S = cum[-1]
    if not crack.reaches_surface and w[0] > 0:
        # an interior crack closes at both ends
        tdir = (p[0] - p[1]) / max(cum[1], 1e-300)
        p = np.vstack([p[0] + 0.5 * spacing * tdir, p])
        w = np.concatenate([[0.0], w])
        cum = np.concatenate([[0.0], cum + 0.5 * spacing])
        S = cum[-1]
    return p, w, cum, S


def _resample_centre_line(p, w, cum, S, ds_target: float, detail: int):
    """The centre line resampled evenly by arc length and lightly smoothed, and its
    half-widths."""
    # points along the crack from the outline resolution (not the lattice's)
    n = int(np.clip(np.ceil(S / ds_target) + 1, 3, max(3, detail)))
    # resample so the original vertices' widths are honoured in the integral:
    # n points evenly by arc length, then a light smoothing of the centre line
    # (the zig-zag through spring midpoints is a lattice artefact).
    s = np.linspace(0.0, S, n)
    c = np.stack([np.interp(s, cum, p[:, 0]), np.interp(s, cum, p[:, 1])], axis=1)
    hw = 0.5 * np.interp(s, cum, w)
    if n > 3:
        cs = c.copy()
        cs[1:-1] = 0.25 * c[:-2] + 0.5 * c[1:-1] + 0.25 * c[2:]
        c = cs
    return c, hw


def _match_opening_area(crack, c, hw) -> None:
    """Scale the half-widths ``hw`` in place so the wall polygon's area matches the
    crack's simulated opening area."""
    # The cut's area in the section is the simulated one (the area the slice test
    # compares): scale the half-widths so the wall polygon's area (not just the
    # width integral, which a bent centre line overstates) matches it.
    target = crack_opening_area(crack) if len(crack.polyline) >= 2 else 0.0  # lone spring: as drawn
    if target > 0:
        nrm = _normals2d(c)
        for _ in range(3):  # area is ~linear in the width: converges in 2-3 steps
            cur = _strip_area(c, hw, nrm)
            if cur <= 0:
                break
            hw *= target / cur


def _strip_area(c: np.ndarray, hw: np.ndarray, nrm: np.ndarray) -> float:
    """Area of the crack's section polygon: walls c +- hw n, m^2 (a surface
    crack's mouth is closed straight across)."""
    poly = np.vstack([c + hw[:, None] * nrm, (c - hw[:, None] * nrm)[::-1]])
    return abs(_polygon_area(poly))


def _normals2d(c: np.ndarray) -> np.ndarray:
    t = np.gradient(c, axis=0)
    t /= np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-300)[:, None]
    return np.stack([-t[:, 1], t[:, 0]], axis=1)  # left of the mouth->tip direction


def _crack_rng(seed: int, cid: int):
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(cid) & 0x7FFFFFFF, 0x4D455348]))


def _lobe_rows(e: float, extent: float, p_exp: float, q_exp: float, g0: float, L: float,
               detail: int):
    """Rows of one end lobe along the log: (xs, f width factor, g depth factor,
    pinched at its inner end). The lobe opens through the end face x = e L/2
    (f = g = 1 there and beyond it) and closes ``extent`` into the log."""
    margin = 0.02 * L
    end = 0.5 * L * e
    inner = end - e * extent
    far = -end - e * margin  # the other end face, outside the log
    pinch = abs(inner - end) < abs(far - end)
    x_in = inner if pinch else far
    J = int(max(4, np.ceil(max(6, int(detail) // 6) * min(1.0, extent / L))))
    # rows dense towards the lens tip, where the taper changes fastest
    t = np.sin(0.5 * np.pi * np.linspace(0.0, 1.0, J + 1))
    d = t * abs(x_in - end)  # distance from the end face into the log
    xi = np.clip(d / extent, 0.0, 1.0)
    env = np.clip(1.0 - xi ** p_exp, 0.0, 1.0)
    f = env ** q_exp
    g = g0 + (1.0 - g0) * env ** (0.5 * q_exp)
    if pinch:
        f[-1] = 0.0
    xs = end - e * d
    # one row outside the end face, at full width, so the end plane cuts the
    # simulated section exactly
    xs = np.concatenate([[end + e * margin], xs])
    f = np.concatenate([[1.0], f])
    g = np.concatenate([[1.0], g])
    if e > 0:  # rows in increasing x
        xs, f, g = xs[::-1], f[::-1], g[::-1]
        return xs, f, g, pinch, False
    return xs, f, g, False, pinch


def _crack_shape(crack, positions, lattice, spec, pith, radius, ds_target) -> list:
    """Closed cutter meshes of one crack, one per end lobe (see the module docstring)."""
    prep = _prep_polyline(crack, positions, lattice, spec.crack_detail, ds_target)
    if prep is None:
        return []
    c, hw, s = prep
    L = float(spec.length)
    S = s[-1]
    rng = _crack_rng(spec.seed, crack.id)
    surface = bool(crack.reaches_surface)
    depth = max(float(crack.depth), S if surface else 0.0, 1e-6)
    # Lengthwise: the simulated section is what both end faces show (the ends
    # dry first and fastest, so that is where checks open widest); from each end
    # the check runs into the log as a lens-shaped fissure several times (here
    # 4-14x) longer than it is deep (surface checks) or wide in the section
    # (interior cracks): wood splits far more easily along the grain than across.
    size = depth if surface else S
    lobes = []
    for e in (-1.0, 1.0):
        extent = float(np.clip(rng.uniform(4.0, 14.0) * size, 0.08 * L, 1.6 * L))
        lobes.append((e, extent, rng.uniform(1.6, 2.6), rng.uniform(0.55, 1.0), rng.uniform(0.12, 0.35)))
    beta = np.deg2rad(rng.uniform(-SPIRAL_GRAIN_DEG, SPIRAL_GRAIN_DEG))
    shapes = []
    for e, extent, p_exp, q_exp, g0 in lobes:
        xs, f, g, pinch_lo, pinch_hi = _lobe_rows(e, extent, p_exp, q_exp, g0, L, spec.crack_detail)
        shapes.append(_lobe_cutter(crack, c, hw, s, surface, pith, radius, xs, f, g,
                                   pinch_lo, pinch_hi, beta, L))
    reach = [lb[1] for lb in lobes]
    info = {"id": int(crack.id), "kind": str(crack.kind), "opened_section": int(crack.opened_section),
            "x_widest": -0.5 * L * (1.0 - 2e-6), "lobe_extent": (float(reach[0]), float(reach[1])),
            "x_extent": (-0.5 * L, 0.5 * L), "reaches_ends": (True, True),
            "end_check": True, "reaches_surface": surface,
            "opening_area": (crack_opening_area(crack) if len(crack.polyline) >= 2 else
                             float(np.sum((hw[1:] + hw[:-1]) * np.diff(s)))),
            "end_rotation": (float(-0.5 * L * np.tan(beta) / max(radius, 1e-9)),
                             float(0.5 * L * np.tan(beta) / max(radius, 1e-9))),
            "drift": float(abs(np.tan(beta)) * 0.5 * L * (np.hypot(*(c - pith).T).max() / max(radius, 1e-9))),
            "centre_line": c.copy()}
    shapes[0].info = info
    return shapes


def _lobe_cutter(crack, c, hw, s, surface, pith, radius, xs, f, g, pinch_lo, pinch_hi, beta, L):
    """The closed cutter of one lobe: rows ``xs`` along the log with width and
    depth factors ``f``, ``g``; the spiral grain rotates each row about the pith by
    ``x tan(beta) / radius`` (no drift at the log's middle)."""
    cj, nj, hj, uu = _lobe_profiles(c, hw, s, surface, pith, radius, xs, f, g)
    cj, nj = _spiral_grain(cj, nj, xs, beta, radius, pith)
    dj = hj[..., None] * nj  # (nr, Kp, 2) wall offset
    nr = len(xs)
    Kp = len(c) + (1 if surface else 0)
    # property vertices: row j, left k -> j*2Kp + k, right k -> j*2Kp + Kp + k
    props = _lobe_props(crack, cj, dj, uu, xs, L, nr, Kp)
    # merge: right onto left wherever the half-width is zero (tip, interior mouth,
    # pinched lens ends)
    jj, kk = np.nonzero(hj <= 0.0)
    merge_from = (jj * 2 * Kp + Kp + kk).astype(np.int64)
    merge_to = (jj * 2 * Kp + kk).astype(np.int64)
    root = np.arange(len(props))
    root[merge_from] = merge_to
    tris = _lobe_tris(nr, Kp, surface, pinch_lo, pinch_hi)
    rt = root[tris]
    ok = (rt[:, 0] != rt[:, 1]) & (rt[:, 1] != rt[:, 2]) & (rt[:, 0] != rt[:, 2])
    tris = tris[ok]
    # The merged copies must sit exactly on their targets.
    props[merge_from, 0:3] = props[merge_to, 0:3]
    return _CrackShape(int(crack.id), props, tris, merge_from, merge_to, None)


def _lobe_profiles(c, hw, s, surface, pith, radius, xs, f, g):
    """Section profile per row, all rows at once: (nr, Kp) points, normals,
    half-widths and u parameters (a surface crack gets an extra point out through
    the bark first)."""
    n_hat = _normals2d(c)
    # parameter of the points: scaled about the mouth (surface cracks) or the
    # widest point (interior cracks), so a shallower slice keeps the mouth
    s_anchor = 0.0 if surface else float(s[np.argmax(hw)])
    K = len(c)
    if surface:
        # extension out through the bark so the cut opens cleanly
        out = c[0] - pith
        out /= max(np.hypot(*out), 1e-300)
        tdir = c[0] - c[1]
        tdir /= max(np.hypot(*tdir), 1e-300)
        d = out + tdir
        d /= max(np.hypot(*d), 1e-300)
        ext = 0.05 * radius + 4.0 * hw[0]
    nr = len(xs)
    # all rows at once: (nr, K) parameters, points, normals, half-widths
    sj = s_anchor + (s[None, :] - s_anchor) * g[:, None]
    flat = sj.ravel()
    cj = np.stack([np.interp(flat, s, c[:, 0]), np.interp(flat, s, c[:, 1])], axis=-1).reshape(nr, K, 2)
    nj = np.stack([np.interp(flat, s, n_hat[:, 0]), np.interp(flat, s, n_hat[:, 1])], axis=-1).reshape(nr, K, 2)
    nj /= np.maximum(np.hypot(nj[..., 0], nj[..., 1]), 1e-300)[..., None]
    hj = np.interp(flat, s, hw).reshape(nr, K) * f[:, None]
    hj[:, -1] = 0.0
    if not surface:
        hj[:, 0] = 0.0
    uu = sj
    if surface:
        cj = np.concatenate([cj[:, :1] + ext * d, cj], axis=1)
        nj = np.concatenate([nj[:, :1], nj], axis=1)
        hj = np.concatenate([hj[:, :1], hj], axis=1)
        uu = np.concatenate([np.zeros((nr, 1)), sj], axis=1)
    return cj, nj, hj, uu


def _spiral_grain(cj, nj, xs, beta, radius, pith):
    """Rotate each row's points and normals about the pith by ``x tan(beta) / radius``."""
    xc = 0.0
    # spiral grain: rotate about the pith, no drift at the widest point
    ang = (xs - xc) * np.tan(beta) / max(radius, 1e-9)
    ca, sa = np.cos(ang)[:, None], np.sin(ang)[:, None]
    rel = cj - pith
    cj = np.stack([ca * rel[..., 0] - sa * rel[..., 1], sa * rel[..., 0] + ca * rel[..., 1]], axis=-1) + pith
    nj = np.stack([ca * nj[..., 0] - sa * nj[..., 1], sa * nj[..., 0] + ca * nj[..., 1]], axis=-1)
    return cj, nj


def _lobe_props(crack, cj, dj, uu, xs, L, nr, Kp):
    """(nr * 2 * Kp, _NPROP) property rows of the lobe's left and right wall vertices."""
    props = np.zeros((nr, 2, Kp, _NPROP))
    for side, sgn in ((0, 1.0), (1, -1.0)):
        pv = props[:, side]
        pv[..., 0:2] = cj + sgn * dj
        pv[..., 2] = xs[:, None]
        pv[..., 3 + _P_LABEL] = CRACK
        pv[..., 3 + _P_CRACK] = crack.id
        pv[..., 3 + _P_U] = uu
        pv[..., 3 + _P_V] = (xs + 0.5 * L)[:, None]
        pv[..., 3 + _P_CX:3 + _P_CY + 1] = cj
        pv[..., 3 + _P_DX:3 + _P_DY + 1] = sgn * dj
        pv[..., 3 + _P_SIDE] = sgn
    return props.reshape(nr * 2 * Kp, _NPROP)


def _lobe_tris(nr, Kp, surface, pinch_lo, pinch_hi):
    """(T, 3) int64 triangles of the lobe's walls, mouth cap and end caps (before
    the merged vertices' degenerate triangles are dropped)."""
    def L_(j, k):
        return j * 2 * Kp + k

    def R_(j, k):
        return j * 2 * Kp + Kp + k

    tris = []
    jv = np.arange(nr - 1)[:, None]
    kv = np.arange(Kp - 1)[None, :]
    # left wall (outward +n): (Lk^j, Lk^j+1, Lk+1^j+1), (Lk^j, Lk+1^j+1, Lk+1^j)
    a, b, cc, dd = L_(jv, kv), L_(jv + 1, kv), L_(jv + 1, kv + 1), L_(jv, kv + 1)
    tris += [np.stack([a, b, cc], -1).reshape(-1, 3), np.stack([a, cc, dd], -1).reshape(-1, 3)]
    a, b, cc, dd = R_(jv, kv), R_(jv, kv + 1), R_(jv + 1, kv + 1), R_(jv + 1, kv)
    tris += [np.stack([a, b, cc], -1).reshape(-1, 3), np.stack([a, cc, dd], -1).reshape(-1, 3)]
    if surface:  # mouth cap, outside the log (outward -t)
        j1 = np.arange(nr - 1)
        tris += [np.stack([L_(j1, 0), R_(j1, 0), R_(j1 + 1, 0)], -1),
                 np.stack([L_(j1, 0), R_(j1 + 1, 0), L_(j1 + 1, 0)], -1)]
    k1 = np.arange(Kp - 1)
    if not pinch_lo:  # cap at the first row (outward -x)
        tris += [np.stack([L_(0, k1), L_(0, k1 + 1), R_(0, k1)], -1),
                 np.stack([L_(0, k1 + 1), R_(0, k1 + 1), R_(0, k1)], -1)]
    if not pinch_hi:
        jl = nr - 1
        tris += [np.stack([L_(jl, k1), R_(jl, k1), L_(jl, k1 + 1)], -1),
                 np.stack([L_(jl, k1 + 1), R_(jl, k1), R_(jl, k1 + 1)], -1)]
    return np.concatenate(tris).astype(np.int64)


# --------------------------------------------------------------------------
# the log prism


def _log_prism(outline: np.ndarray, pith: np.ndarray, L: float, diameter: float):
    """Property vertices, triangles and merge vectors of the extruded outline."""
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
    sb = block(ring, x0, SIDE, u_side, 0.0)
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
    side = np.concatenate([np.stack([sb + i, sb + j, st + j], 1), np.stack([sb + i, st + j, st + i], 1)])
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
    mf = np.concatenate([sb + np.arange(n + 1), st + np.arange(n + 1)])
    mt = np.concatenate([eb[-1] + np.r_[np.arange(n), 0], et[-1] + np.r_[np.arange(n), 0]])
    return props, side_tris, end_tris, mf, mt


# --------------------------------------------------------------------------
# the build


@dataclass
class _Built:
    mesh: SectionMesh
    centre: np.ndarray  # (V, 2) crack centre point (section) or own position
    delta: np.ndarray  # (V, 2) crack wall offset, 0 off the cracks
    crack_id: np.ndarray  # (V,)
    shapes: list


def _build(result, state, cracks, spec) -> _Built:
    lat = result.lattice
    pos = np.asarray(state.positions, float)
    if pos.shape != lat.positions.shape or not np.all(np.isfinite(pos)):
        raise WoodgenError(f"Section {state.index}: node positions are missing or not finite")
    L = float(spec.length)
    outline = resample_outline(pos[lat.boundary], int(spec.segments))
    pith = pos[_pith_node(lat)]
    diameter = 2.0 * float(lat.outer_radius)
    radius = float(np.mean(np.hypot(*(outline - pith).T)))
    perim = float(np.hypot(*np.diff(np.vstack([outline, outline[:1]]), axis=0).T).sum())
    # crack points about 1.5 outline segments apart (crack_detail caps the count)
    ds_target = 1.5 * perim / len(outline)

    log, base_id = _log_solid(outline, pith, L, diameter, state)
    uncracked_volume = log.volume()

    shapes = []
    for cr in sorted(cracks, key=lambda c: c.id):
        shapes += _crack_shape(cr, pos, lat, spec, pith, radius, ds_target)
    id_to_label = {base_id: SIDE, base_id + 1: END}
    cutters, id_to_crack = _crack_cutters(shapes)
    id_to_label.update(dict.fromkeys(id_to_crack, CRACK))
    solid = log - _union_cutters(cutters) if cutters else log
    vp, tv, face_label, face_crack, mfrom, mto = _labelled_mesh(solid, id_to_label, id_to_crack)
    vp, tv, face_label, face_crack, mfrom, mto = retriangulate_end_faces(
        vp, tv, face_label, face_crack, mfrom, mto, L, diameter, pith)

    faces, face_label, face_crack, V, ukey = _split_vertices(
        vp, tv, face_label, face_crack, mfrom, mto)
    weld, vlabel, vcrack, uvs, centre, delta, uvx = _split_fields(V, ukey)
    rn, ringpos, hwood, ring_phase, crack_section = _lattice_attributes(
        lat, pos, uvx, cracks, vlabel, vcrack)

    verts3 = to_3d(uvx[:, 0:2], uvx[:, 2])
    normals = _vertex_normals(verts3, faces)
    wall_side = ukey[:, 3].astype(np.int8)
    atlas_uv, atlas = build_atlas(uvs, vlabel, uvx[:, 2], vcrack, wall_side, perim, diameter)
    mesh = SectionMesh(
        section=int(state.index), time=float(state.time), vertices=verts3, faces=faces,
        normals=normals, uv=atlas_uv, face_label=face_label, vertex_label=vlabel,
        radius_norm=rn.astype(np.float32), ring_phase=ring_phase.astype(np.float32),
        heartwood=hwood.astype(np.float32), crack_section=crack_section,
        meta={"crack_id": np.where(vlabel == CRACK, vcrack, -1).astype(np.int32),
              "face_crack": face_crack, "weld": weld, "length": L, "outline": outline,
              "uncracked_volume": float(uncracked_volume),
              "uv_raw": uvs.astype(np.float64), "wall_side": wall_side, "atlas": atlas,
              "perimeter": perim, "diameter": diameter,
              "ring_pos": ringpos.astype(np.float32), "pith": pith.copy(),
              "cracks": [{k: v for k, v in sh.info.items() if k != "centre_line"}
                         for sh in shapes if sh.info is not None]})
    return _Built(mesh, centre, delta, vcrack, shapes)


def _log_solid(outline, pith, L: float, diameter: float, state):
    """The uncracked log (the outline extruded over L) as a Manifold, and the first of
    the two original ids of its side and end faces."""
    import manifold3d as m3

    props, side_tris, end_tris, mf, mt = _log_prism(outline, pith, L, diameter)
    base_id = m3.Manifold.reserve_ids(2)
    log_mesh = m3.Mesh64(
        vert_properties=np.ascontiguousarray(props),
        tri_verts=np.ascontiguousarray(np.concatenate([side_tris, end_tris]), dtype=np.uint32),
        merge_from_vert=mf.astype(np.uint32), merge_to_vert=mt.astype(np.uint32),
        run_index=np.array([0, 3 * len(side_tris), 3 * (len(side_tris) + len(end_tris))], dtype=np.uint32),
        run_original_id=np.array([base_id, base_id + 1], dtype=np.uint32))
    log = m3.Manifold(log_mesh)
    if log.status() != m3.Error.NoError:
        raise WoodgenError(f"Section {state.index}: the outline does not extrude to a closed solid ({log.status()})")
    return log, base_id


def _crack_cutters(shapes: list):
    """The crack shapes as Manifolds (degenerate ones skipped) and the crack id of
    each cutter's original id."""
    import manifold3d as m3

    id_to_crack = {}
    cutters = []
    if shapes:
        cid0 = m3.Manifold.reserve_ids(len(shapes))
        for q, sh in enumerate(shapes):
            mesh = m3.Mesh64(vert_properties=np.ascontiguousarray(sh.mesh_props),
                             tri_verts=np.ascontiguousarray(sh.tris, dtype=np.uint32),
                             merge_from_vert=sh.merge_from.astype(np.uint32),
                             merge_to_vert=sh.merge_to.astype(np.uint32),
                             run_index=np.array([0, 3 * len(sh.tris)], dtype=np.uint32),
                             run_original_id=np.array([cid0 + q], dtype=np.uint32))
            man = m3.Manifold(mesh)
            if man.status() != m3.Error.NoError or man.volume() <= 0:
                continue  # a degenerate cutter (collapsed to nothing): skip it
            id_to_crack[cid0 + q] = sh.id
            cutters.append(man)
    return cutters, id_to_crack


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


def _union_cutters(cutters: list):
    """One manifold of all cutters: cutters whose bounding boxes overlap are
    unioned (manifold3d boolean), the disjoint groups then composed (a purely
    topological join, exact for disjoint solids and much cheaper than a union)."""
    import manifold3d as m3

    if len(cutters) == 1:
        return cutters[0]
    box = np.array([c.bounding_box() for c in cutters])  # (n, 6)
    lo, hi = box[:, :3], box[:, 3:]
    over = np.all((lo[:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :]), axis=2)
    from scipy.sparse.csgraph import connected_components

    _, comp = connected_components(over, directed=False)
    groups = []
    for g in range(comp.max() + 1):
        idx = np.flatnonzero(comp == g)
        groups.append(cutters[idx[0]] if len(idx) == 1 else
                      m3.Manifold.batch_boolean([cutters[i] for i in idx], m3.OpType.Add))
    if len(groups) == 1:
        return groups[0]
    compose = getattr(m3.Manifold, "compose", None)
    if compose is not None:
        return compose(groups)
    return m3.Manifold.batch_boolean(groups, m3.OpType.Add)  # pragma: no cover


def _vertex_normals(verts: np.ndarray, faces: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3) float32; vertices whose faces all
    have zero area take ``fallback`` (or +X)."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    fn = np.cross(b - a, c - a)
    n = np.zeros_like(verts)
    for k in range(3):
        for d in range(3):
            n[:, d] += np.bincount(faces[:, k], weights=fn[:, d], minlength=len(verts))
    ln = np.linalg.norm(n, axis=1)
    bad = ln <= 1e-30
    n[~bad] /= ln[~bad, None]
    if bad.any():
        n[bad] = fallback[bad] if fallback is not None else np.array([1.0, 0.0, 0.0])
    return n.astype(np.float32)


# --------------------------------------------------------------------------
# stable topology


def _build_stable(result, spec, secs) -> list:
    lat = result.lattice
    last = result.states[-1]
    built = _build(result, last, last.cracks, spec)
    fm = built.mesh
    V = len(fm.vertices)
    uv2, xs = to_section(fm.vertices)
    # position groups: all split copies of a position move together; a group that
    # holds a crack-wall copy uses that crack's map (the lowest crack id).
    grp = np.asarray(fm.meta["weld"], np.int64)
    is_crack = fm.vertex_label == CRACK
    order = np.lexsort((np.where(is_crack, built.crack_id, 2**31 - 1), ~is_crack, grp))
    _, head = np.unique(grp[order], return_index=True)  # first of each group in that order
    first_of_group = order[head]
    rep = first_of_group[grp]  # representative vertex of each group
    rep_crack = is_crack[rep]
    # the point whose lattice motion each vertex follows, and its wall offset
    anchor = np.where(rep_crack[:, None], built.centre[rep], uv2)
    delta = np.where(rep_crack[:, None], built.delta[rep], 0.0)
    cid = np.where(rep_crack, built.crack_id[rep], -1)
    pos_last = np.asarray(last.positions, float)
    tri, w = _locator(lat).locate(anchor, pos_last)
    corners = lat.triangles[tri]
    # opening ratio per crack vertex, from the broken spring of its crack nearest
    # to the anchor (final positions)
    spring_of = np.full(V, -1, np.int64)
    by_id = {int(c.id): c for c in last.cracks}
    from scipy.spatial import cKDTree

    for c_id in np.unique(cid[cid >= 0]):
        cr = by_id.get(int(c_id))
        if cr is None or len(cr.springs) == 0:
            continue
        sp = np.asarray(cr.springs, np.int64)
        mid = 0.5 * (pos_last[lat.springs[sp, 0]] + pos_last[lat.springs[sp, 1]])
        sel = np.flatnonzero(cid == c_id)
        _, nn = cKDTree(mid).query(anchor[sel])
        spring_of[sel] = sp[np.asarray(nn).reshape(-1)]
    crack_open = {int(c.id): int(c.opened_section) for c in last.cracks}
    vert_open = np.array([crack_open.get(int(c), 0) for c in cid], np.int64)
    final_open = np.asarray(last.opening, float)
    meshes = []
    for s in secs:
        st = result.states[s]
        pk = np.asarray(st.positions, float)
        img = (pk[corners] * w[:, :, None]).sum(axis=1)
        ratio = np.zeros(V)
        has = spring_of >= 0
        ok = has & np.asarray(st.broken, bool)[np.maximum(spring_of, 0)]
        fo = final_open[np.maximum(spring_of, 0)]
        ratio[ok] = np.where(fo[ok] > 0, np.clip(np.asarray(st.opening, float)[spring_of[ok]] / np.where(fo[ok] > 0, fo[ok], 1.0), 0.0, 1.0), 1.0)
        # cracks without spring data: open fully from their opening Section
        nos = (cid >= 0) & ~has
        ratio[nos] = (s >= vert_open[nos]).astype(float)
        if s == len(result.states) - 1:  # exactly the final mesh
            verts3, normals = fm.vertices, fm.normals
        else:
            verts3 = to_3d(img + ratio[:, None] * delta, xs)
            normals = _vertex_normals(verts3, fm.faces, fallback=fm.normals.astype(float))
        meshes.append(SectionMesh(
            section=int(st.index), time=float(st.time), vertices=verts3, faces=fm.faces,
            normals=normals, uv=fm.uv, face_label=fm.face_label, vertex_label=fm.vertex_label,
            radius_norm=fm.radius_norm, ring_phase=fm.ring_phase, heartwood=fm.heartwood,
            crack_section=fm.crack_section,
            meta={"crack_id": fm.meta["crack_id"], "face_crack": fm.meta["face_crack"],
                  "length": fm.meta["length"], "cracks": fm.meta["cracks"],
                  "crack_open": np.array([s >= c["opened_section"] for c in fm.meta["cracks"]], bool),
                  "weld": grp, "stable": True, "outline": fm.meta["outline"],
                  "uv_raw": fm.meta["uv_raw"], "wall_side": fm.meta["wall_side"],
                  "atlas": fm.meta["atlas"], "ring_pos": fm.meta["ring_pos"],
                  "pith": pk[_pith_node(lat)].copy()}))
    return meshes


# --------------------------------------------------------------------------
# a synthetic simulation, for tests and benchmarks of the mesh builder


def synthetic_result(spec, n_cracks: int = 4, shrink: float = 0.03, max_width: float = 3e-3,
                     seed: int | None = None):
    """A hand-made :class:`~woodgen.simulation.states.SimulationResult` with radial checks.

    The lattice is the real one (``lattice_for(spec)``); Section k's node
    positions are the green ones shrunk uniformly about the origin by
    ``shrink * k / (S - 1)``; ``n_cracks`` radial checks run from the bark inward
    (depth 10-50 % of the radius), open at different Sections and widen linearly
    afterwards, their width falling from ``max_width`` (scaled per crack) at the
    mouth to 0 at the tip. Springs within half a cell of a crack's line are marked
    broken from its opening Section, with the crack's width as their opening.
    This is a geometric fixture, not physics: use :func:`woodgen.simulate` for that.
    """
    from ..simulation.lattice import lattice_for
    from ..simulation.states import SimulationResult

    lat = lattice_for(spec)
    S = int(spec.sections) + 1
    rng = np.random.default_rng([int(spec.seed if seed is None else seed), 0xC4AC])
    h = float(lat.meta["spacing"])
    pith = lat.positions[_pith_node(lat)]
    lines, opened, wscale = _synthetic_lines(lat, rng, n_cracks, S, h, pith)
    springs_of, sfrac = _springs_along(lat, lines, h, pith)
    break_section = np.full(lat.n_springs, -1, np.int64)
    for i, sp in enumerate(springs_of):
        fresh = sp[break_section[sp] < 0]
        break_section[fresh] = opened[i]
    states = [_synthetic_state(k, S, lat, spec, shrink, max_width, n_cracks, opened, wscale,
                               lines, springs_of, sfrac, break_section)
              for k in range(S)]
    return SimulationResult(spec=spec, lattice=lat, states=states,
                            break_section=break_section.astype(np.int32), tolerance=1e-6)


def _synthetic_lines(lat, rng, n_cracks: int, S: int, h: float, pith: np.ndarray):
    """The fixture's crack lines from the bark inward, their opening Sections and
    width scales (the random draws in their fixed order)."""
    R = lat.outer_radius
    bnd = lat.positions[lat.boundary]
    ang_b = np.arctan2(bnd[:, 1] - pith[1], bnd[:, 0] - pith[0])
    rad_b = np.hypot(bnd[:, 0] - pith[0], bnd[:, 1] - pith[1])
    o = np.argsort(ang_b)
    ang_b, rad_b = ang_b[o], rad_b[o]
    angles = np.sort(rng.uniform(0, 2 * np.pi, n_cracks)) if n_cracks else np.zeros(0)
    # keep checks apart so they do not overlap (a fixture, not a fracture model)
    if n_cracks > 1:
        angles = np.linspace(0, 2 * np.pi, n_cracks, endpoint=False) + rng.uniform(-0.3, 0.3, n_cracks) * (2 * np.pi / n_cracks)
    depth = rng.uniform(0.1, 0.5, n_cracks) * R
    opened = rng.integers(1, max(2, S), n_cracks) if S > 1 else np.zeros(n_cracks, int)
    wscale = rng.uniform(0.4, 1.0, n_cracks)
    lines = []
    for a, d in zip(angles, depth):
        r0 = float(np.interp(a, ang_b, rad_b, period=2 * np.pi))
        m = max(3, int(np.ceil(d / h)) + 1)
        rr = np.linspace(r0, r0 - d, m)
        lines.append(pith + rr[:, None] * np.array([np.cos(a), np.sin(a)]))
    return lines, opened, wscale


def _springs_along(lat, lines: list, h: float, pith: np.ndarray):
    """Per line: the springs within half a cell of it (mouth first) and their
    fraction of the way from the mouth to the tip."""
    from scipy.spatial import cKDTree

    mids0 = lat.spring_midpoints()
    springs_of, sfrac = [], []
    tree = cKDTree(mids0)
    for line in lines:
        seg = np.hypot(*np.diff(line, axis=0).T)
        cum = np.concatenate([[0], np.cumsum(seg)])
        dense = np.linspace(0, cum[-1], max(4, int(cum[-1] / (0.25 * h))))
        pts = np.stack([np.interp(dense, cum, line[:, 0]), np.interp(dense, cum, line[:, 1])], 1)
        cand = sorted(set(np.concatenate([np.asarray(c, int) for c in tree.query_ball_point(pts, 0.5 * h)])))
        cand = np.array([c for c in cand if lat.cos2_theta[c] < 0.5], dtype=np.int64)
        # order from the mouth inward by distance from the pith, descending
        rmid = np.hypot(*(mids0[cand] - pith).T) if len(cand) else np.zeros(0)
        cand = cand[np.argsort(-rmid)]
        springs_of.append(cand)
        sfrac.append(np.clip((rmid[np.argsort(-rmid)].max() - rmid[np.argsort(-rmid)]) / max(cum[-1], 1e-12), 0, 1)
                     if len(cand) else np.zeros(0))
    return springs_of, sfrac


def _synthetic_state(k: int, S: int, lat, spec, shrink: float, max_width: float, n_cracks: int,
                     opened, wscale, lines, springs_of, sfrac, break_section):
    """Section k of the fixture: the shrunk positions, the broken springs and the
    open cracks with their widths."""
    from ..simulation.states import Crack, SectionState

    fac = 1.0 - shrink * (k / max(S - 1, 1))
    pos = lat.positions * fac
    broken = (break_section >= 0) & (break_section <= k)
    opening = np.zeros(lat.n_springs)
    cracks = []
    for i in range(n_cracks):
        if k < opened[i]:
            continue
        grow = (k - opened[i] + 1) / max(S - opened[i], 1)
        w0 = max_width * wscale[i] * grow
        line = lines[i] * fac
        seg = np.hypot(*np.diff(line, axis=0).T)
        cum = np.concatenate([[0], np.cumsum(seg)])
        width = w0 * (1.0 - cum / cum[-1]) ** 0.8
        sp = springs_of[i]
        opening[sp] = np.maximum(opening[sp], w0 * (1.0 - sfrac[i]) ** 0.8)
        cracks.append(Crack(id=i, kind="radial_check", springs=sp.astype(np.int32), polyline=line,
                            width=width, length=float(cum[-1]), depth=float(cum[-1]),
                            opened_section=int(opened[i]), reaches_surface=True))
    return SectionState(index=k, time=spec.years * k / max(S - 1, 1), positions=pos,
                        broken=broken, opening=opening, moisture=None, mc_mean=0.15,
                        mc_surface=0.15, mc_core=0.15, energy=0.0, residual=0.0,
                        n_solves=0, n_breaks=int(broken.sum()), cracks=cracks)
