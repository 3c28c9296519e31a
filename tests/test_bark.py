"""Bark (issue 28): the pieces' loosening with age, bark's resistance to drying
(debarked logs dry and check sooner), the bark shells on the mesh (thickness,
closed at every Section in both topologies), its label read back from USD and
glTF, validators, determinism and bad input.

Mesh and export tests use the synthetic simulation (real lattice, hand-made
checks) at 3,000 nodes and 64-128 px textures; the drying tests run the real
simulation at 2,000 nodes."""

from __future__ import annotations

import numpy as np
import pytest

from woodgen.errors import WoodgenError
from woodgen.mesh.builder import build_meshes
from woodgen.mesh.labels import BARK
from woodgen.simulation import bark as B
from woodgen.spec import Spec

from synthetic_simulation import synthetic_result

#: Straight round logs (identity stem form), so radii on the mesh are the section's.
ROUND = dict(taper=0.0, ovality=1.0, sweep=0.0, flare=0.0)
BASE = Spec(nodes=3000, sections=4, years=6.0, seed=4, segments=48, crack_detail=16, texture_size=64, bark="on",
            **ROUND)


def _open_edges(m) -> int:
    """Edges not shared by exactly two faces (by topological vertex)."""
    w = np.asarray(m.meta["weld"])
    f = w[m.faces]
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, c = np.unique(e, axis=0, return_counts=True)
    return int((c != 2).sum())


# --------------------------------------------------------------------------
# loosening with age


@pytest.mark.parametrize("species", ["hinoki", "scots_pine", "white_oak", "douglas_fir"])
@pytest.mark.parametrize("diameter,length", [(0.2, 1.0), (0.45, 2.5)])
@pytest.mark.parametrize("seed", [1, 7])
def test_attached_bark_area_shrinks_with_age_as_the_rate_says(species, diameter, length, seed):
    fig = Spec(species=species, diameter=diameter, bark="auto").resolved_bark()
    lay = B.layout(fig, diameter, length, seed)
    ts = np.linspace(0.0, 4.0 * fig["loosening_time"] + fig["loosening_onset"], 25)
    got = np.array([lay.attached_fraction(t) for t in ts])
    assert np.all(np.diff(got) <= 0.0)  # never grows back
    assert got[ts < fig["loosening_onset"]].min() == 1.0  # nothing falls before the onset
    assert got[-1] < 0.1
    want = np.array([lay.expected_fraction(t) for t in ts])
    # fall times stratified by area within each column: one piece per column at
    # most straddles the rate's quantile, so a column is off by at most its
    # largest piece's share, and the log by those shares weighted by area
    a = lay.areas()
    col_area = np.bincount(lay.col, weights=a)
    biggest = np.zeros(len(col_area))
    np.maximum.at(biggest, lay.col, a)
    bound = biggest.sum() / col_area.sum()
    assert np.max(np.abs(got - want)) <= bound + 1e-9, (np.c_[ts, got, want], bound)
    assert np.mean(np.abs(got - want)) < 0.5 * bound + 0.02
    # the pieces: as many as the species' scales say, within the fracture process' spread
    n_cols = len(lay.col_tau)
    assert 0.6 < np.pi * diameter / n_cols / fig["piece_width"] < 1.6


@pytest.mark.parametrize("topology", ["stable", "varying"])
@pytest.mark.parametrize("species", ["hinoki", "norway_spruce", "white_oak"])
def test_bark_on_the_mesh_shrinks_and_meshes_stay_closed(topology, species):
    spec = BASE.replace(species=species, topology=topology)
    run = synthetic_result(spec, n_cracks=3)
    seq = build_meshes(run, spec)
    areas = []
    for m in seq.meshes:
        assert _open_edges(m) == 0, (m.section, topology)
        fb = m.face_label == BARK
        assert fb.any()
        att = np.asarray(m.meta["bark_attached"], bool) if topology == "stable" else np.ones(len(fb), bool)
        v = m.vertices
        a = 0.5 * np.linalg.norm(np.cross(v[m.faces[:, 1]] - v[m.faces[:, 0]], v[m.faces[:, 2]] - v[m.faces[:, 0]]), axis=1)
        areas.append(float(a[fb & att].sum()))
    areas = np.array(areas)
    assert np.all(np.diff(areas) <= 1e-9 * areas[0])
    assert areas[-1] < 0.8 * areas[0]  # 6 years: past every species' onset


@pytest.mark.parametrize("species", ["hinoki", "scots_pine", "douglas_fir"])
@pytest.mark.parametrize("diameter", [0.2, 0.4])
def test_bark_thickness_on_the_mesh(species, diameter):
    """The bark's radial offset off the wood outline at Section 0 (before any
    piece falls): its 95th percentile is the crown, the species' thickness at
    this diameter within the crowns' spread."""
    spec = BASE.replace(species=species, diameter=diameter, years=0.5, sections=2)
    run = synthetic_result(spec, n_cracks=2)
    m = build_meshes(run, spec.replace(topology="varying")).meshes[0]  # its own outline
    want = spec.resolved_bark()["thickness"]
    pith = np.asarray(m.meta["pith"], float)
    outline = np.asarray(m.meta["outline"], float) - pith
    ang_o = np.arctan2(outline[:, 1], outline[:, 0])
    order = np.argsort(ang_o)
    r_o = np.hypot(*outline.T)[order]
    sel = m.vertex_label == BARK
    p = np.c_[-m.vertices[sel, 2], m.vertices[sel, 1]] - pith  # to_plane of the straight log
    ang = np.arctan2(p[:, 1], p[:, 0])
    r_wood = np.interp(ang, ang_o[order], r_o, period=2 * np.pi)
    off = np.hypot(*p.T) - r_wood
    assert off.min() > -0.002  # the foot just under the wood
    # each piece is a connected shell: its highest point is its crown
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    w = np.asarray(m.meta["weld"])
    fb = w[m.faces[m.face_label == BARK]]
    n = int(w.max()) + 1
    g = coo_matrix((np.ones(2 * len(fb)), (np.r_[fb[:, 0], fb[:, 1]], np.r_[fb[:, 1], fb[:, 2]])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    top = np.zeros(n)
    np.maximum.at(top, comp[w[sel]], off)
    crowns = top[np.unique(comp[w[sel]])]
    assert len(crowns) > 10
    assert abs(np.median(crowns) / want - 1.0) < 0.1, (np.median(crowns), want)
    assert crowns.max() < (1.0 + B.THICKNESS_SPREAD) * want * 1.05


def test_no_bark_is_the_debarked_log():
    spec = BASE.replace(years=1.0, sections=2)
    run = synthetic_result(spec, n_cracks=2)
    for bark in ("off", "peeled"):
        m = build_meshes(run, spec.replace(bark=bark)).meshes[-1]
        assert not np.any(m.face_label == BARK)
        assert m.meta["atlas"].island(("bark",)) is None
    m = build_meshes(run, spec).meshes[-1]
    assert np.any(m.face_label == BARK) and m.meta["atlas"].island(("bark",)) is not None


# --------------------------------------------------------------------------
# drying


@pytest.fixture(scope="module")
def drying_runs():
    from woodgen.simulation.run import simulate

    out = {}
    for species in ("hinoki", "scots_pine"):
        for seed in (1, 2):
            for bark in ("on", "off"):
                out[species, seed, bark] = simulate(Spec(species=species, nodes=2000, sections=8, years=2.0,
                                                         seed=seed, bark=bark))
    return out


@pytest.mark.parametrize("species", ["hinoki", "scots_pine"])
@pytest.mark.parametrize("seed", [1, 2])
def test_debarked_logs_check_earlier_and_dry_faster(drying_runs, species, seed):
    on, off = drying_runs[species, seed, "on"], drying_runs[species, seed, "off"]

    def first_check(r):
        return next(st.index for st in r.states if len(st.cracks) > 0)

    assert first_check(off) < first_check(on)
    k = first_check(off)
    assert len(off.states[k].cracks) > len(on.states[k].cracks)
    mc_on = np.array([st.mc_mean for st in on.states[1:]])
    mc_off = np.array([st.mc_mean for st in off.states[1:]])
    assert np.all(mc_off < mc_on)  # bark holds water back at every Section


def test_bark_cover_lessens_as_the_bark_falls():
    from woodgen.simulation.lattice import lattice_for
    from woodgen.simulation.moisture import MoistureField
    from woodgen.species import load_species

    spec = Spec(nodes=2000)
    lat = lattice_for(spec)
    fig = spec.replace(bark="on").resolved_bark() | {"seed": 1}
    f = MoistureField(lat, load_species("hinoki"), (0.15, 0.04), bark=fig)
    b = lat.boundary
    s = [f.surface_at(t)[b].sum() for t in (0.0, 1.0, 2.0, 4.0, 8.0, 400.0)]
    assert s[0] == s[1] < s[2] < s[3] < s[4] < s[5]
    assert s[0] < 0.5 * f.surface[b].sum()  # bark on: much less exchange
    assert s[5] == pytest.approx(f.surface[b].sum(), rel=1e-6)  # all fallen: the bare log's


def test_drying_process_is_bit_identical_with_bark():
    import multiprocessing as mp

    from woodgen.simulation.lattice import lattice_for
    from woodgen.simulation.moisture import DryingSchedule, MoistureField
    from woodgen.species import load_species

    spec = Spec(nodes=2000, species="sugi", bark="auto")
    lat = lattice_for(spec)
    fig = spec.resolved_bark() | {"seed": 3}
    times = [(t, 2) for t in np.linspace(0.5, 3.0, 6)]
    runs = {}
    for parallel in (False, True):
        with DryingSchedule(MoistureField(lat, load_species("sugi"), (0.15, 0.04), bark=fig), times, parallel) as d:
            runs[parallel] = [d.next() for _ in times]
    assert not [p for p in mp.active_children() if p.name == "woodgen-moisture"]
    for a, b in zip(runs[False], runs[True]):
        assert np.array_equal(a, b)


# --------------------------------------------------------------------------
# export


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    from woodgen.appearance.stage import look
    from woodgen.export import gltf, usd

    d = tmp_path_factory.mktemp("bark")
    spec = BASE.replace(years=3.0, sections=3)
    run = synthetic_result(spec, n_cracks=3)
    seq = build_meshes(run, spec)
    out = {"seq": seq, "spec": spec}
    for name in ("a", "b"):  # the same file in two folders
        (d / name).mkdir()
        lk = look(run, seq, spec, usd.look_request(run, seq, spec))
        usd.write(seq, spec, d / name / "log.usda", result=run, look=lk)
        out[f"{name}.usda"] = d / name / "log.usda"
    for name, kw in (("a.glb", {}), ("shader.glb", {"shader_attributes": True})):
        lk = look(run, seq, spec, gltf.look_request(run, seq, spec))
        gltf.write(seq, spec, d / name, result=run, look=lk, **kw)
        out[name] = d / name
    return out


def test_usd_bark_subset_reads_back(written):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(written["a.usda"]))
    mesh = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    subsets = {s.GetPrim().GetName(): s for s in UsdGeom.Subset.GetAllGeomSubsets(mesh)}
    idx = np.asarray(subsets["bark"].GetIndicesAttr().Get())
    last = written["seq"].meshes[-1]
    np.testing.assert_array_equal(np.sort(idx), np.flatnonzero(last.face_label == BARK))
    assert len(idx) > 0


def test_gltf_bark_label_reads_back(written):
    from glb_reader import Glb

    g = Glb(written["shader.glb"])
    prim = g.primitive(g.doc["meshes"][0]["primitives"][0])
    lab = np.rint(np.asarray(prim["_LABEL"]).reshape(-1)).astype(int)
    assert np.any(lab == BARK)


@pytest.mark.parametrize("name", ["a.usda", "a.glb"])
def test_validators_clean_with_bark(written, name):
    from woodgen.tools.validate import check_file

    report = check_file(written[name], omniverse=name.endswith(".usda"))
    assert report.problems == [], report.problems


def test_same_seed_same_bytes(written):
    assert written["a.usda"].read_bytes() == written["b.usda"].read_bytes()
    ta = sorted((written["a.usda"].parent).glob("log_textures/*.png"))
    tb = sorted((written["b.usda"].parent).glob("log_textures/*.png"))
    assert ta and [p.read_bytes() for p in ta] == [p.read_bytes() for p in tb]


# --------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize("kw,msg", [
    (dict(bark_thickness=-0.01), "bark_thickness must be in"),
    (dict(bark_pattern="zebra"), "bark_pattern must be one of strips, plates, ridges"),
    (dict(bark="sometimes"), "bark must be one of auto, on, off, peeled"),
    (dict(bark_loosening_time=0.0), "bark_loosening_time must be in"),
    (dict(bark_thickness=0.09, diameter=0.2), "more than a fifth of the diameter"),
])
def test_bad_bark_spec_is_one_line(kw, msg):
    with pytest.raises(WoodgenError) as e:
        Spec(**kw)
    assert msg in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("key,value,msg", [
    ("thickness_mm", -3.0, "outside the plausible range"),
    ("pattern", "zebra", "must be one of strips, plates, ridges"),
    ("colour", "brown", "sRGB hex colour"),
])
def test_bad_species_bark_table_is_one_line(key, value, msg):
    import tomllib

    from woodgen.species import _species_dir, parse_bark

    table = tomllib.loads(_species_dir().joinpath("hinoki.toml").read_text(encoding="utf-8"))["bark"]
    table[key] = dict(table[key], value=value)
    with pytest.raises(WoodgenError) as e:
        parse_bark(table, "species/hinoki.toml")
    assert msg in str(e.value) and "\n" not in str(e.value)


def test_cli_bark_flags(capsys):
    from woodgen_cli.common import add_spec_flags, spec_from_args
    from woodgen_cli.main import main
    import argparse

    p = argparse.ArgumentParser()
    add_spec_flags(p)
    assert spec_from_args(p.parse_args(["--no-bark"])).bark == "off"
    assert spec_from_args(p.parse_args(["--bark"])).bark == "on"
    assert spec_from_args(p.parse_args(["--bark", "peeled"])).bark == "peeled"
    assert spec_from_args(p.parse_args([])).bark == "auto"  # the species' choice (woodgen.spec)
    assert spec_from_args(p.parse_args(["--bark", "auto"])).resolved_bark() is not None
    code = main(["generate", "--bark-pattern", "zebra"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "bark_pattern must be one of" in err and len(err.splitlines()) == 1
