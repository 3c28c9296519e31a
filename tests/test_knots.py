"""Knots (woodgen.simulation.knots): the branch field, knotwood in the lattice,
checks starting at knots, the KNOT faces on the side, export and errors."""

from __future__ import annotations

import dataclasses
import numpy as np
import pytest
from scipy.spatial import cKDTree

from woodgen.errors import SpecError, WoodgenError
from woodgen.mesh.builder import build_meshes
from woodgen.mesh.labels import KNOT, SIDE
from woodgen.simulation.growth import growth_field, growth_params
from woodgen.simulation.knots import SECTION_Z, knot_field, knot_params
from woodgen.simulation.lattice import build_lattice
from woodgen.simulation.run import simulate
from woodgen.spec import Spec
from woodgen.species import load_knots, species_keys

WHORLED = [k for k in species_keys() if load_knots(k)["arrangement"] == "whorl"]
SCATTERED = [k for k in species_keys() if load_knots(k)["arrangement"] == "scattered"]


def _rings(species="hinoki", diameter=0.3, seed=0):
    spec = Spec(species=species, diameter=diameter, seed=seed)
    sp = spec.resolved_species()
    return growth_field(growth_params(sp, spec), diameter, seed)


# --- the knot field ---------------------------------------------------------------

def test_the_species_split_into_whorled_and_scattered():
    assert "norway_spruce" in WHORLED and "scots_pine" in WHORLED
    assert "white_oak" in SCATTERED


@pytest.mark.parametrize("seed", [0, 7])
@pytest.mark.parametrize("species", WHORLED)
def test_whorls_are_a_years_height_growth_apart(species, seed):
    k = load_knots(species)
    gf = _rings(species, seed=seed)
    kf = knot_field(knot_params(species), gf.ring_radii, 20.0, seed)
    w = kf.whorl
    zs = np.array([kf.z0[w == i][0] for i in np.unique(w[w >= 0])])
    gaps = np.diff(zs)
    # spacing drawn within +-20 % of the species' figure: the mean of ~40 within 8 %
    assert len(gaps) > 20
    assert abs(gaps.mean() / k["whorl_spacing"] - 1.0) < 0.08, (gaps.mean(), k["whorl_spacing"])
    assert gaps.min() >= 0.8 * k["whorl_spacing"] - 1e-12 and gaps.max() <= 1.2 * k["whorl_spacing"] + 1e-12
    per = np.bincount(w[w >= 0])
    # Poisson (at least one) around the species' figure: the mean of ~40 whorls within 3 sigma
    lam = k["branches_per_whorl"]
    assert abs(per.mean() - lam) < 3.0 * np.sqrt(lam / len(per)) + 0.05, (per.mean(), lam)
    # a whorl's branches spread round the stem: the largest gap between azimuths is
    # far below a full turn
    for i in np.unique(w[w >= 0])[:10]:
        az = np.sort(kf.azimuth[w == i])
        if len(az) >= 3:
            gaps_az = np.diff(np.concatenate([az, az[:1] + 2 * np.pi]))
            assert gaps_az.max() < 1.6 * np.pi


@pytest.mark.parametrize("species", SCATTERED + ["norway_spruce"])
def test_scattered_branches_have_the_species_density(species):
    k = load_knots(species)
    gf = _rings(species)
    counts, spans = [], []
    for seed in range(6):
        kf = knot_field(knot_params(species), gf.ring_radii, 20.0, seed)
        counts.append(int((kf.whorl < 0).sum()))
        spans.append(20.0 + 2 * 0.1 * gf.R + gf.R / np.tan(k["insertion_angle"]) + 2 * k["diameter"])
    expect = k["scattered_per_m"] * np.sum(spans)
    assert abs(sum(counts) - expect) < 4.0 * np.sqrt(max(expect, 1.0)), (sum(counts), expect)


@pytest.mark.parametrize("species", ["norway_spruce", "white_oak", "hinoki"])
def test_knots_are_cones_sound_then_dead_then_overgrown(species):
    gf = _rings(species)
    kf = knot_field(knot_params(species), gf.ring_radii, 2.0, 3)
    assert len(kf) > 0
    assert np.all(kf.death > 0) and np.all(kf.occlusion > kf.death)
    for b in range(min(len(kf), 6)):
        a, z0, phi = kf.angle[b], kf.z0[b], kf.azimuth[b]
        s = np.linspace(0.05, 0.98, 12) * min(kf.occlusion_r[b], gf.R)
        # points on the axis lie in the knot; the radius grows, then stays
        k, dead, along = kf.locate(s, np.full_like(s, phi), z0 + s / np.tan(a))
        assert np.all((k == b) | (k >= 0)), k
        own = k == b
        assert own.mean() > 0.8
        np.testing.assert_array_equal(dead[own], along[own] >= kf.death_r[b])
        rad = kf.knot_radius(np.full(len(s), b), s)
        assert np.all(np.diff(rad) >= -1e-15)
        # beyond the knot's radius across the axis: clear wood (or another knot)
        off = kf.locate(s[-1:], np.array([phi + 3.0 * kf.diameter[b] / s[-1]]),
                        np.array([z0 + s[-1] / np.tan(a)]))[0]
        assert off[0] != b


# --- knotwood in the lattice ------------------------------------------------------

def _one_knot(spec, dead=False, size=2.0):
    """The spec's knot field with one branch whose axis crosses the simulated
    section half-way to the bark, at a seeded azimuth."""
    sp = spec.resolved_species()
    gf = growth_field(growth_params(sp, spec), spec.diameter, spec.seed)
    p = knot_params(spec.species, spec)
    kf = knot_field(p, gf.ring_radii, spec.length, spec.seed)
    rng = np.random.default_rng(spec.seed + 99)
    n = gf.n_rings
    frac = rng.uniform(0.45, 0.75)
    return dataclasses.replace(
        kf, z0=np.array([SECTION_Z - frac * gf.R / np.tan(p.insertion_angle)]),
        azimuth=np.array([rng.uniform(0, 2 * np.pi)]), diameter=np.array([p.diameter * size]),
        angle=np.array([p.insertion_angle]), death=np.array([0.35 * n if dead else 0.6 * n]),
        occlusion=np.array([3.0 * n]), whorl=np.array([0], np.int32))


def _lattice(spec, kf):
    sp = spec.resolved_species()
    return build_lattice(sp, spec.diameter, spec.nodes, spec.seed, spec.ring_boundary_strength,
                         growth_params(sp, spec), kf, spec.length)


@pytest.mark.parametrize("dead", [False, True])
@pytest.mark.parametrize("species,seed", [("hinoki", 1), ("norway_spruce", 2), ("white_oak", 3)])
def test_the_knots_region_carries_knotwood(species, seed, dead):
    spec = Spec(species=species, nodes=2000, seed=seed)
    sp = spec.resolved_species()
    kf = _one_knot(spec, dead)
    lat, clear = _lattice(spec, kf), _lattice(spec, None)
    np.testing.assert_array_equal(lat.positions, clear.positions)  # the knot moves no node
    kind = lat.knot_spring
    assert (lat.knot >= 0).sum() >= 8
    assert (kind == 1).sum() >= 8 and ((kind == 2) | (kind == 3)).sum() >= 8
    # dead knots have a dead (encased) part: its boundary springs are the weak ones
    assert ((kind == 3).any()) == bool(lat.knot_dead.any())
    same = kind == 0
    for name in ("stiffness", "break_strain", "shrink_scale", "toughness"):
        np.testing.assert_array_equal(getattr(lat, name)[same], getattr(clear, name)[same])
    ins = kind == 1
    radial = ins & (lat.cos2_theta > 0.8)
    tang = ins & (lat.cos2_theta < 0.2)
    assert radial.sum() >= 2 and tang.sum() >= 2
    # along the branch (the section's radial direction) knotwood barely shrinks and is stiff
    eps = lambda L, m: (sp.shrinkage_radial * L.cos2_theta[m] + sp.shrinkage_tangential * (1 - L.cos2_theta[m])) \
        * L.shrink_scale[m]  # noqa: E731
    # (the steeper the branch, the more of the section's radial direction runs across its grain)
    sa2 = np.sin(kf.angle[0]) ** 2
    assert eps(lat, radial).mean() < (1.0 - 0.4 * sa2) * eps(clear, radial).mean()
    # stiffer and stronger (break force = k * break strain): by far for a near-horizontal
    # branch (spruce, 65 degrees: sin^2 0.82), less for a steep one (oak, 50 degrees: 0.59)
    gain = 3.0 if sa2 > 0.8 else 1.3
    assert lat.stiffness[radial].mean() > gain * clear.stiffness[radial].mean()
    assert (lat.stiffness * lat.break_strain)[radial].mean() > gain * (clear.stiffness * clear.break_strain)[radial].mean()
    # across the branch it shrinks less than the stem's tangential wood
    assert eps(lat, tang).mean() < eps(clear, tang).mean()
    # boundary springs: weaker, dead ones far weaker
    for k, f in ((2, 0.7), (3, 0.05)):
        m = kind == k
        if m.any():
            np.testing.assert_allclose(lat.break_strain[m], f * clear.break_strain[m], rtol=1e-12)


def first_check_shares(seeds=range(5), species="hinoki") -> np.ndarray:
    """Per seed, of the first cracking Section's broken springs in a
    section with one knot (:func:`_one_knot`): (the share within one knot
    diameter of the knot, the same share in the same lattice without knotwood,
    that area's share of the section)."""
    out = []
    for seed in seeds:
        # debarked: the bare side checks within the first months (in bark no check yet)
        spec = Spec(species=species, nodes=2000, years=0.25, sections=3, seed=seed, bark="off")
        kf = _one_knot(spec)
        lat = _lattice(spec, kf)
        tree = cKDTree(lat.positions[lat.knot >= 0])
        d = float(kf.diameter[0])
        near_node = tree.query(lat.positions)[0] <= d
        chance = lat.node_area[near_node].sum() / lat.node_area.sum()
        shares = []
        for L in (lat, _lattice(spec, None)):
            res = simulate(spec, lattice=L, classify=False)
            first = next((np.flatnonzero(np.asarray(st.broken)) for st in res.states[1:]
                          if np.asarray(st.broken).any()), None)
            assert first is not None, "no check in the run"
            shares.append(float((tree.query(L.spring_midpoints()[first])[0] <= d).mean()))
        out.append((shares[0], shares[1], chance))
    return np.array(out)


@pytest.fixture(scope="module", params=["hinoki", "norway_spruce"])
def first_checks(request):
    return first_check_shares(range(5), request.param)


def test_first_checks_start_at_knots_more_often_than_by_chance(first_checks):
    with_knot, without, chance = first_checks.T
    # the area within a knot diameter of the knot is ~10 % of the section; the
    # first checks of a section with a knot fall there at least twice as often,
    # and more often than in the same lattice without knotwood
    # (measured, 5 seeds: hinoki 0.39 against 0.10, spruce 0.40 against 0.17; 10
    # hinoki seeds 0.63 against 0.10, the lattice without knotwood 0.02)
    assert 0.03 < chance.mean() < 0.25
    assert with_knot.mean() > 1.8 * chance.mean(), first_checks
    assert with_knot.mean() > without.mean() + 0.1, first_checks
    assert (with_knot > chance).sum() >= 3, first_checks


def crack_paths_round_a_knot(species, seeds=range(3), years=0.5):
    """Over ``seeds``, the last Section's broken springs in a section with one knot
    (:func:`_one_knot`) and in the same lattice without knotwood (the knot moves
    no node, so the springs are the same): per lattice (knotted, clear), the
    share of the broken springs inside the knot's region over that region's
    share of all springs (1: as likely as anywhere), and the cracks' mean angle
    to the radial direction (degrees; a broken spring at theta to the radial
    direction is a crack at 90 - theta to it) at the broken springs within one
    knot diameter of the knot (outside it) and more than three diameters away."""
    inside = {0: [], 1: []}
    near = {0: [], 1: []}
    far = {0: [], 1: []}
    share = []
    for seed in seeds:
        # debarked: in bark the first half year opens too few checks to measure paths
        spec = Spec(species=species, nodes=2000, years=years, sections=3, seed=seed, bark="off")
        kf = _one_knot(spec)
        lat = _lattice(spec, kf)
        region = lat.knot_spring == 1
        dist = cKDTree(lat.positions[lat.knot >= 0]).query(lat.spring_midpoints())[0]
        d = float(kf.diameter[0])
        is_near = (dist <= d) & ~region
        is_far = dist > 3.0 * d
        share.append(region.mean())
        for k, L in enumerate((lat, _lattice(spec, None))):
            br = np.asarray(simulate(spec, lattice=L, classify=False).states[-1].broken, bool)
            ang = np.degrees(np.arcsin(np.sqrt(np.clip(L.cos2_theta, 0.0, 1.0))))
            inside[k].append((br & region).sum() / max(br.sum(), 1))
            near[k] += ang[br & is_near].tolist()
            far[k] += ang[br & is_far].tolist()
    share = float(np.mean(share))
    return {k: {"inside": float(np.mean(inside[k])) / share, "near": np.array(near[k]),
                "far": np.array(far[k])} for k in (0, 1)}


@pytest.fixture(scope="module", params=["hinoki", "norway_spruce", "white_oak"])
def crack_paths(request):
    return request.param, crack_paths_round_a_knot(request.param)


def test_checks_run_round_knots_not_through_them(crack_paths):
    """Knotwood is strong along the branch and its boundary weak, so checks
    deflect round a knot: near it they run further off the radial direction
    than far from it and than in the same lattice without knotwood, and they
    cross the knot far less often than its area share."""
    species, r = crack_paths
    knot, clear = r[0], r[1]
    # measured (0.5 years, 2,000 nodes, seeds 0-2 and 3-5): the broken springs in the
    # knot's region over its share 0.00-0.05 (chance: 1; without knotwood 0.00-0.84);
    # the cracks' angle to the radial direction within a knot diameter of the knot
    # 28-38 degrees (hinoki, spruce, Scots pine; oak 28-33), far from it 11-13 (oak
    # 18-23), and 7-22 in that place without knotwood (oak 19-21)
    assert knot["inside"] < 0.2, knot["inside"]
    assert len(knot["near"]) >= 20 and len(knot["far"]) >= 20
    assert knot["near"].mean() > knot["far"].mean() + 6.0, (knot["near"].mean(), knot["far"].mean())
    if len(clear["near"]) >= 5:
        assert knot["near"].mean() > clear["near"].mean() + 5.0, (knot["near"].mean(), clear["near"].mean())
    # far from the knot the cracks are the clear lattice's
    assert abs(knot["far"].mean() - clear["far"].mean()) < 5.0


# --- the mesh ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def knotty_run():
    # debarked: the knots' ovals on the bare side (under the default log's bark they are covered)
    spec = Spec(species="norway_spruce", nodes=2000, years=0.5, sections=2, seed=0, knot_density=1.5,
                texture_size=128, segments=128, crack_detail=16, bark="off")
    return spec, simulate(spec)


@pytest.fixture(scope="module")
def meshes(knotty_run):
    spec, res = knotty_run
    return {t: build_meshes(res, spec, topology=t) for t in ("stable", "varying")}


def _side_angle_z(mesh, lattice):
    from woodgen.appearance.knots import _side_angles

    raw = np.asarray(mesh.meta["uv_raw"], float)
    u_tab, phi_tab = _side_angles(mesh, lattice)
    from woodgen.mesh.stubs import stub_faces

    # the knots' ovals on the side (the branch stubs, tests/test_stubs.py, have their own island)
    f = mesh.faces[(mesh.face_label == KNOT) & ~stub_faces(mesh)]
    u = raw[f, 0]
    # a face across the seam: its u wraps
    u = np.where(u.max(1, keepdims=True) - u > 0.5, u + 1.0, u).mean(1) % 1.0
    return np.interp(u, u_tab, phi_tab), raw[f, 1].mean(1)


@pytest.mark.parametrize("topology", ["stable", "varying"])
def test_knot_faces_are_closed_and_sit_on_the_ovals(knotty_run, meshes, topology):
    spec, res = knotty_run
    seq = meshes[topology]
    ovals = [o for o in res.lattice.knots.surface_ovals()
             if o["half_z"] < o["z"] < spec.length - o["half_z"]]
    assert len(ovals) >= 4
    R = res.lattice.outer_radius
    for m in seq.meshes:
        assert m.to_trimesh(welded=True).is_watertight, (topology, m.section)
        nk = int((m.face_label == KNOT).sum())
        assert nk > 0
        # every corner carries its face's label; a knot's corners are copies of side
        # vertices (the same welded point)
        assert np.all(m.vertex_label[m.faces] == m.face_label[:, None])
        kv = np.unique(m.faces[m.face_label == KNOT])
        assert np.all(m.vertex_label[kv] == KNOT)
        phi, z = _side_angle_z(m, res.lattice)
        e = np.full(len(z), np.inf)
        for o in ovals + res.lattice.knots.surface_ovals():
            d = (np.mod(phi - o["phi"] + np.pi, 2 * np.pi) - np.pi) * R
            e = np.minimum(e, (d / o["half_t"]) ** 2 + ((z - o["z"]) / o["half_z"]) ** 2)
        assert np.all(e < 1.15), e.max()  # the outline shrinks a little; centroids stay in
        # every oval on the log has knot faces near its centre
        for o in ovals:
            d = (np.mod(phi - o["phi"] + np.pi, 2 * np.pi) - np.pi) * R
            assert np.any((d / o["half_t"]) ** 2 + ((z - o["z"]) / o["half_z"]) ** 2 < 0.5), o


def test_knots_off_leaves_no_knot_faces(knotty_run):
    spec, _ = knotty_run
    off = spec.replace(knots="off")
    res = simulate(off.replace(sections=1))
    assert len(res.lattice.knots) == 0 and not (res.lattice.knot >= 0).any()
    m = build_meshes(res, off.replace(sections=1), topology="stable").meshes[-1]
    assert not (m.face_label == KNOT).any()


# --- KNOT on the end faces -----------------------------------------------------------

#: (species, seed, knot density) whose knots cross the simulated section (found by
#: locating a 0.3 m section's points: 3-12 % of it knotwood)
END_KNOT_CASES = [("norway_spruce", 7, 2.0), ("white_oak", 8, 3.0), ("scots_pine", 6, 2.0), ("hinoki", 2, 2.0)]


@pytest.fixture(scope="module", params=END_KNOT_CASES, ids=[c[0] for c in END_KNOT_CASES])
def end_knot_run(request):
    species, seed, density = request.param
    spec = Spec(species=species, nodes=2000, years=0.5, sections=2, seed=seed, knot_density=density,
                texture_size=64, segments=128, crack_detail=16, branch_stubs="off",
                taper=0.0, ovality=1.0, sweep=0.0)  # a straight log: its points are the section's
    res = simulate(spec)
    return spec, res, {t: build_meshes(res, spec, topology=t) for t in ("stable", "varying")}


@pytest.mark.parametrize("topology", ["stable", "varying"])
def test_end_faces_label_their_knots(end_knot_run, topology):
    from woodgen.mesh.knot_faces import end_faces, end_knot_faces
    from woodgen.mesh.labels import END
    from woodgen.mesh.lod import is_closed
    from woodgen.mesh.geometry import to_plane

    spec, res, meshes = end_knot_run
    lat = res.lattice
    for m in meshes[topology].meshes:
        assert is_closed(m)
        assert np.all(m.vertex_label[m.faces] == m.face_label[:, None])
        ek = end_knot_faces(m)
        assert ek.sum() >= 2
        ends = end_faces(m)
        p, x = to_plane(m.vertices)
        r, phi = lat.growth.from_xy(p[m.faces].mean(1))
        inside = lat.knots.locate(r, phi, SECTION_Z)[0] >= 0
        # the end faces' knot triangles lie in knots; END ones in a knot only where
        # they touch the rim or a crack (they keep the side's and walls' END copies)
        w = np.asarray(m.meta["weld"])
        touches = np.zeros(int(w.max()) + 1, bool)
        touches[w[m.faces[~ends]].ravel()] = True
        rim = touches[w[m.faces]].any(1)
        assert inside[ek].mean() > 0.7, inside[ek].mean()
        end_only = (m.face_label == END) & ~rim
        # (the stable topology's labels are its last Section's: earlier points moved)
        assert (inside & end_only).sum() <= 0.1 * ek.sum() + 1, ((inside & end_only).sum(), ek.sum())
        # their area: the knots' share of the end faces
        area = 0.5 * np.linalg.norm(np.cross(*(m.vertices[m.faces[:, 1:]] - m.vertices[m.faces[:, :1]]).transpose(1, 0, 2)),
                                    axis=1)
        # away from the rim's row of triangles (which stays END)
        away = ends & ~rim
        share_faces = area[ek].sum() / area[away].sum()
        # the knots' true share there: area-weighted points, located
        rng = np.random.default_rng(0)
        fi = rng.choice(np.flatnonzero(away), 4000, p=area[away] / area[away].sum())
        b = rng.dirichlet(np.ones(3), 4000)
        pts = (p[m.faces[fi]] * b[:, :, None]).sum(1)
        r, phi = lat.growth.from_xy(pts)
        share_true = (lat.knots.locate(r, phi, SECTION_Z)[0] >= 0).mean()
        assert share_true > 0.005
        # labelled by majority on the end cap's triangles (with the knots' outline
        # points among their vertices; coarse inside): within a factor 1.6
        assert share_true / 1.6 < share_faces < 1.6 * share_true, (share_faces, share_true)
        # their corners stay in the end faces' islands (the end grain's texels)
        atlas = m.meta["atlas"]
        for sgn in (-1, 1):
            f = ek & (np.sign(x[m.faces[:, 0]]) == sgn)
            isl = atlas.island(("end", sgn))
            uv = m.uv[m.faces[f]].reshape(-1, 2)
            assert np.all(uv >= isl.offset - 1e-6) and np.all(uv <= isl.offset + isl.size + 1e-6)


def test_end_knots_in_the_usd_knot_subset_and_the_bake(end_knot_run, tmp_path):
    from pxr import Usd, UsdGeom

    from woodgen.export import exporter_for
    from woodgen.mesh.knot_faces import end_knot_faces

    spec, res, meshes = end_knot_run
    seq = meshes[spec.topology]
    path = tmp_path / "a.usda"
    exporter_for(path).write(seq, spec, path, result=res)
    stage = Usd.Stage.Open(str(path))
    prim = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) and p.GetName() == "log")
    subs = {s.GetPrim().GetName(): s for s in UsdGeom.Subset.GetGeomSubsets(UsdGeom.Imageable(prim))}
    knot = set(np.asarray(subs["knot"].GetIndicesAttr().Get()).tolist())
    assert set(np.flatnonzero(end_knot_faces(seq.meshes[-1])).tolist()) <= knot


# --- export -------------------------------------------------------------------------

@pytest.fixture(scope="module")
def written(knotty_run, meshes, tmp_path_factory):
    from woodgen.pipeline import generate

    spec, res = knotty_run
    d = tmp_path_factory.mktemp("knots")
    paths = [d / "a.usdc", d / "a.glb"]
    generate(spec, paths)
    return spec, paths, meshes[spec.topology], res


def test_usd_knot_subset_reads_back(written):
    from pxr import Usd, UsdGeom

    spec, paths, seq, _ = written
    stage = Usd.Stage.Open(str(paths[0]))
    mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) and p.GetName() == "log")
    subs = {s.GetPrim().GetName(): s for s in UsdGeom.Subset.GetGeomSubsets(UsdGeom.Imageable(mesh))}
    assert "knot" in subs
    knot = np.asarray(subs["knot"].GetIndicesAttr().Get())
    label = np.asarray(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("surfaceLabel").ComputeFlattened())
    last = seq.meshes[-1]
    assert len(knot) == int((last.face_label == KNOT).sum()) > 0
    np.testing.assert_array_equal(np.flatnonzero(label == KNOT), np.sort(knot))
    n_faces = len(UsdGeom.Mesh(mesh).GetFaceVertexCountsAttr().Get())
    total = sum(len(s.GetIndicesAttr().Get()) for s in subs.values())
    assert total == n_faces  # still a partition


def test_gltf_knot_attribute(written, tmp_path):
    from glb_reader import Glb

    from woodgen.export import gltf

    spec, _, seq, res = written
    p = tmp_path / "shader.glb"
    gltf.write(seq, spec, p, result=res, shader_attributes=True, compression="none")
    g = Glb(p)
    for j, m in enumerate(seq.meshes):
        attrs = g.doc["meshes"][j]["primitives"][0]["attributes"]
        got = g.acc(attrs[gltf.KNOT_ATTRIBUTE]).reshape(-1)
        want = np.zeros(len(m.vertices))
        want[m.faces[m.face_label == KNOT].ravel()] = 1.0
        np.testing.assert_array_equal(got, want.astype(np.float32))
        assert got.sum() > 0


def test_validators_clean(written):
    from woodgen.tools.validate import check_file

    for p in written[1]:
        report = check_file(p)
        assert report.problems == [], (p.name, report.problems)


def test_same_seed_same_bytes(written, tmp_path):
    from woodgen.pipeline import generate

    spec, paths, _, _ = written
    again = tmp_path / "a.glb"
    generate(spec, [again])
    assert again.read_bytes() == paths[1].read_bytes()


def test_knots_change_the_bake(knotty_run, meshes):
    """The ovals darken the side's texels."""
    from woodgen.appearance.textures import bake

    spec, res = knotty_run
    m = meshes["stable"].meshes[-1]
    on = bake(m, res, spec, size=256).base_color
    off = bake(m, dataclasses.replace(res, lattice=dataclasses.replace(res.lattice, knots=None)),
               spec, size=256).base_color
    diff = np.abs(on.astype(int) - off.astype(int)).sum(-1) > 30
    assert diff.sum() > 20
    assert on[diff].mean() < off[diff].mean()


# --- input ----------------------------------------------------------------------------

@pytest.mark.parametrize("kw,msg", [
    (dict(knots="maybe"), "knots must be one of on, off"),
    (dict(knot_density=-1.0), "knot_density must be in [0, 5]"),
    (dict(knot_size=9.0), "knot_size must be in [0.2, 3]"),
    (dict(knot_size=float("nan")), "knot_size must be a finite number"),
])
def test_bad_knot_fields_raise_one_line(kw, msg):
    with pytest.raises(SpecError) as e:
        Spec(**kw)
    assert msg in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("argv,msg", [
    (["generate", "--knot-density", "9"], "knot_density must be in [0, 5]"),
    (["generate", "--knots", "sometimes"], "knots must be one of on, off"),
])
def test_cli_bad_knot_flag_is_one_line(argv, msg, capsys, tmp_path, monkeypatch):
    from woodgen_cli.main import main

    monkeypatch.chdir(tmp_path)
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2
    assert err.strip().startswith("woodgen: error: ") and msg in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_species_without_knots_table_is_a_clear_error(monkeypatch):
    from woodgen import species as S

    S.load_knots.cache_clear()
    real = S._species_dir

    class Fake:
        def __init__(self, base):
            self.base = base

        def joinpath(self, name):
            class F:
                def read_text(_, encoding="utf-8"):
                    text = self.base.joinpath(name).read_text(encoding=encoding)
                    return text.split("[knots]")[0]
            return F()

        def iterdir(self):
            return self.base.iterdir()

    monkeypatch.setattr(S, "_species_dir", lambda: Fake(real()))
    with pytest.raises(WoodgenError, match=r"missing the \[knots\] table"):
        S.load_knots("hinoki")
    S.load_knots.cache_clear()
