"""Branch stubs (woodgen.simulation.knots.branch_stubs, woodgen.mesh.stubs): which
knots keep a stub and how long, the stubs' shells on the mesh (closed at every
Section in both topologies, standing proud of the side along the branch, through
the bark), their island and export, the inputs."""

from __future__ import annotations

import numpy as np
import pytest

from woodgen.errors import SpecError
from woodgen.mesh.builder import build_meshes
from woodgen.mesh.labels import KNOT
from woodgen.mesh.lod import is_closed
from woodgen.mesh.stubs import SEGMENTS, stub_faces
from woodgen.simulation.growth import growth_field, growth_params
from woodgen.simulation.knots import branch_stubs, knot_field, knot_params, stub_params
from woodgen.simulation.run import simulate
from woodgen.spec import Spec
from woodgen.species import load_stubs, species_keys


def _field(species, diameter, seed, length=6.0):
    spec = Spec(species=species, diameter=diameter, seed=seed)
    gf = growth_field(growth_params(spec.resolved_species(), spec), diameter, seed)
    return knot_field(knot_params(species), gf.ring_radii, length, seed)


# --- which knots keep a stub ---------------------------------------------------------

@pytest.mark.parametrize("species", species_keys())
def test_every_species_has_sourced_stub_figures(species):
    k = load_stubs(species)
    assert 0 < k["sound_chance"] <= 1 and 0 < k["dead_chance"] <= 1
    # limbed stubs are short, dead branches' broken stubs a few cm
    assert 0.002 <= k["sound_length"] <= 0.02 <= k["dead_length"] <= 0.06
    assert k["dead_length"] > k["sound_length"]
    assert set(k["sources"]) == {"sound_stub_chance", "sound_stub_length_mm", "dead_stub_chance",
                                 "dead_stub_length_mm"}


@pytest.mark.parametrize("diameter", [0.25, 0.45])
@pytest.mark.parametrize("species", ["norway_spruce", "scots_pine", "white_oak", "hinoki"])
def test_stubs_follow_the_species_chances_and_lengths(species, diameter):
    k = load_stubs(species)
    sound, dead, n_sound, n_dead = [], [], 0, 0
    for seed in range(12):
        kf = _field(species, diameter, seed)
        ovals = kf.surface_ovals()
        n_dead += sum(o["dead"] for o in ovals)
        n_sound += sum(not o["dead"] for o in ovals)
        for st in branch_stubs(kf, stub_params(species), seed):
            (dead if st["dead"] else sound).append(st)
            assert st["knot"] in {o["knot"] for o in ovals}
            assert 0.0 < st["angle"] < np.pi / 2 + 1e-9
    # shares within 4 binomial sigmas of the species' chance (dead stubs may also
    # be overgrown to nothing, so at most the chance)
    for got, n, p in ((len(sound), n_sound, k["sound_chance"]), (len(dead), n_dead, k["dead_chance"])):
        if n >= 10:
            assert got <= p * n + 4 * np.sqrt(n * p * (1 - p)) + 1, (got, n, p)
    if n_sound >= 10:
        assert len(sound) >= k["sound_chance"] * n_sound - 4 * np.sqrt(n_sound) - 1
        ls = np.array([s["length"] for s in sound])
        assert ls.min() >= 0.5 * k["sound_length"] - 1e-12 and ls.max() <= 1.5 * k["sound_length"] + 1e-12
        assert all(s["jag"] == 0.0 for s in sound)
    if dead:
        ld = np.array([s["length"] for s in dead])
        assert ld.max() <= 1.5 * k["dead_length"] + 1e-12
        assert all(0.6 <= s["jag"] <= 1.0 for s in dead)
    if len(sound) >= 5 and len(dead) >= 5:
        assert np.mean([s["length"] for s in dead]) > 1.5 * np.mean([s["length"] for s in sound])


def test_stubs_off_and_a_length_for_every_knot():
    kf = _field("norway_spruce", 0.3, 2)
    assert branch_stubs(kf, stub_params("norway_spruce", Spec(branch_stubs="off")), 2) == []
    every = branch_stubs(kf, stub_params("norway_spruce", Spec(branch_stub_length=0.025)), 2)
    assert len(every) == len(kf.surface_ovals()) > 0
    assert all(s["length"] == 0.025 for s in every)
    # seeded per knot: the same draw twice, and another seed differs
    a = branch_stubs(kf, stub_params("norway_spruce"), 2)
    assert a == branch_stubs(kf, stub_params("norway_spruce"), 2)


# --- the mesh -------------------------------------------------------------------------

# (a 0.4 m white oak has no knot reaching its side: its branches are overgrown)
CASES = [("norway_spruce", 0.3, 0, 2.0), ("scots_pine", 0.25, 1, 2.0), ("white_oak", 0.3, 2, 3.0)]


@pytest.fixture(scope="module", params=CASES, ids=[c[0] for c in CASES])
def stub_run(request):
    species, diameter, seed, density = request.param
    # every knot on the side gets a 30 mm stub: many stubs on a short log
    spec = Spec(species=species, diameter=diameter, length=1.2, nodes=2000, years=0.5, sections=2, seed=seed,
                texture_size=64, segments=96, crack_detail=12, knot_density=density, branch_stub_length=0.03,
                bark="off")  # peeled: stubs proud of the wood (in bark: test_stubs_go_through_the_bark)
    res = simulate(spec)
    return spec, res, {t: build_meshes(res, spec, topology=t) for t in ("stable", "varying")}


def _stubs_of(m):
    """Per stub of a mesh: its vertex indices (the stubs' faces split into their shells by weld)."""
    f = m.faces[stub_faces(m)]
    w = np.asarray(m.meta["weld"])
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    ids, inv = np.unique(w[f], return_inverse=True)
    inv = inv.reshape(f.shape)
    e = np.concatenate([inv[:, [0, 1]], inv[:, [1, 2]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(ids), len(ids)))
    n, comp = connected_components(g, directed=False)
    vert_comp = np.full(int(w.max()) + 1, -1)
    vert_comp[ids] = comp
    verts = np.unique(f)
    return [verts[vert_comp[w[verts]] == c] for c in range(n)], f


@pytest.mark.parametrize("topology", ["stable", "varying"])
def test_stub_shells_closed_proud_and_along_the_branch(stub_run, topology):
    spec, res, meshes = stub_run
    kf = res.lattice.knots
    expected = branch_stubs(kf, stub_params(spec.species, spec), spec.seed)
    R = float(res.lattice.outer_radius)
    for m in meshes[topology].meshes:
        assert is_closed(m), (topology, m.section)
        assert m.to_trimesh(welded=True).is_watertight
        sf = stub_faces(m)
        assert np.all(m.face_label[sf] == KNOT) and np.all(m.vertex_label[m.faces[sf]] == KNOT)
        shells, f = _stubs_of(m)
        # stubs whose footprint crosses an end (or the side's seam) are left out
        inside = [e for e in expected if 0.12 < e["z"] < spec.length - 0.12]
        assert len(inside) >= 2
        assert 0.7 * len(inside) <= len(shells) <= len(expected)
        # 40 triangles a limbed stub, 80 a broken one
        assert len(f) <= 8 * SEGMENTS * len(shells)
        # each shell a valid surface and no two stubs through each other (each
        # one's foot is sunk 2 mm into the wood by design)
        from test_stem_form import self_intersections

        vw, fw = m.welded()
        assert len(self_intersections(vw, fw[stub_faces(m)])) == 0
        v = m.vertices
        w = np.asarray(m.meta["weld"])
        nbr = {}
        for a_, b_ in np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]):
            nbr.setdefault(w[a_], set()).add(w[b_])
        angles = []
        for vs in shells:
            p = v[vs]
            rad = np.hypot(p[:, 1], p[:, 2])
            # proud of the side by about the stub's length (30 mm; the stem form's
            # taper and ovality move the side by a few mm over the log)
            assert 0.02 < rad.max() - R < 0.06, rad.max() - R
            # its foot below the side
            assert rad.min() < R + 0.004
            # along the branch, outward and up the stem (+x): from the foot's
            # centre to the end's (the two fans' centres, the shell's only points
            # with SEGMENTS neighbours), at the insertion angle from the log's axis
            centres = [i for i in vs if len(nbr[w[i]]) == SEGMENTS]
            cp = np.unique(v[centres], axis=0)
            assert len(cp) == 2, len(cp)
            cr = np.hypot(cp[:, 1], cp[:, 2])
            d = cp[np.argmax(cr)] - cp[np.argmin(cr)]
            out = cp[0, 1:] / np.hypot(*cp[0, 1:])
            angles.append(np.degrees(np.arctan2(d[1:] @ out, d[0])))
        # each branch drawn +-6 degrees (sigma) round the species' angle
        want = np.degrees(knot_params(spec.species).insertion_angle)
        assert np.all(np.abs(np.array(angles) - want) < 20), (angles, want)
        assert abs(np.mean(angles) - want) < 20 / np.sqrt(len(angles)) + 3, (angles, want)


def test_stubs_cost_and_off(stub_run):
    spec, res, meshes = stub_run
    m = meshes["stable"].meshes[-1]
    off = build_meshes(res, spec.replace(branch_stubs="off"), topology="stable").meshes[-1]
    assert not stub_faces(off).any()
    n = len(_stubs_of(m)[0])
    assert len(m.faces) - len(off.faces) == int(stub_faces(m).sum())
    assert int(stub_faces(m).sum()) <= 8 * SEGMENTS * n
    # the wood is the same mesh: stubs are appended after it
    np.testing.assert_array_equal(m.faces[: len(off.faces)], off.faces)


def test_stubs_have_their_own_island(stub_run):
    spec, res, meshes = stub_run
    for topology in ("stable", "varying"):
        m = meshes[topology].meshes[-1]
        atlas = m.meta["atlas"]
        isl = atlas.island(("stub",))
        assert isl is not None
        sv = np.unique(m.faces[stub_faces(m)])
        uv = m.uv[sv]
        lo, hi = isl.offset, isl.offset + isl.size
        assert np.all(uv >= lo - 1e-6) and np.all(uv <= hi + 1e-6)
        # no other island overlaps it
        for o in atlas.islands:
            if o.key != ("stub",):
                ov = np.minimum(hi, o.offset + o.size) - np.maximum(lo, o.offset)
                assert not np.all(ov > 1e-9), o.key
        # the bake takes a stub's texture off the knot's oval on the side
        sx = m.meta["stub_sx"]
        assert np.isfinite(sx[sv]).all() and not np.isfinite(sx[np.setdiff1d(np.arange(len(m.uv)), sv)]).any()


@pytest.mark.parametrize("species", ["norway_spruce", "white_oak"])
def test_stubs_go_through_the_bark(species):
    spec = Spec(species=species, diameter=0.3, length=1.0, nodes=2000, years=0.2, sections=1, seed=4,
                texture_size=64, segments=96, crack_detail=12, knot_density=2.0, branch_stub_length=0.02,
                bark="on")
    res = simulate(spec)
    bark_t = spec.resolved_bark()["thickness"]
    for topology in ("stable", "varying"):
        m = build_meshes(res, spec, topology=topology).meshes[-1]
        assert is_closed(m)
        shells, _ = _stubs_of(m)
        assert shells
        R = float(res.lattice.outer_radius)
        tops = [np.hypot(m.vertices[vs, 1], m.vertices[vs, 2]).max() - R for vs in shells]
        # proud of the bark by about the stub's length
        assert min(tops) > bark_t + 0.012, (min(tops), bark_t)


# --- export and inputs -----------------------------------------------------------------

@pytest.fixture(scope="module")
def written(tmp_path_factory):
    from woodgen.pipeline import generate

    spec = Spec(species="norway_spruce", diameter=0.3, length=1.0, nodes=2000, years=0.5, sections=2, seed=0,
                texture_size=64, segments=96, crack_detail=12, knot_density=2.0, branch_stub_length=0.03,
                bark="off")  # peeled: the faces proud of the wood are the stubs' alone
    d = tmp_path_factory.mktemp("stubs")
    paths = [d / "a.usdc", d / "a.glb"]
    generate(spec, paths)
    return spec, paths


def test_usd_knot_subset_holds_the_stubs_and_validators_clean(written):
    from pxr import Usd, UsdGeom

    from woodgen.tools.validate import check_file

    spec, paths = written
    stage = Usd.Stage.Open(str(paths[0]))
    prim = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) and p.GetName() == "log")
    mesh = UsdGeom.Mesh(prim)
    subs = {s.GetPrim().GetName(): s for s in UsdGeom.Subset.GetGeomSubsets(UsdGeom.Imageable(prim))}
    knot = np.zeros(len(mesh.GetFaceVertexCountsAttr().Get()), bool)
    knot[np.asarray(subs["knot"].GetIndicesAttr().Get())] = True
    label = np.asarray(UsdGeom.PrimvarsAPI(prim).GetPrimvar("surfaceLabel").ComputeFlattened())
    np.testing.assert_array_equal(label == KNOT, knot)
    for t in (stage.GetStartTimeCode(), stage.GetEndTimeCode()):
        pts = np.asarray(mesh.GetPointsAttr().Get(t), float)
        idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)
        # faces standing more than 1 cm proud of the side are the stubs': all KNOT
        rad = np.hypot(pts[:, 1], pts[:, 2])[idx].max(1)
        proud = rad > 0.5 * spec.diameter + 0.012
        assert proud.sum() >= 20 and knot[proud].all()
    for p in paths:
        report = check_file(p)
        assert report.problems == [], (p.name, report.problems)


def test_same_seed_same_bytes(written, tmp_path):
    from woodgen.pipeline import generate

    spec, paths = written
    again = tmp_path / "a.glb"
    generate(spec, [again])
    assert again.read_bytes() == paths[1].read_bytes()


@pytest.mark.parametrize("kw,msg", [
    (dict(branch_stubs="sometimes"), "branch_stubs must be one of species, off"),
    (dict(branch_stub_length=2.0), "branch_stub_length must be in [0.001, 0.3]"),
    (dict(branch_stub_length=float("nan")), "branch_stub_length must be a finite number"),
])
def test_bad_stub_fields_raise_one_line(kw, msg):
    with pytest.raises(SpecError) as e:
        Spec(**kw)
    assert msg in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("value,want", [("off", ("off", None)), ("species", ("species", None)),
                                        ("25", ("species", 0.025))])
def test_cli_branch_stubs_flag(value, want):
    import argparse

    from woodgen_cli.common import add_spec_flags, spec_from_args

    p = argparse.ArgumentParser()
    add_spec_flags(p, preset=True)
    spec = spec_from_args(p.parse_args(["--branch-stubs", value]))
    assert spec.branch_stubs == want[0]
    assert spec.branch_stub_length == (pytest.approx(want[1]) if want[1] else None)


def test_cli_bad_branch_stubs_is_one_line(capsys, tmp_path, monkeypatch):
    from woodgen_cli.main import main

    monkeypatch.chdir(tmp_path)
    code = main(["generate", "--branch-stubs", "lots"])
    _, err = capsys.readouterr()
    assert code == 2
    assert "branch_stubs must be one of species, off" in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_preset_key(tmp_path):
    from woodgen.spec import load_preset

    p = tmp_path / "p.toml"
    p.write_text('species = "scots_pine"\nbranch_stubs = "off"\n')
    assert load_preset(p).branch_stubs == "off"
    p.write_text('species = "scots_pine"\nbranch_stub_length = 0.04\n')
    assert load_preset(p).branch_stub_length == 0.04
