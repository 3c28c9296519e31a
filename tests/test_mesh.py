"""The 3D mesh builder: closed oriented manifolds, the cracks the simulation made
(and only those) at the simulated opening, labels/attributes, stable topology.

Two inputs: a synthetic SimulationResult (real lattice, uniform shrinkage, hand-made
radial checks of known geometry, see ``synthetic_simulation.synthetic_result``) and a small
run of the real ``woodgen.simulate``.
"""

from __future__ import annotations

from pathlib import Path

import manifold3d as m3
import numpy as np
import pytest

import twins.mesh as T
from synthetic_simulation import synthetic_result
from woodgen import Spec, WoodgenError
from woodgen.mesh import CRACK, END, SIDE, build_meshes, build_section_mesh
from woodgen.mesh._kernels import barycentric_pick
from woodgen.mesh.crack_volumes import MIN_VISIBLE_WIDTH, crack_opening_area
from woodgen.mesh.geometry import PLANE_TO_3D, resample_outline, to_3d, to_plane
from woodgen.mesh.sequence import slice_plane

#: The straight prism these tests measure against the simulated section (the stem
#: form, which shapes it, has its own tests: tests/test_stem_form.py), debarked: the
#: volumes, end-face openings, slice areas and vertex identities here are the wood's
#: (the default log's bark shells, closed at every Section in both topologies, are
#: tested in tests/test_bark.py and tests/test_bark_default.py).
# the wood alone: branch stubs (tests/test_stubs.py) add closed shells outside it
CYLINDER = dict(taper=0.0, ovality=1.0, sweep=0.0, bark="off", branch_stubs="off")
SPEC = Spec(nodes=4000, sections=6, seed=3, **CYLINDER)


def _area(p):
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


@pytest.fixture(scope="module")
def synth():
    return synthetic_result(SPEC, n_cracks=5)


@pytest.fixture(scope="module")
def varying(synth):
    return build_meshes(synth, SPEC, "varying")


@pytest.fixture(scope="module")
def stable(synth):
    return build_meshes(synth, SPEC, "stable")


@pytest.fixture(scope="module")
def real():
    simulation = pytest.importorskip("woodgen.simulation")
    spec = Spec(nodes=5000, sections=4, seed=1, emc_amplitude=0.0, **CYLINDER)
    res = simulation.simulate(spec)
    return spec, res, build_meshes(res, spec, "varying")


def _check_closed(m):
    tm = m.to_trimesh(welded=True)
    assert tm.is_watertight, f"Section {m.section} not watertight"
    assert tm.is_winding_consistent, f"Section {m.section} winding inconsistent"
    assert tm.volume > 0
    assert np.isclose(tm.volume, m.volume(), rtol=1e-9)
    assert np.all(np.isfinite(m.vertices)) and np.all(np.isfinite(m.normals))
    v, f = m.welded()
    a = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    assert a.min() > 0.0, "degenerate triangle"
    assert np.all(f[:, 0] != f[:, 1]) and np.all(f[:, 1] != f[:, 2]) and np.all(f[:, 0] != f[:, 2])
    # every edge shared by exactly two faces, in opposite directions (oriented 2-manifold)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    code = e[:, 0].astype(np.int64) * len(v) + e[:, 1]
    assert len(np.unique(code)) == len(code)
    rev = e[:, 1].astype(np.int64) * len(v) + e[:, 0]
    assert np.isin(rev, code).all()


# ---------------------------------------------------------------- frame, kernels


def test_frame_is_right_handed_and_round_trips():
    assert np.isclose(np.linalg.det(PLANE_TO_3D), 1.0)
    uv = np.random.default_rng(0).normal(size=(20, 2))
    x = np.linspace(-1, 1, 20)
    p3 = to_3d(uv, x)
    np.testing.assert_allclose(p3, (PLANE_TO_3D @ np.c_[uv, x].T).T)
    uv2, x2 = to_plane(p3)
    np.testing.assert_allclose(uv2, uv)
    np.testing.assert_allclose(x2, x)


def test_barycentric_kernel_matches_numpy_twin(synth):
    lat = synth.lattice
    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.16, 0.16, (500, 2))
    from scipy.spatial import cKDTree

    tree = cKDTree(lat.positions[lat.triangles].mean(axis=1))
    _, cand = tree.query(pts, k=8)
    tri = lat.triangles.astype(np.int64)
    b1, w1 = barycentric_pick(pts, cand, tri, lat.positions)
    b2, w2 = T.barycentric_pick_np(pts, cand, tri, lat.positions)
    np.testing.assert_array_equal(b1, b2)
    np.testing.assert_allclose(w1, w2, rtol=0, atol=1e-12)
    # inside points reproduce themselves from their triangle's corners
    inside = np.hypot(*pts.T) < 0.12
    rec = (lat.positions[lat.triangles[b1]] * w1[:, :, None]).sum(axis=1)
    np.testing.assert_allclose(rec[inside], pts[inside], atol=1e-12)


def test_resample_outline_is_ccw_and_even():
    th = np.linspace(0, 2 * np.pi, 97, endpoint=False)[::-1]  # clockwise input
    p = np.c_[np.cos(th), np.sin(th)]
    q = resample_outline(p, 64)
    assert _area(q) > 0
    seg = np.hypot(*np.diff(np.vstack([q, q[:1]]), axis=0).T)
    assert seg.max() / seg.min() < 1.05


# ---------------------------------------------------------------- varying mode


def test_every_section_closed_oriented_manifold(varying, synth):
    assert len(varying.meshes) == len(synth.states)
    for m in varying.meshes:
        _check_closed(m)


def test_normals_outward_and_labels_consistent(varying):
    m = varying.meshes[-1]
    L = SPEC.length
    nrm = np.linalg.norm(m.normals, axis=1)
    np.testing.assert_allclose(nrm, 1.0, atol=1e-5)
    # one label per vertex: every corner of a face carries the face's label
    assert np.all(m.vertex_label[m.faces] == m.face_label[:, None])
    end = m.vertex_label == END
    x = m.vertices[:, 0]
    assert np.allclose(np.abs(x[end]), 0.5 * L)
    np.testing.assert_allclose(np.abs(m.normals[end, 0]), 1.0, atol=1e-6)
    assert np.all(np.sign(m.normals[end, 0]) == np.sign(x[end]))
    side = m.vertex_label == SIDE
    uv, _ = to_plane(m.vertices[side])
    pith = np.mean(m.meta["outline"], axis=0)
    radial = np.c_[np.zeros(side.sum()), uv[:, 1] - pith[1], -(uv[:, 0] - pith[0])]
    assert np.all(np.einsum("ij,ij->i", radial, m.normals[side]) > 0), "side normals point inward"
    assert m.faces.dtype == np.int32 and m.face_label.dtype == np.uint8


def test_volume_bounded_by_uncracked_and_decreasing(varying):
    vols = np.array([m.volume() for m in varying.meshes])
    for m, v in zip(varying.meshes, vols):
        unc = _area(m.meta["outline"]) * SPEC.length
        assert np.isclose(m.meta["uncracked_volume"], unc, rtol=1e-12)
        assert v <= unc * (1 + 1e-12)
    assert np.all(np.diff(vols) < 0), vols
    assert np.isclose(vols[0], varying.meshes[0].meta["uncracked_volume"], rtol=1e-12)


def _crack_region(polyline, r=0.006):
    return m3.CrossSection.batch_hull([m3.CrossSection.circle(r, 16).translate(tuple(q)) for q in polyline])


def _rotated(polyline, pith, ang):
    c, s_ = np.cos(ang), np.sin(ang)
    rel = np.asarray(polyline, float) - pith
    return np.stack([c * rel[:, 0] - s_ * rel[:, 1], s_ * rel[:, 0] + c * rel[:, 1]], axis=1) + pith


def test_end_faces_show_the_simulated_opening(varying, synth):
    """Both end faces show every crack of the Section with its simulated opening:
    the cavity cut from each end face around each crack (rotated by the spiral
    grain to that end) is its section area within 5 %, and nothing else is cut."""
    k = len(synth.states) - 1
    m = varying.meshes[k]
    L = SPEC.length
    full = m3.CrossSection([m.meta["outline"]])
    cracks = {c.id: c for c in synth.states[k].cracks}
    assert len(m.meta["cracks"]) == len(cracks) == 5
    pith = m.meta["pith"]
    for e, xe in ((0, -0.5 * L + 1e-7), (1, 0.5 * L - 1e-7)):
        gap = full - m3.CrossSection(slice_plane(m, xe))
        total = 0.0
        for info in m.meta["cracks"]:
            cr = cracks[info["id"]]
            region = _crack_region(_rotated(cr.polyline, pith, info["end_rotation"][e]))
            a = (gap ^ region).area()
            total += a
            assert abs(a / crack_opening_area(cr) - 1) < 0.05, (e, info["id"], a / crack_opening_area(cr))
        assert np.isclose(gap.area(), total, rtol=1e-5, atol=1e-12)


def test_checks_taper_into_the_log(varying, synth):
    """Inside the log a check is a lens that narrows from the end faces: the
    cavity at the middle is at most the end faces' and some cracks close there."""
    m = varying.meshes[-1]
    L = SPEC.length
    full = m3.CrossSection([m.meta["outline"]])
    end = (full - m3.CrossSection(slice_plane(m, 0.5 * L - 1e-7))).area()
    quarter = (full - m3.CrossSection(slice_plane(m, 0.25 * L))).area()
    mid = (full - m3.CrossSection(slice_plane(m, 0.0))).area()
    assert mid < end and quarter < end


def test_crack_faces_only_where_the_simulation_has_cracks(varying, synth):
    for m, st in zip(varying.meshes, synth.states):
        is_crack = m.face_label == CRACK
        if not st.cracks:
            assert not is_crack.any()
            assert np.all(m.crack_section == -1)
            continue
        ids = set(np.unique(m.meta["face_crack"][is_crack]).tolist())
        assert ids == {c.id for c in st.cracks}
        assert np.all(m.meta["face_crack"][~is_crack] == -1)
        cen, _ = to_plane(m.vertices[m.faces[is_crack]].mean(axis=1))
        fc = m.meta["face_crack"][is_crack]
        info = {c["id"]: c for c in m.meta["cracks"]}
        for c in st.cracks:
            sel = fc == c.id
            # distance from the crack's simulated centre line (plus its spiral drift)
            seg = np.linspace(0, 1, 200)
            dense = np.stack([np.interp(seg * (len(c.polyline) - 1), np.arange(len(c.polyline)), c.polyline[:, i])
                              for i in range(2)], 1)
            d = np.min(np.linalg.norm(cen[sel][:, None, :] - dense[None], axis=2), axis=1)
            assert d.max() < info[c.id]["drift"] + 0.05 * SPEC.diameter
        # crack_section is the opening Section of the crack of each crack vertex
        opened = {c.id: c.opened_section for c in st.cracks}
        cv = m.vertex_label == CRACK
        assert np.all(m.crack_section[~cv] == -1)
        exp = np.array([opened[i] for i in m.meta["crack_id"][cv]])
        np.testing.assert_array_equal(m.crack_section[cv], exp)


def test_attributes_and_uvs(varying, synth):
    lat = synth.lattice
    m = varying.meshes[-1]
    for a in (m.radius_norm, m.ring_phase, m.heartwood):
        assert a.dtype == np.float32 and np.all(np.isfinite(a))
    assert m.radius_norm.min() >= 0 and m.radius_norm.max() <= 1.0 + 1e-6
    assert m.ring_phase.min() >= 0 and m.ring_phase.max() < 1.0
    side = m.vertex_label == SIDE
    assert m.radius_norm[side].min() > 0.97  # the side is the bark
    assert np.all(m.heartwood[side] == 0)
    # the end-face vertex at the pith is heartwood with radius ~0
    end = m.vertex_label == END
    i = np.argmin(m.radius_norm + np.where(end, 0, 9))
    assert m.radius_norm[i] < 0.02 and m.heartwood[i] == 1.0
    # heartwood matches the lattice's heartwood radius
    hf = lat.radius_norm[lat.heartwood].max()
    inner = end & (m.radius_norm < 0.9 * hf)
    outer = end & (m.radius_norm > 1.1 * hf)
    assert np.all(m.heartwood[inner] > 0.99) and np.all(m.heartwood[outer] < 0.01)
    # raw UVs: cylindrical around the side, along-length in metres; planar ends in 0..1
    raw = m.meta["uv_raw"]
    assert raw[side, 0].min() >= 0 and raw[side, 0].max() <= 1.0 + 1e-6
    np.testing.assert_allclose(raw[side, 1], m.vertices[side, 0] + 0.5 * SPEC.length, atol=1e-6)
    assert raw[end].min() > 0 and raw[end].max() < 1
    assert m.uv.min() > 0 and m.uv.max() < 1  # the atlas


def test_resolution_independent_of_lattice(synth):
    low = build_section_mesh(synth, len(synth.states) - 1, SPEC.replace(segments=64, crack_detail=8))
    high = build_section_mesh(synth, len(synth.states) - 1, SPEC.replace(segments=1024, crack_detail=128))
    assert high.n_triangles > 4 * low.n_triangles
    _check_closed(low)
    _check_closed(high)
    # same crack cut at either resolution: the crack volume removed agrees
    vl = low.meta["uncracked_volume"] - low.volume()
    vh = high.meta["uncracked_volume"] - high.volume()
    assert np.isclose(vl, vh, rtol=0.15)


def test_deterministic_and_seeded(synth):
    a = build_section_mesh(synth, 6, SPEC)
    b = build_section_mesh(synth, 6, SPEC)
    assert a.vertices.tobytes() == b.vertices.tobytes() and a.faces.tobytes() == b.faces.tobytes()
    assert a.normals.tobytes() == b.normals.tobytes() and a.uv.tobytes() == b.uv.tobytes()
    c = build_section_mesh(synth, 6, SPEC.replace(seed=4))  # same cracks, another seed
    xa = [i["lobe_extent"] for i in a.meta["cracks"]]
    xc = [i["lobe_extent"] for i in c.meta["cracks"]]
    assert xa != xc
    # two cracks never share a lengthwise shape
    shapes = {(round(i["lobe_extent"][0], 9), round(i["lobe_extent"][1], 9)) for i in a.meta["cracks"]}
    assert len(shapes) == len(a.meta["cracks"])


def test_independent_of_manifold3d_output_order(synth, monkeypatch):
    """manifold3d may emit the same mesh with vertices and triangles permuted from
    run to run, with the interpolated properties of new vertices differing in the
    last bits (its booleans are parallel); the mesh woodgen builds from it, and so
    the bytes it writes, must not change. Permute a real boolean's output (vertex
    order, triangle order, each triangle's starting corner, merge pairs), perturb
    its properties by 1e-17 and compare."""
    import woodgen.mesh.builder as wm

    seen = []
    real_split = wm._split_vertices
    monkeypatch.setattr(wm, "_split_vertices", lambda *a: seen.append(a) or real_split(*a))
    build_section_mesh(synth, 6, SPEC)
    vp, tv, fl, fc, mfrom, mto = seen[-1]
    assert (fl == CRACK).any() and len(mfrom) > 0
    ref = real_split(vp, tv, fl, fc, mfrom, mto)
    rng = np.random.default_rng(7)
    for _ in range(3):
        perm = rng.permutation(len(vp))  # new vertex q is old vertex perm[q]
        inv = np.argsort(perm)
        fperm = rng.permutation(len(tv))
        t2 = inv[tv][fperm]
        shift = rng.integers(0, 3, len(t2))
        t2 = np.stack([t2[np.arange(len(t2)), (shift + q) % 3] for q in range(3)], axis=1)
        mperm = rng.permutation(len(mfrom))
        vq = vp[perm].copy()
        vq[:, 3:] += rng.choice([-1, 0, 1], vq[:, 3:].shape) * 1e-17  # interpolation noise
        got = real_split(vq, t2, fl[fperm], fc[fperm], inv[mfrom][mperm], inv[mto][mperm])
        for a, b in zip(ref, got):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_bad_input(synth):
    with pytest.raises(WoodgenError):
        build_section_mesh(synth, 99, SPEC)
    with pytest.raises(WoodgenError):
        build_meshes(synth, SPEC, "wobbly")
    with pytest.raises(WoodgenError):
        build_meshes(synth, SPEC, sections=[0, 42])


# ---------------------------------------------------------------- stable mode


def test_stable_topology(stable, varying, synth):
    assert stable.stable and not varying.stable
    f0 = stable.meshes[0].faces
    for m in stable.meshes:
        assert m.faces is f0 or np.array_equal(m.faces, f0)
        assert len(m.vertices) == len(stable.meshes[0].vertices)
        np.testing.assert_array_equal(m.vertex_label, stable.meshes[0].vertex_label)
        tm = m.to_trimesh(welded=True)
        assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0
        assert np.all(np.isfinite(m.vertices))
    # the last Section is exactly the varying mode's mesh
    np.testing.assert_array_equal(stable.meshes[-1].vertices, varying.meshes[-1].vertices)
    np.testing.assert_array_equal(stable.meshes[-1].faces, varying.meshes[-1].faces)


def test_stable_section0_is_uncracked(stable, varying, synth):
    m0 = stable.meshes[0]
    assert (m0.face_label == CRACK).sum() > 0  # the topology holds every crack
    lat = synth.lattice
    green = _area(synth.states[0].positions[lat.boundary]) * SPEC.length
    # zero-width cracks: the volume is the uncracked extrusion (the only deficit
    # is the outline's resampling chord error, ~1e-4, the same as varying mode's)
    assert abs(m0.volume() / green - 1) < 3e-4
    removed_final = varying.meshes[-1].meta["uncracked_volume"] - varying.meshes[-1].volume()
    assert removed_final > 0
    assert abs(m0.volume() - varying.meshes[0].volume()) < 0.005 * removed_final
    # volumes follow the varying mode's Section by Section (the same cracks,
    # opened by the same amounts)
    vs = np.array([m.volume() for m in stable.meshes])
    vv = np.array([m.volume() for m in varying.meshes])
    np.testing.assert_allclose(vs, vv, rtol=1e-5)
    assert np.all(np.diff(vs) < 0)


def test_stable_vertex_identity_is_continuous(stable):
    # vertices move by at most the shrinkage plus the crack width between Sections
    for a, b in zip(stable.meshes[:-1], stable.meshes[1:]):
        d = np.linalg.norm(b.vertices - a.vertices, axis=1)
        assert d.max() < 0.01


# ---------------------------------------------------------------- the real simulation


@pytest.mark.slow
def test_real_simulation_meshes(real):
    spec, res, seq = real
    unc = []
    for m, st in zip(seq.meshes, res.states):
        _check_closed(m)
        u = m.meta["uncracked_volume"]
        unc.append(u)
        assert m.volume() <= u * (1 + 1e-12)
        visible = {c.id for c in st.cracks if len(c.width) and c.width.max() >= MIN_VISIBLE_WIDTH}
        cut = {c["id"] for c in m.meta["cracks"]}
        assert cut <= {c.id for c in st.cracks}
        assert cut >= visible - {c.id for c in st.cracks if len(c.polyline) < 2 and not len(c.springs)}
        has = set(np.unique(m.meta["face_crack"][m.face_label == CRACK]).tolist())
        assert has <= cut
    # constant climate (no seasonal swelling): the log only dries, so it only loses volume
    vols = np.array([m.volume() for m in seq.meshes])
    assert np.all(np.diff(vols) < 0), vols
    assert not (seq.meshes[0].face_label == CRACK).any()
    assert any((m.face_label == CRACK).any() for m in seq.meshes[1:])


def test_real_simulation_stable(real):
    spec, res, seq = real
    st = build_meshes(res, spec, "stable")
    for m in st.meshes:
        tm = m.to_trimesh(welded=True)
        assert tm.is_watertight and tm.is_winding_consistent
    green = _area(res.states[0].positions[res.lattice.boundary]) * spec.length
    assert abs(st.meshes[0].volume() / green - 1) < 1e-3
    np.testing.assert_array_equal(st.meshes[-1].vertices, seq.meshes[-1].vertices)


def test_interior_and_lone_spring_cracks():
    """A crack inside the wood (closed at both ends: a lens-shaped cavity) and a
    lone broken spring (docs/method.md, step 8, case 1) are cut as closed cavities with
    the simulated opening area at their widest point."""
    from woodgen.simulation.states import Crack

    spec = Spec(nodes=3000, sections=1, seed=5, **CYLINDER)
    res = synthetic_result(spec, n_cracks=0)
    lat = res.lattice
    st = res.states[-1]
    pos = st.positions
    line = np.array([[0.02, 0.01], [0.035, 0.012], [0.05, 0.016]])
    inner = Crack(id=7, kind="ring_shake", springs=np.zeros(0, np.int32), polyline=line,
                  width=np.array([0.4e-3, 0.8e-3, 0.3e-3]), length=0.03, depth=0.1,
                  opened_section=1, reaches_surface=False)
    # a lone spring well inside: the one nearest (-0.05, -0.03)
    mid = 0.5 * (pos[lat.springs[:, 0]] + pos[lat.springs[:, 1]])
    sp = int(np.argmin(np.hypot(*(mid - [-0.05, -0.03]).T)))
    lone = Crack(id=9, kind="radial_check", springs=np.array([sp], np.int32), polyline=mid[sp][None],
                 width=np.array([0.5e-3]), length=0.0, depth=0.1, opened_section=1, reaches_surface=False)
    st.cracks = [inner, lone]
    m = build_section_mesh(res, 1, spec)
    _check_closed(m)
    assert {c["id"] for c in m.meta["cracks"]} == {7, 9}
    assert set(np.unique(m.meta["face_crack"][m.face_label == CRACK]).tolist()) == {7, 9}
    info = {c["id"]: c for c in m.meta["cracks"]}
    # interior: the cavity is a hole in the slice at its widest point
    polys = slice_plane(m, info[7]["x_widest"])
    holes = [p for p in polys if _area(p) < 0]
    assert len(holes) >= 1
    hole = [p for p in holes if np.hypot(*(p.mean(axis=0) - line[1])) < 0.02]
    assert len(hole) == 1
    assert abs(-_area(hole[0]) / crack_opening_area(inner) - 1) < 0.03
    # the lone spring is a 4-point lens: a cavity of about width x cell length / 2
    polys = slice_plane(m, info[9]["x_widest"])
    hole = [p for p in polys if _area(p) < 0 and np.hypot(*(p.mean(axis=0) - mid[sp])) < 0.01]
    assert len(hole) == 1
    cell = max(lat.rest_length[sp], 0.5 * lat.meta["spacing"])
    assert 0.3 < -_area(hole[0]) / (0.5e-3 * cell) < 1.2
    # a crack narrower than the visibility threshold is not cut
    st.cracks = [Crack(id=3, kind="radial_check", springs=np.zeros(0, np.int32), polyline=line,
                       width=np.full(3, 0.5 * MIN_VISIBLE_WIDTH), length=0.03, depth=0.1,
                       opened_section=1, reaches_surface=False)]
    m2 = build_section_mesh(res, 1, spec)
    assert not (m2.face_label == CRACK).any()


def test_stable_subset_of_sections(synth, stable):
    sub = build_meshes(synth, SPEC, "stable", sections=[0, 6])
    assert [m.section for m in sub.meshes] == [0, 6]
    np.testing.assert_array_equal(sub.meshes[0].vertices, stable.meshes[0].vertices)
    np.testing.assert_array_equal(sub.meshes[1].vertices, stable.meshes[6].vertices)
    np.testing.assert_allclose(sub.times, [0.0, SPEC.years])


def test_real_simulation_slice_areas(real):
    """Each of the largest simulated cracks, cut alone, removes its simulated
    opening area from the slice through its widest point."""
    spec, res, seq = real
    k = len(res.states) - 1
    big = sorted((c for c in res.states[k].cracks if len(c.polyline) >= 2),
                 key=crack_opening_area, reverse=True)[:6]
    assert big and crack_opening_area(big[0]) > 1e-7
    for c in big:
        m = build_section_mesh(res, k, spec, stable_cracks=[c])
        info = m.meta["cracks"][0]
        cut = _area(m.meta["outline"]) - sum(_area(p) for p in slice_plane(m, info["x_widest"]))
        assert abs(cut / crack_opening_area(c) - 1) < 0.03, (c.id, cut, crack_opening_area(c))


@pytest.mark.slow
def test_same_bytes_on_one_or_all_cores(tmp_path):
    """manifold3d and numba run threaded: the mesh must not depend on how many
    cores they get (here: one core pinned with taskset vs all)."""
    import shutil
    import subprocess
    import sys

    if shutil.which("taskset") is None:
        pytest.skip("taskset not available")
    code = (
        "import hashlib, sys, numpy as np\n"
        f"sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})\n"
        "from synthetic_simulation import synthetic_result\n"
        "from woodgen import Spec\n"
        "from woodgen.mesh import build_meshes\n"
        "spec = Spec(nodes=2000, sections=2, seed=8)\n"
        "res = synthetic_result(spec, n_cracks=6)\n"
        "h = hashlib.sha256()\n"
        "for topo in ('varying', 'stable'):\n"
        "    for m in build_meshes(res, spec, topo).meshes:\n"
        "        for a in (m.vertices, m.faces, m.normals, m.uv, m.radius_norm, m.crack_section):\n"
        "            h.update(np.ascontiguousarray(a).tobytes())\n"
        "print(h.hexdigest())\n")
    one = subprocess.run(["taskset", "-c", "0", sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    allc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert one.strip() and one == allc


def test_varying_mode_cracks_keep_their_place(varying):
    """A crack keeps its lengthwise shape from Section to Section (seeded by its
    id), following its depth (which the shrinkage scales) rather than jumping."""
    seen = {}
    for m in varying.meshes:
        for c in m.meta["cracks"]:
            if c["id"] in seen:
                prev = seen[c["id"]]
                assert c["end_check"] == prev["end_check"]
                assert abs(c["x_widest"] - prev["x_widest"]) < 0.15 * SPEC.length
                assert c["x_extent"][1] - c["x_extent"][0] >= 0.95 * (prev["x_extent"][1] - prev["x_extent"][0])
            seen[c["id"]] = c
    assert seen


# ---------------------------------------------------------------- end grain


def _angles(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]

    def ang(p, q, r):
        u, w = q - p, r - p
        cos = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))

    return np.stack([ang(a, b, c), ang(b, c, a), ang(c, a, b)], axis=1)


@pytest.mark.parametrize("which", ["synthetic", "real"])
def test_end_grain_triangles_have_quality(which, varying, real):
    """Each end face is a quality triangulation (not the boolean's slivers): at
    least 90 % of its triangles have every angle >= 15 degrees, with no triangle
    flipped or degenerate, it covers exactly the end face's area that the slice
    gives, and the pith is a vertex of it."""
    meshes = varying.meshes if which == "synthetic" else real[2].meshes
    L = SPEC.length if which == "synthetic" else real[0].length
    from woodgen.mesh.knot_faces import end_faces

    for m in (meshes[0], meshes[-1]):
        end = end_faces(m)  # END, and KNOT where a knot crosses the end face
        A = _angles(m.vertices, m.faces[end])
        good = float(np.mean(A.min(axis=1) >= 15.0))
        assert good >= 0.9, (m.section, good)
        v = m.vertices
        for sgn in (-1.0, 1.0):
            f = m.faces[end & (np.sign(v[m.faces[:, 0], 0]) == sgn)]
            p, _ = to_plane(v)
            a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
            cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
            assert np.all(sgn * cross > 0), "end-grain triangle flipped or degenerate"
            sl = slice_plane(m, sgn * (0.5 * L - 1e-9))
            area = sum(_area(q) for q in sl)
            assert np.isclose(0.5 * abs(cross).sum(), area, rtol=1e-6)
        rn = np.where(m.vertex_label == END, m.radius_norm, 9)
        assert rn.min() < 0.02  # a vertex at the pith
