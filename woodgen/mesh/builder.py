"""The 3D mesh builder: each Section's cracked cross-section as a closed 3D log.

Pipeline, per Section (:func:`build_section_mesh`):

1. **Outline.** The boundary nodes of the lattice at the Section's node positions,
   resampled to ``spec.segments`` points evenly by arc length (starting at boundary
   node 0, counter-clockwise; :func:`.geometry.resample_outline`). The simulation
   moves the nodes on either side of an open crack apart, so this outline already
   carries the crack gaps (bridged by straight chords); the crack volumes below cut
   them open.
2. **Log prism** (:mod:`.solid`). The outline extruded along the log axis over
   ``spec.length``: side quads and end faces (their triangles are replaced in
   step 4).
3. **Crack volumes** (:mod:`.crack_volumes`), closed meshes subtracted from the
   prism with ``manifold3d``: two lobes per crack, one from each end face, showing
   the simulated section there and closing into the log. Cutters whose bounding
   boxes overlap are unioned, the rest composed, and the whole set subtracted in
   one boolean.
4. **End grain.** Each end face is triangulated again after the boolean
   (:mod:`.endcaps`: constrained Delaunay of the boundary, the pith and points
   graded by a sizing field, fine at the boundary and coarse inside, within a
   triangle budget set by the side and crack walls), instead of the boolean's
   slivers.
5. **Stem form** (:mod:`.form`). The mesh is sliced at planes across the log
   after the boolean and every vertex (side, end faces, crack walls) goes through one
   smooth map: taper, ovality, sweep, butt flare, angled end cuts. Before it, in
   the straight frame, the arris (:mod:`.arris`): the edge where the side meets
   each end face rounded with the Section's age (rows sliced with the stem form's
   planes, every vertex through one injective map).
6. **Knots** (:mod:`.knot_faces`). Each branch knot's oval where it meets the side
   is imprinted into the side faces (local cuts across the log) and its faces
   labelled KNOT; the end caps take each knot's outline in the simulated section
   as extra vertices (step 4) and their triangles in a knot are labelled KNOT
   too (their island stays the end face's: ``meta['island_label']``).
7. **Labels and attributes.** Every input vertex carries manifold3d vertex
   properties (:mod:`.properties`: surface label, crack id, UV, crack centre point
   and wall offset, wall side) that manifold3d interpolates onto the vertices its
   booleans create; face labels come from the original mesh ID of each output
   triangle run (manifold3d's ``run_original_id``). Vertices are split where label,
   crack, wall side or UV change, so each vertex has one label and one normal
   (:mod:`.solid`). radius_norm, ring_phase and heartwood are interpolated
   barycentrically from the lattice triangle containing the vertex's section
   position in that Section's deformed lattice (:mod:`.sampling`). The UVs are
   packed into one atlas (:mod:`.uvatlas`).

7. **Bark** (:mod:`.bark`, unless the log is debarked: ``spec.bark``). The
   pieces of :func:`woodgen.simulation.bark.layout`, cut at the mouths of the
   checks, as closed shells on the side appended after the wood (so the
   boolean and the end caps never see them), placed on the outline at this
   Section's node positions plus their radial offset, through the same stem
   form map; label ``BARK``, their own atlas island. ``varying``: the pieces
   attached at the Section; ``stable``: all of them, fallen ones sunk below the
   wood surface (``meta['bark_attached']`` per face).

8. **Branch stubs** (:mod:`.stubs`, ``spec.branch_stubs``). Where a knot's branch
   was cut (sound knots, limbed) or broke off (dead knots), a closed shell
   along the branch stands proud of the side (through the bark), appended
   after the wood and the bark; label ``KNOT``, their own atlas island
   (``('stub',)``), textured from the knot's oval (``meta['stub_sx']``).

Frame: metres, +Y up, the log's axis along +X, centred on the origin (:mod:`.geometry`).
The result is a :class:`.sequence.SectionMesh`.

Topology over time (:func:`build_meshes`, a :class:`.sequence.MeshSequence`):

* ``varying``: each Section meshed from its own state.
* ``stable``: the last Section's mesh (every crack that ever opens) is the one
  topology, its vertices moved to each Section (:mod:`.stable`); cracks not yet
  open have zero width.

Speed: ``benchmarks/bench_mesh.py`` times one Section with 100 cracks and whole
sequences in both topology modes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import WoodgenError
from .arris import resolve_arris
from .crack_volumes import _crack_cutters, _crack_shape, _union_cutters
from .endcaps import retriangulate_end_faces
from .form import knots, resolve_form, slice_at_knots
from .geometry import _vertex_normals, resample_outline, to_3d
from .bark import build as build_bark
from .bark import bark_shells, face_attached, lift_offsets, orient
from .bark import place as place_bark
from .labels import BARK, CRACK, END, KNOT, SIDE
from .sampling import _lattice_attributes, _pith_node
from .sequence import MeshSequence, SectionMesh
from .solid import _labelled_mesh, _log_solid, _split_fields, _split_vertices
from .stable import _build_stable
from .uvatlas import build_atlas, shared_atlas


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
        last = result.states[-1]
        meshes = _build_stable(result, _build(result, last, last.cracks, spec, stable=True), secs)
    return MeshSequence(meshes=meshes, topology=topology, times=times)


@dataclass
class _Built:
    """One Section's build: its mesh and, per vertex, what the stable topology moves."""

    mesh: SectionMesh
    centre: np.ndarray  # (V, 2) crack centre point (section) or own position
    delta: np.ndarray  # (V, 2) crack wall offset, 0 off the cracks
    crack_id: np.ndarray  # (V,)
    shapes: list
    plane: tuple = None  # (plane points (V, 2), axial positions (V,)) before the stem form
    form: object = None  # the StemForm that shapes them (woodgen.mesh.form)
    bark: tuple = None  # (BarkGeometry, BarkLayout, first bark vertex) or None (woodgen.mesh.bark)
    arris: object = None  # the Arris that rounds the end edges (woodgen.mesh.arris)
    stubs: tuple = None  # (StubGeometry, first stub vertex) or None (woodgen.mesh.stubs)


def _imprint_knots(lat, V, faces, face_label, face_crack, ukey, L):
    """The branch knots' ovals on the side, labelled KNOT (:mod:`.knot_faces`)."""
    kf = getattr(lat, "knots", None)
    if kf is None or len(kf) == 0 or lat.growth is None:
        return V, faces, face_label, face_crack, ukey
    from .knot_faces import imprint_knots

    return imprint_knots(V, faces, face_label, face_crack, ukey, kf.surface_ovals(), L,
                         lambda xy: lat.growth.from_xy(np.asarray(xy, float))[1])


def _build(result, state, cracks, spec, stable: bool = False) -> _Built:
    """The mesh of Section ``state`` with ``cracks`` cut (the steps of the module
    docstring), its knots imprinted, and its bark (:mod:`.bark`: the pieces
    attached at this Section; ``stable``: every piece, the fallen ones sunk)."""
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

    # arris rows near each end (woodgen.mesh.arris): in the prism's side and in the
    # crack cutters' rows before the boolean, so the side is not a fan of long
    # slivers that the planes would cut many times over (see the module docstring)
    arris = resolve_arris(spec, state.time)
    rings = arris.planes()
    log, base_id, side_ids = _log_solid(outline, pith, L, diameter, state, rings)
    uncracked_volume = log.volume()

    shapes = []
    for cr in sorted(cracks, key=lambda c: c.id):
        shapes += _crack_shape(cr, pos, lat, spec, pith, radius, ds_target, rows=rings)
    id_to_label = {base_id + 1: END, **dict.fromkeys(side_ids, SIDE)}
    cutters, id_to_crack = _crack_cutters(shapes)
    id_to_label.update(dict.fromkeys(id_to_crack, CRACK))
    solid = log - _union_cutters(cutters) if cutters else log
    vp, tv, face_label, face_crack, mfrom, mto = _labelled_mesh(solid, id_to_label, id_to_crack)
    from .knot_faces import knot_outline_points

    vp, tv, face_label, face_crack, mfrom, mto, end_kept = retriangulate_end_faces(
        vp, tv, face_label, face_crack, mfrom, mto, L, diameter, pith, points=knot_outline_points(lat))

    faces, face_label, face_crack, V, ukey = _split_vertices(
        vp, tv, face_label, face_crack, mfrom, mto)
    # stem form (woodgen.mesh.form): sliced at planes across the log here, after
    # the boolean (whose simplification would merge such rows) and the end faces,
    # then every vertex mapped
    form = resolve_form(spec, lat.positions[_pith_node(lat)], diameter)
    planes = knots(form)
    # the arris rows, with the stem form's planes (a vertex already on a plane
    # is not cut again)
    planes = np.union1d(planes, rings)
    if len(planes):
        V, faces, face_label, face_crack, ukey = slice_at_knots(V, faces, face_label, face_crack, ukey, planes)
    V, faces, face_label, face_crack, ukey = _imprint_knots(lat, V, faces, face_label, face_crack, ukey, L)
    if getattr(lat, "knots", None) is not None and len(lat.knots):
        from .knot_faces import label_end_knots

        V, faces, face_label, face_crack, ukey = label_end_knots(V, faces, face_label, face_crack, ukey,
                                                                 lat.knots, lat.growth, L)
    weld, vlabel, vcrack, uvs, centre, delta, uvx = _split_fields(V, ukey)
    rn, ringpos, hwood, ring_phase, crack_section = _lattice_attributes(
        lat, pos, uvx, cracks, vlabel, vcrack)

    rounded = arris.apply(uvx[:, 0:2], uvx[:, 2], state.time, outline, pith)
    verts3 = to_3d(*form.apply(*rounded))
    normals = _vertex_normals(verts3, faces)
    wall_side = ukey[:, 3].astype(np.int8)
    arrays = dict(verts3=verts3, normals=normals, faces=faces, face_label=face_label, face_crack=face_crack,
                  vlabel=vlabel, vcrack=vcrack, weld=weld, uvs=uvs, uvx=uvx, centre=centre, delta=delta,
                  wall_side=wall_side, rn=rn, ringpos=ringpos, hwood=hwood, ring_phase=ring_phase,
                  crack_section=crack_section)
    bark = _bark_part(result, state, spec, planes, pos, pith, diameter, L, stable)
    if bark is not None:
        geom, layout, p2b, xb = bark
        vb = to_3d(*form.apply(p2b, xb))
        first = _append_shells(arrays, vb, orient(vb, geom.faces, geom.piece), BARK, geom.weld, geom.uv,
                               p2b, xb, 0.0)
        bark = (geom, layout, first)
    # KNOT corners on the end faces (woodgen.mesh.knot_faces.label_end_knots) lie in their island
    island = arrays["vlabel"].copy()
    island[(island == KNOT) & (np.abs(arrays["uvx"][:, 2]) >= 0.5 * L - 1e-9)] = END
    stub_sx = None
    stubs = _stub_part(result, state, spec, pos, pith, perim, radius, L)
    if stubs is not None:
        from .stubs import orient as orient_stubs
        from .uvatlas import STUB_ISLAND

        sg, p2s, xst = stubs
        vs = to_3d(*form.apply(p2s, xst))
        sg.faces = orient_stubs(vs, sg.faces, sg.stub)
        side_ring = arrays["ringpos"][arrays["vlabel"] == SIDE]
        first = _append_shells(arrays, vs, sg.faces, KNOT, sg.weld, sg.uv, p2s, xst,
                               float(np.median(side_ring)) if len(side_ring) else 0.0)
        island = np.concatenate([island, np.full(len(vs), STUB_ISLAND, island.dtype)])
        stub_sx = np.full((len(arrays["verts3"]), 2), np.nan)
        stub_sx[first:] = sg.sx
        stubs = (sg, first)
    (verts3, normals, faces, face_label, face_crack, vlabel, vcrack, weld, uvs, uvx, centre, delta, wall_side, rn,
     ringpos, hwood, ring_phase, crack_section) = arrays.values()
    atlas_uv, atlas = build_atlas(uvs, island, uvx[:, 2], vcrack, wall_side, perim, diameter)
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
              "end_faces_kept": int(end_kept),
              "arris": _arris_meta(arris, state.time),
              "cracks": [{k: v for k, v in sh.info.items() if k != "centre_line"}
                         for sh in shapes if sh.info is not None]})
    if bark is not None:
        mesh.meta["bark_attached"] = face_attached(bark, faces, state.time, len(verts3))
        mesh.meta["bark_shells"] = bark_shells(bark)
    if stubs is not None or (island != vlabel).any():
        mesh.meta["island_label"] = island
    if stubs is not None:
        mesh.meta["stub_sx"] = stub_sx
    return _Built(mesh, centre, delta, vcrack, shapes, (uvx[:, 0:2].copy(), uvx[:, 2].copy()), form, bark, arris,
                  stubs)


def _append_shells(arrays: dict, verts: np.ndarray, faces: np.ndarray, label: int, weld, uv, p2, x,
                   ring_pos: float) -> int:
    """Append a part of closed shells outside the wood (the bark's pieces, the
    branch stubs) to the mesh's arrays (``arrays``, in place): its 3D points,
    local ``faces`` (oriented), label, local welds (after the mesh's), raw UVs,
    plane points ``p2`` and axial positions ``x``; ring radius 1 (at the bark),
    ring position ``ring_pos``, no heartwood, no crack. Returns the index of its
    first vertex."""
    first, n = len(arrays["verts3"]), len(verts)

    def cat(key, block):
        arrays[key] = np.concatenate([arrays[key], np.asarray(block).astype(arrays[key].dtype)])

    w = arrays["weld"]
    cat("verts3", verts)
    cat("normals", _vertex_normals(verts, faces))
    cat("faces", np.asarray(faces) + first)
    cat("face_label", np.full(len(faces), label))
    cat("face_crack", np.full(len(faces), -1))
    cat("vlabel", np.full(n, label))
    cat("vcrack", np.full(n, -1))
    cat("weld", np.asarray(weld) + (int(w.max()) + 1 if len(w) else 0))
    cat("uvs", uv)
    cat("uvx", np.c_[p2, x])
    cat("centre", p2)
    cat("delta", np.zeros((n, 2)))
    cat("wall_side", np.zeros(n))
    cat("rn", np.ones(n))
    cat("ringpos", np.full(n, ring_pos))
    cat("hwood", np.zeros(n))
    cat("ring_phase", np.zeros(n))
    cat("crack_section", np.full(n, -1))
    return first


def _stub_part(result, state, spec, pos, pith, perim, radius, L):
    """(StubGeometry, plane points, axial positions) of the log's branch stubs at
    this Section (:mod:`.stubs`), or None when it has none."""
    lat = result.lattice
    kf = getattr(lat, "knots", None)
    if kf is None or len(kf) == 0 or lat.growth is None:
        return None
    from ..simulation.knots import branch_stubs, stub_params
    from .stubs import build as build_stubs
    from .stubs import place as place_stubs

    params = stub_params(spec.species, spec)
    figures = spec.resolved_bark() if hasattr(spec, "resolved_bark") else None
    bark_t = float(figures["thickness"]) if figures is not None else 0.0
    geom = build_stubs(branch_stubs(kf, params, int(spec.seed)), lat,
                       lambda xy: lat.growth.from_xy(np.asarray(xy, float))[1], L, perim, radius,
                       bark_t, int(spec.seed))
    if geom is None:
        return None
    p2, xs = place_stubs(geom, lat, pos, pith)
    return geom, p2, xs


def _bark_part(result, state, spec, planes, pos, pith, diameter, L, stable):
    """(BarkGeometry, BarkLayout, plane points, axial positions) of the log's bark
    at this Section (:mod:`.bark`), or None for a debarked log."""
    figures = spec.resolved_bark() if hasattr(spec, "resolved_bark") else None
    if figures is None:
        return None
    from ..simulation.bark import layout as bark_layout

    lay = bark_layout(figures, diameter, L, int(spec.seed))
    t = float(state.time)
    ring = max(32, int(spec.segments) // 4)  # bark columns: relief lives mostly in the normal map
    # the stem form's planes, thinned to the bark's own row spacing (L / 12): the
    # wood needs them all for its long side rows; bark pieces are short and their
    # rows already follow the bend within the form's chord tolerance
    thin = []
    for p in np.sort(np.asarray(planes, float)):
        if not thin or p - thin[-1] >= L / 12.0:
            thin.append(p)
    geom = build_bark(lay, result.lattice, pos, ring, thin, keep=None if stable else lay.attached(t))
    lift = lift_offsets(geom, lay.lift_phase(t), 1e-3 * lay.lift_mm())  # loosening pieces lift first
    p2, xb = place_bark(geom, result.lattice, pos, pith, lay.attached(t) if stable else None, lift)
    return geom, lay, p2, xb


def _arris_meta(arris, years: float) -> dict:
    """``meta['arris']``: the mean rounding radius in the mesh at this Section (m),
    the row extent (m) and rows of the topology."""
    return {"radius": arris.mean(years) if arris.rows else 0.0, "extent": float(arris.extent),
            "rows": int(arris.rows)}
