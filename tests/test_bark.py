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


# --------------------------------------------------------------------------
# the look (issue 28): wandering fissures, irregular widths, jagged ends,
# T/Y junctions, lifting before falling, levels of detail


PATTERN_SPECIES = ["white_oak", "douglas_fir", "scots_pine", "norway_spruce", "hinoki", "sugi"]


def _layout(species, diameter, length, seed):
    fig = Spec(species=species, diameter=diameter, bark="on").resolved_bark()
    return fig, B.layout(fig, diameter, length, seed)


@pytest.mark.parametrize("species", PATTERN_SPECIES)
@pytest.mark.parametrize("diameter,length,seed", [(0.2, 1.0, 1), (0.45, 2.5, 7)])
def test_fissures_wander_and_widths_spread(species, diameter, length, seed):
    """Fissure centre lines are curves of x, not straight: most deviate from
    their mean line by millimetres; the pieces' widths (between the walls of
    the two fissures either side, sampled along the log) spread, and never
    close (a column keeps MIN_COLUMN_SHARE of its width)."""
    fig, lay = _layout(species, diameter, length, seed)
    x = np.linspace(-0.5 * length, 0.5 * length, 400)
    C = len(lay.col_tau)
    j = np.arange(C)[:, None]
    cu = lay.curve_u(j, x) * lay.perimeter
    dev = cu - cu.mean(axis=1, keepdims=True)
    wander = np.ptp(dev, axis=1)  # m, each fissure's sideways range
    assert np.median(wander) > 0.15 * fig["piece_width"], np.median(wander)
    w = (lay.curve_u(j + 1, x) - lay.half_u(j + 1, x) - lay.curve_u(j, x) - lay.half_u(j, x)) * lay.perimeter
    assert w.min() > 0.0
    assert (w.min(axis=1) >= B.MIN_COLUMN_SHARE * np.diff(lay.col_u) * lay.perimeter - 1e-9).all()
    cv = w.std() / w.mean()
    assert cv > 0.25, cv
    assert np.percentile(w, 95) / np.percentile(w, 5) > 2.0
    # fissure widths vary along each fissure
    wf = lay.width_factor(j, x)
    assert np.median(np.ptp(wf, axis=1)) > 0.3
    if fig["pattern"] == "ridges":  # furrows that nearly close: two ridges merge
        assert (wf.min(axis=1) < 0.3).mean() > 0.3


@pytest.mark.parametrize("species", ["scots_pine", "norway_spruce", "douglas_fir", "akamatsu", "karamatsu"])
@pytest.mark.parametrize("seed", [2, 9])
def test_plate_junctions_are_t_and_y_not_x(species, seed):
    """Where a column's cross fissure (a piece's end) meets the fissure beside
    it, the neighbouring column has no cross fissure at the same place (an X
    junction, a grid); and the cross fissures are slanted and jagged, not at
    right angles to the log."""
    fig, lay = _layout(species, 0.4, 2.0, seed)
    C = len(lay.col_tau)
    B_ = len(lay.break_x0)
    assert B_ > 2 * C  # plates: many pieces a column
    col_of = np.empty(B_, np.int64)
    k_end = np.flatnonzero(lay.break_of[:, 1] >= 0)
    col_of[lay.break_of[k_end, 1]] = lay.col[k_end]
    right = lay.break_x(np.arange(B_), np.ones(B_))  # where each meets its column's right fissure
    left = lay.break_x(np.arange(B_), np.zeros(B_))
    x_count = 0
    for b in range(B_):
        nb = np.flatnonzero(col_of == (col_of[b] + 1) % C)
        if len(nb) and np.abs(left[nb] - right[b]).min() < fig["fissure_width"]:
            x_count += 1
    assert x_count / B_ < 0.25, x_count / B_  # chance alone: a grid would be near 1
    # slanted: the angle of each cross fissure's chord against the circumference
    w = np.diff(lay.col_u)[col_of] * lay.perimeter
    ang = np.degrees(np.arctan2(np.abs(right - left), w))
    assert np.median(ang) > 3.0 and np.percentile(ang, 90) > 8.0
    # jagged: off its chord in the middle
    s = np.linspace(0, 1, 11)
    xs = np.stack([lay.break_x(np.full(11, b), s) for b in range(B_)])
    chord = left[:, None] + (right - left)[:, None] * s[None, :]
    assert np.median(np.abs(xs - chord).max(axis=1)) > 0.002


@pytest.mark.parametrize("species", ["white_oak", "scots_pine", "hinoki"])
def test_texture_follows_the_outlines(species):
    """The textures' piece lookup (woodgen.appearance.bark.locate) puts every
    crown vertex of the shells in its own piece, inside it, and the walls' feet
    (unfolded into the fissures) outside it."""
    from woodgen.appearance.bark import locate
    from woodgen.mesh import bark as MB

    spec = BASE.replace(species=species, years=0.5, sections=2)
    run = synthetic_result(spec, n_cracks=0)
    fig = spec.resolved_bark()
    lay = B.layout(fig, spec.diameter, spec.length, spec.seed)
    lat = run.lattice
    geom = MB.build(lay, lat, np.asarray(lat.positions, float), 48)
    crown = geom.h > 0
    k, d = locate(lay, geom.u[crown], geom.x[crown])
    inner = geom.q[crown] > 0.05  # off the rim (a rim point lies on the edge itself)
    assert (k == geom.piece[crown])[inner].mean() > 0.995
    assert (k == geom.piece[crown]).mean() > 0.97
    assert np.percentile(d, 1) > -1.5e-3 and np.percentile(d, 90) > 0.002
    # the wall feet's UVs (each shell: crown grid, rim tops, rim feet, underside): in the fissure
    foot = []
    for o, nc, nr in geom.shells:
        n_rim = len(MB.rim_order(nc, nr))
        foot.append(o + nc * nr + n_rim + np.arange(n_rim))
    foot = np.concatenate(foot)
    _, dfoot = locate(lay, geom.uv[foot, 0], geom.uv[foot, 1])
    assert (dfoot < 1e-4).mean() > 0.9, (dfoot < 1e-4).mean()


def _offsets_by_shell(m):
    """(component per bark vertex, radial offset off the wood outline per bark vertex)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pith = np.asarray(m.meta["pith"], float)
    outline = np.asarray(m.meta["outline"], float) - pith
    ang_o = np.arctan2(outline[:, 1], outline[:, 0])
    order = np.argsort(ang_o)
    r_o = np.hypot(*outline.T)[order]
    sel = np.flatnonzero(m.vertex_label == BARK)
    p = np.c_[-m.vertices[sel, 2], m.vertices[sel, 1]] - pith
    r_wood = np.interp(np.arctan2(p[:, 1], p[:, 0]), ang_o[order], r_o, period=2 * np.pi)
    w = np.asarray(m.meta["weld"])
    fb = w[m.faces[m.face_label == BARK]]
    n = int(w.max()) + 1
    g = coo_matrix((np.ones(2 * len(fb)), (np.r_[fb[:, 0], fb[:, 1]], np.r_[fb[:, 1], fb[:, 2]])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    return comp[w[sel]], np.hypot(*p.T) - r_wood


@pytest.fixture(scope="module")
def lifting_run():
    """A hinoki log over 4 years (8 Sections, stable topology), built twice:
    as it is and with the lift switched off (the same wood, vertex for vertex)."""
    spec = BASE.replace(species="hinoki", years=4.0, sections=8, topology="stable")
    run = synthetic_result(spec, n_cracks=2)
    seq = build_meshes(run, spec)
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(B.LIFT_MM, "strips", 0.0)
        flat = build_meshes(run, spec)
    return spec, seq, flat


def test_pieces_lift_before_they_fall(lifting_run):
    """Stable topology (one vertex set): every bark point's lift (its distance
    from where it lies with the lift switched off) is outward, never into the
    wood, at most LIFT_MM, and grows monotonically over the Sections until its
    piece falls (sinks); pieces about to fall lift by millimetres, their rims
    more than their middles."""
    from woodgen.mesh import bark as MB

    spec, seq, flat = lifting_run
    bark = seq.meshes[0].vertex_label == BARK
    comp = _offsets_by_shell(seq.meshes[0])[0]
    lifts, sunk = [], []
    for m, f in zip(seq.meshes, flat.meshes):
        assert np.array_equal(m.faces, f.faces)
        pith = np.asarray(m.meta["pith"], float)
        r = lambda v: np.hypot(-v[bark, 2] - pith[0], v[bark, 1] - pith[1])  # noqa: E731
        d = m.vertices[bark] - f.vertices[bark]
        lift = np.linalg.norm(d, axis=1) * np.sign(r(m.vertices) - r(f.vertices) + 1e-15)
        lifts.append(lift)
        sunk.append(r(f.vertices) < r(flat.meshes[0].vertices) - 0.002)
        assert _open_edges(m) == 0
    lifts, sunk = np.stack(lifts), np.stack(sunk)
    assert lifts.min() > -1e-9  # outward only: never into the wood
    assert lifts.max() <= 1e-3 * B.LIFT_MM["strips"] + 1e-9
    n_lifted = 0
    for c in np.unique(comp):
        sel = comp == c
        fell = np.flatnonzero(sunk[:, sel].any(axis=1))
        until = fell[0] if len(fell) else len(lifts)
        top = lifts[:until, sel].max(axis=1)
        assert np.all(np.diff(top) >= -1e-9), (c, top)
        assert np.all(np.diff(lifts[:until, sel], axis=0) >= -1e-9)
        if len(fell) and until >= 1 and top[-1] > 0.001:
            n_lifted += 1
    assert n_lifted >= 3, n_lifted
    # edges first: the phase law lifts a rim point more than a middle one
    geom = MB.BarkGeometry(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2, np.int64), np.zeros(2),
                           np.zeros((0, 3), np.int64), np.zeros((2, 2)), np.arange(2), 1.0, q=np.array([0.0, 1.0]))
    for p in (0.2, 0.5, 0.8):
        lo_, mid_ = MB.lift_offsets(geom, np.array([p]), 0.004)
        assert lo_ > mid_ > 0


def test_lifting_in_the_varying_topology():
    """Varying topology: a piece's highest point above the crown's thickness
    grows Section by Section until it is gone."""
    spec = BASE.replace(species="sugi", years=4.0, sections=6, topology="varying")
    seq = build_meshes(synthetic_result(spec, n_cracks=2), spec)
    fig = spec.resolved_bark()
    lay = B.layout(fig, spec.diameter, spec.length, spec.seed)
    tops = []
    for m in seq.meshes:
        assert _open_edges(m) == 0
        comp, off = _offsets_by_shell(m)
        assert off.min() > -0.002
        top = np.zeros(comp.max() + 1)
        np.maximum.at(top, comp, off)
        tops.append(np.percentile(top[np.unique(comp)], 99))
    # lifting pieces stand above the crowns' spread once loosening starts
    want = fig["thickness"] * (1 + B.THICKNESS_SPREAD)
    assert tops[0] <= want * 1.05
    phases = [lay.lift_phase(m.time).max() for m in seq.meshes]
    assert max(phases) > 0.5
    assert max(tops) > want + 0.001


@pytest.mark.parametrize("species,topology", [("hinoki", "stable"), ("white_oak", "varying"), ("scots_pine", "stable")])
def test_bark_simplifies_with_the_levels_of_detail(species, topology):
    """With bark, level 2 keeps under 10 % of level 0's triangles (the shells
    coarsened to sub-grids of their own vertices, the smallest pieces left to
    the texture), every level closed; the floor is the prism without shells."""
    from woodgen.mesh.lod import build_lods, is_closed

    spec = BASE.replace(species=species, years=3.0, sections=2, topology=topology, segments=128)
    seq = build_meshes(synthetic_result(spec, n_cracks=3), spec)
    levels = build_lods(seq)
    for i in range(len(seq.meshes)):
        n = [len(lv.meshes[i].faces) for lv in levels]
        bark = [int((lv.meshes[i].face_label == BARK).sum()) for lv in levels]
        assert all(is_closed(lv.meshes[i]) for lv in levels)
        assert n[1] <= 0.27 * n[0] and bark[1] > 0, n
        assert n[2] <= 0.10 * n[0] and bark[2] > 0, n
        assert bark[3] == 0 and n[3] <= 400
        assert _open_edges(levels[2].meshes[i]) == 0


def test_outlines_are_deterministic():
    for sp in ("white_oak", "scots_pine", "hinoki"):
        _, a = _layout(sp, 0.3, 1.2, 5)
        _, b = _layout(sp, 0.3, 1.2, 5)
        for name in ("wander_amp", "wander_nodes", "width_nodes", "break_x0", "break_dev", "fall"):
            assert np.array_equal(getattr(a, name), getattr(b, name))
        _, c = _layout(sp, 0.3, 1.2, 6)
        assert not np.array_equal(a.wander_nodes, c.wander_nodes)


@pytest.mark.parametrize("seed", [2155537564, 760488539])
def test_a_short_log_without_cross_fissures_has_its_bark(seed, tmp_path):
    """A 0.3 m sugi, whose strips are longer than the log: its layout has no cross
    fissure at all (every piece runs end to end), and the mesh, the bake and the
    export still work (the farm tests' small sugi failed with an IndexError)."""
    from woodgen import generate
    from woodgen.simulation.bark import layout

    spec = Spec(species="sugi", nodes=2000, sections=2, years=0.5, segments=16, texture_size=64,
                length=0.3, diameter=0.15, seed=seed, bark="on")
    lay = layout(spec.resolved_bark(), spec.diameter, spec.length, seed)
    assert len(lay.break_x0) == 0
    lo, hi = lay.end_x(np.arange(len(lay.col)), 0.5)
    assert np.all(lo == -0.5 * spec.length) and np.all(hi == 0.5 * spec.length)
    out = tmp_path / "a.usdc"
    generate(spec, [out])
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(out))
    prim = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) and p.GetName() == "log")
    subs = {s.GetPrim().GetName(): s for s in UsdGeom.Subset.GetGeomSubsets(UsdGeom.Imageable(prim))}
    assert len(subs["bark"].GetIndicesAttr().Get()) > 0
