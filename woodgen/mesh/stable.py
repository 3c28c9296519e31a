"""Stable topology: one mesh for every Section, the last Section's, moved.

The last Section's mesh (every crack that ever opens) is the one topology; for
Section k every vertex is moved by a continuous map of the final section onto
Section k: points off the cracks follow the lattice's motion (barycentric
coordinates in the final deformed lattice, re-evaluated with Section k's node
positions); crack-wall points go to the crack's centre surface mapped the same
way, plus their wall offset scaled by the crack's opening at Section k relative
to the final one (per broken spring; 0 before it broke). So not-yet-open cracks
have zero width and Section 0 is the uncracked log. Vertices at the same final
position get the same image, so the mesh stays closed. The opening ratio is
clipped to [0, 1]: a crack that was wider earlier than at the end is shown at its
final width (wider walls could cut through neighbours the final topology does not
know about). Points move in the straight frame and then go through the stem
form's map (:mod:`.form`), as the last Section's did. ``welded()`` merges by the final mesh's topological vertices
(``meta['weld']``), since closed walls make points coincide.
"""

from __future__ import annotations

import numpy as np

from .bark import bark_shells, face_attached, lift_offsets, place
from .geometry import _vertex_normals, resample_outline, to_3d, to_plane
from .labels import CRACK
from .sampling import _locator, _pith_node
from .sequence import SectionMesh


def _build_stable(result, built, secs) -> list:
    """The meshes of Sections ``secs`` in the stable topology.

    Parameters
    ----------
    result : SimulationResult
    built : woodgen.mesh.builder._Built
        The last Section's build: its mesh and, per vertex, the crack centre point,
        wall offset and crack id.
    secs : list of int
        Section indices.

    Returns
    -------
    list of SectionMesh
        One per Section of ``secs``, all sharing the last Section's faces.
    """
    lat = result.lattice
    last = result.states[-1]
    fm = built.mesh
    V = len(fm.vertices)
    # the straight frame (before the stem form, woodgen.mesh.form), mapped after
    uv2, xs = built.plane if built.plane is not None else to_plane(fm.vertices)
    form = built.form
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
    bark = built.bark
    if bark is not None:  # bark points are placed on the outline (woodgen.mesh.bark), not the lattice
        b0 = bark[2]
        anchor[b0:] = np.asarray(last.positions, float)[_pith_node(lat)]
    stubs = getattr(built, "stubs", None)
    if stubs is not None:  # so are the branch stubs' (woodgen.mesh.stubs), after the bark
        anchor[stubs[1]:] = np.asarray(last.positions, float)[_pith_node(lat)]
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
            p2 = img + ratio[:, None] * delta
            xk = xs
            if bark is not None:
                b0 = bark[2]
                lift = lift_offsets(bark[0], bark[1].lift_phase(st.time), 1e-3 * bark[1].lift_mm())
                pb, xb = place(bark[0], lat, pk, pk[_pith_node(lat)], bark[1].attached(st.time), lift)
                p2 = p2.copy()
                p2[b0:b0 + len(pb)] = pb
                xk = np.array(xs, float, copy=True)
                xk[b0:b0 + len(xb)] = xb
            if stubs is not None:
                from .stubs import place as place_stubs

                ps, xst = place_stubs(stubs[0], lat, pk, pk[_pith_node(lat)])
                p2 = p2.copy()
                p2[stubs[1]:] = ps
                xk = np.array(xk, float, copy=True)
                xk[stubs[1]:] = xst
            arris = getattr(built, "arris", None)
            if arris is not None and arris.rows:  # this Section's rounding (woodgen.mesh.arris)
                # the wood's vertices only (the bark's pieces, after them, keep their ends)
                nw = min(bark[2] if bark is not None else len(p2), stubs[1] if stubs is not None else len(p2))
                outline_s = resample_outline(pk[lat.boundary], len(fm.meta["outline"]))
                pw, xw = arris.apply(p2[:nw], xk[:nw], st.time, outline_s, pk[_pith_node(lat)])
                p2 = np.vstack([pw, p2[nw:]])
                xk = np.concatenate([xw, np.asarray(xk, float)[nw:]])
            verts3 = to_3d(*form.apply(p2, xk)) if form is not None else to_3d(p2, xk)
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
                  # points of a crack not open here (yet): its walls and mouth meet
                  "shut": (cid >= 0) & (ratio <= 0.0) if s != len(result.states) - 1 else np.zeros(V, bool),
                  "uv_raw": fm.meta["uv_raw"], "wall_side": fm.meta["wall_side"],
                  "atlas": fm.meta["atlas"], "ring_pos": fm.meta["ring_pos"],
                  "pith": pk[_pith_node(lat)].copy(),
                  "end_faces_kept": fm.meta.get("end_faces_kept", 0),
                  "arris": _arris_meta(built, st.time),
                  **({"bark_attached": face_attached(bark, fm.faces, st.time, V),
                      "bark_shells": bark_shells(bark)} if bark is not None else {}),
                  **({k: fm.meta[k] for k in ("island_label", "stub_sx") if k in fm.meta})}))
    return meshes


def _arris_meta(built, years: float) -> dict:
    """``meta['arris']`` of a moved Section (as :func:`.builder._arris_meta`)."""
    arris = getattr(built, "arris", None)
    if arris is None:
        return {"radius": 0.0, "extent": 0.0, "rows": 0}
    return {"radius": arris.mean(years) if arris.rows else 0.0, "extent": float(arris.extent),
            "rows": int(arris.rows)}
