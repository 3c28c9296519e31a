"""The UV atlas and the baked textures: islands that do not overlap, texel
densities within 2x, growth rings on the end grain, darker cracks, weathering
that keeps changing for years, a normal map of the relief, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from woodgen import Spec
from woodgen.appearance import colour as ap
from synthetic_simulation import synthetic_result
from woodgen.mesh import CRACK, END, SIDE, build_section_mesh
from woodgen.appearance.textures import bake, rasterise, vertex_tangents

#: Debarked: the side's weathering over ten years and the wood's three islands (under
#: the default log's bark the side is covered; the bark's own island is
#: tests/test_bark.py's and tests/test_bark_default.py's).
SPEC = Spec(nodes=4000, sections=6, seed=3, years=10.0, bark="off")
SIZE = 1024


@pytest.fixture(scope="module")
def synth():
    return synthetic_result(SPEC, n_cracks=5, max_width=6e-3)


@pytest.fixture(scope="module")
def meshes(synth):
    return [build_section_mesh(synth, k, SPEC) for k in range(len(synth.states))]


@pytest.fixture(scope="module")
def baked(synth, meshes):
    return [bake(m, synth, SPEC, SIZE) for m in meshes]


def _uv_area(uv, f):
    a, b, c = uv[f[:, 0]], uv[f[:, 1]], uv[f[:, 2]]
    return 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def test_atlas_islands_do_not_overlap(meshes):
    m = meshes[-1]
    atlas = m.meta["atlas"]
    keys = {isl.key[0] for isl in atlas.islands}
    # (and the branch stubs' island, woodgen.mesh.stubs, when the log has stubs)
    assert keys - {"stub"} == {"side", "end", "crack"}
    assert sum(isl.key[0] == "end" for isl in atlas.islands) == 2
    # every face rasterised with its island's number: no texel is claimed twice
    ids = {isl.key: i for i, isl in enumerate(atlas.islands)}
    from woodgen.mesh.uvatlas import island_keys

    vk = island_keys(m.meta.get("island_label", m.vertex_label), m.vertices[:, 0], m.meta["crack_id"],
                     m.meta["wall_side"])
    face_island = np.array([ids[vk[f[0]]] for f in m.faces], float)
    count = np.zeros((1024, 1024))
    for i in range(len(atlas.islands)):
        sel = face_island == i
        _, cov = rasterise(m.uv[m.faces[sel]].astype(float), np.zeros((sel.sum(), 3, 1)), 1024)
        count += cov
    assert count.max() == 1
    assert m.uv.min() > 0 and m.uv.max() < 1
    # the atlas is used, not a corner of it
    assert _uv_area(m.uv.astype(float), m.faces).sum() > 0.45


def test_texel_density_as_designed(meshes):
    """Each kind of surface at its own texel density relative to the side's
    (woodgen.mesh.uvatlas.density: end grain finer for the rings, crack walls
    coarser), measured as sqrt(UV area / surface area) over its faces."""
    from woodgen.mesh.uvatlas import density

    m = meshes[-1]
    v, f = m.vertices, m.faces
    a3 = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    a2 = _uv_area(m.uv.astype(float), f)
    dens = {k: np.sqrt(a2[m.face_label == k].sum() / a3[m.face_label == k].sum()) for k in (SIDE, END, CRACK)}
    for k in (END, CRACK):
        # within 15 %: shrinkage and the stem form stretch the surface, not the UVs
        assert abs(dens[k] / dens[SIDE] / float(density(k)) - 1.0) < 0.15, dens
    assert dens[END] > 2.0 * dens[SIDE] and dens[SIDE] > 1.5 * dens[CRACK]


@pytest.mark.parametrize("species, diameter, length, years, seed", [
    ("white_oak", 0.45, 1.5, 8.0, 21), ("norway_spruce", 0.32, 1.2, 4.0, 7),
    ("sugi", 0.6, 3.0, 10.0, 4), ("karamatsu", 0.15, 0.5, 1.0, 2)])
def test_texel_density_as_designed_over_a_sweep(species, diameter, length, years, seed):
    """The per-label densities over species, sizes, ages and seeds (a synthetic
    cracked state, the species' stem form): end grain and crack walls at their
    design ratio to the side within 15 %."""
    from synthetic_simulation import synthetic_result
    from woodgen import Spec
    from woodgen.mesh import build_section_mesh
    from woodgen.mesh.uvatlas import density

    spec = Spec(species=species, diameter=diameter, length=length, years=years, seed=seed,
                nodes=2000, sections=1)
    res = synthetic_result(spec, n_cracks=4)
    m = build_section_mesh(res, len(res.states) - 1, spec)
    v, f = m.vertices, m.faces
    a3 = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    a2 = _uv_area(m.uv.astype(float), f)
    dens = {k: np.sqrt(a2[m.face_label == k].sum() / a3[m.face_label == k].sum()) for k in (SIDE, END, CRACK)}
    for k in (END, CRACK):
        assert abs(dens[k] / dens[SIDE] / float(density(k)) - 1.0) < 0.15, (k, dens)


def _lightness(ts):
    return ap.srgb_to_lab(ts.base_color.astype(float) / 255.0)[..., 0]


def _island_pixels(m, key, size):
    isl = m.meta["atlas"].island(key)
    c0, c1 = int(isl.offset[0] * size) + 2, int((isl.offset[0] + isl.size[0]) * size) - 2
    r1, r0 = size - int(isl.offset[1] * size) - 2, size - int((isl.offset[1] + isl.size[1]) * size) + 2
    return slice(r0, r1), slice(c0, c1), isl


def test_end_grain_shows_growth_rings(synth, meshes, baked):
    """Along a radius of the end face the lightness swings once per growth ring:
    counted crossings of its mean within 30 % of the lattice's ring count."""
    m, ts = meshes[0], baked[0]  # fresh wood: the rings' colour contrast alone
    lat = synth.lattice
    isl = m.meta["atlas"].island(("end", 1))
    diameter = 2 * lat.outer_radius
    pith = m.meta["pith"]
    r = np.linspace(0.05, 0.9, 400) * lat.outer_radius
    pts = pith + np.c_[r, np.zeros_like(r)] * np.array([[np.cos(0.4), 0.0]]) + np.c_[np.zeros_like(r), r * np.sin(0.4)]
    uv = isl.offset + (pts / diameter + 0.5 - isl.raw_min) * isl.scale
    cols = np.clip((uv[:, 0] * SIZE).astype(int), 0, SIZE - 1)
    rows = np.clip(((1 - uv[:, 1]) * SIZE).astype(int), 0, SIZE - 1)
    L = _lightness(ts)[rows, cols]
    trend = np.convolve(L, np.ones(25) / 25, mode="same")  # heartwood/sapwood step out
    d = (L - trend)[15:-15]
    crossings = np.sum(np.diff(np.sign(d)) != 0) / 2
    rings = (lat.ring_index.max() + 1) * 0.85 * (1 - 30 / 400)
    assert 0.7 * rings <= crossings <= 1.3 * rings, (crossings, rings)
    assert L.max() - L.min() > 5  # earlywood/latewood contrast, L*


def test_cracks_darker_and_sides_age_for_years(meshes, baked):
    last = meshes[-1]
    L = _lightness(baked[-1])
    lab = np.zeros((SIZE, SIZE), int) - 1
    # which label each texel shows
    _, cov_side = rasterise(last.uv[last.faces[last.face_label == SIDE]].astype(float), np.zeros(((last.face_label == SIDE).sum(), 3, 1)), SIZE)
    _, cov_crack = rasterise(last.uv[last.faces[last.face_label == CRACK]].astype(float), np.zeros(((last.face_label == CRACK).sum(), 3, 1)), SIZE)
    lab[cov_side > 0] = SIDE
    lab[cov_crack > 0] = CRACK
    assert np.median(L[lab == CRACK]) < np.median(L[lab == SIDE]) - 5
    # the side's mean lightness falls Section by Section over ten years (greying,
    # then darkening), and relief (normal-map tilt) grows
    side_L, tilt = [], []
    for m, ts in zip(meshes, baked):
        rr, cc, _ = _island_pixels(m, ("side",), SIZE)
        side_L.append(float(_lightness(ts)[rr, cc].mean()))
        n = ts.normal[rr, cc].astype(float) / 255 * 2 - 1
        tilt.append(float(np.hypot(n[..., 0], n[..., 1]).mean()))
    times = [m.time for m in meshes]
    assert times[-1] == pytest.approx(10.0)
    assert np.all(np.diff(side_L) < 0), side_L
    # the later years still change: from year ~6.7 to 10 the side darkens by > 2 L*
    assert side_L[-3] - side_L[-1] > 2.0, side_L
    assert tilt[-1] > 1.5 * tilt[1], tilt


def test_maps_are_valid_and_deterministic(synth, meshes, baked):
    ts = baked[-1]
    assert ts.base_color.shape == (SIZE, SIZE, 3) and ts.base_color.dtype == np.uint8
    assert ts.roughness.shape == (SIZE, SIZE)
    n = ts.normal.astype(float) / 255 * 2 - 1
    assert np.all(n[..., 2] > 0)  # tangent-space normals face out of the surface
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=0.02)
    r = ts.roughness.astype(float) / 255
    assert 0.3 <= r.min() and r.max() <= 1.0
    again = bake(meshes[-1], synth, SPEC, SIZE)
    for name in ("base_color", "roughness", "normal"):
        assert ts.png_bytes(name) == again.png_bytes(name)


def test_tangents_follow_the_uvs(meshes):
    m = meshes[-1]
    t = vertex_tangents(m)
    np.testing.assert_allclose(np.linalg.norm(t[:, :3], axis=1), 1.0, atol=1e-5)
    assert np.all(np.abs(np.einsum("ij,ij->i", t[:, :3], m.normals)) < 1e-4)
    assert set(np.unique(t[:, 3])) <= {-1.0, 1.0}
    # on the side, u runs around the log: the tangent is perpendicular to its axis
    side = m.vertex_label == SIDE
    assert np.abs(t[side, 0]).max() < 0.05


def _end_texels_by_edge_distance(m, size):
    """(rows, cols, distance to the outline m) of the +X end island's texels
    that lie inside the section outline."""
    isl = m.meta["atlas"].island(("end", 1))
    diameter = m.meta["diameter"]
    rr, cc = np.mgrid[0:size, 0:size]
    uv = np.c_[(cc.ravel() + 0.5) / size, 1.0 - (rr.ravel() + 0.5) / size]
    inside_isl = np.all((uv >= isl.offset) & (uv <= isl.offset + isl.size), axis=1)
    uv, rr, cc = uv[inside_isl], rr.ravel()[inside_isl], cc.ravel()[inside_isl]
    p = (isl.to_raw(uv) - 0.5) * diameter  # section coordinates
    o = np.asarray(m.meta["outline"], float)
    a, b = o, np.roll(o, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("pij,ij->pi", p[:, None] - a[None], ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    d = np.linalg.norm(p[:, None] - (a[None] + t[..., None] * ab[None]), axis=2).min(axis=1)
    pith = m.meta["pith"]
    inside = np.hypot(*(p - pith).T) < np.hypot(*(o - pith).T).mean()
    return rr[inside], cc[inside], d[inside]


@pytest.mark.slow
def test_arrises_and_check_edges_round_and_darken_with_age(synth, meshes, baked):
    """The end face's arris: at 10 years its normal map tilts over the outer
    2 mm (a rounded edge) and the edge band is darker than the face inside; a
    one-year-old arris is sharper (less tilt). Along the side's check mouths the
    darkening is a continuous line (no specks of point-sampled slits)."""
    from dataclasses import replace

    from woodgen.appearance.textures import edge_radius

    old = meshes[-1]
    young = replace(old, time=1.0)
    tilt, dark = {}, {}
    for name, m, ts in (("old", old, baked[-1]), ("young", young, bake(young, synth, SPEC, SIZE))):
        rr, cc, d = _end_texels_by_edge_distance(m, SIZE)
        n = ts.normal[rr, cc].astype(float) / 255 * 2 - 1
        t = np.hypot(n[:, 0], n[:, 1])
        rim, inner = d < 0.6 * edge_radius(m.time), (d > 10e-3) & (d < 20e-3)
        assert rim.sum() > 50 and inner.sum() > 500
        tilt[name] = (float(t[rim].mean()), float(t[inner].mean()))
        L = _lightness(ts)[rr, cc]
        dark[name] = float(np.median(L[inner]) - np.median(L[d < 1e-3]))
    assert edge_radius(10.0) > 3 * edge_radius(1.0)
    assert tilt["old"][0] > 3 * tilt["old"][1], tilt  # the rounded rim tilts
    assert tilt["old"][0] > 1.5 * tilt["young"][0], tilt
    assert dark["old"] > 2.0 and dark["young"] > 1.0, dark  # L*
    print("arris tilt (rim, inside) and darkening", tilt, dark)
    # the side along each check's mouth: a dark line without gaps
    L = _lightness(baked[-1])
    rs, cs, _ = _island_pixels(old, ("side",), SIZE)
    ref = np.median(L[rs, cs])
    f = old.faces[old.face_label == SIDE]
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    key, cnt = np.unique(e, axis=0, return_counts=True)
    bnd = key[cnt == 1]
    raw = old.meta["uv_raw"]
    x0 = old.vertices[bnd[:, 0], 0]
    interior = (np.abs(x0) < 0.35 * SPEC.length) & (raw[bnd[:, 0], 0] > 1e-9) & (raw[bnd[:, 0], 0] < 1 - 1e-9)
    pts = old.uv[bnd[interior]].mean(axis=1)  # midpoints of mouth edges, away from the ends
    assert len(pts) > 20
    rows = np.clip(((1 - pts[:, 1]) * SIZE).astype(int), 0, SIZE - 1)
    cols = np.clip((pts[:, 0] * SIZE).astype(int), 0, SIZE - 1)
    near = np.array([L[r - 1:r + 2, c - 1:c + 2].min() for r, c in zip(rows, cols)])
    assert np.mean(near < ref - 3.0) > 0.95, (np.mean(near < ref - 3.0), ref)


def test_side_weathering_checks_grow_with_age(meshes, baked):
    """The side's small weathering checks: none on fresh wood, more and wider
    (thin texels much darker than their neighbourhood) as the years pass."""
    from scipy import ndimage

    from woodgen.appearance.textures import weather_checks

    assert weather_checks(0.0) == (0.0, 0.0)
    counts = []
    for m, ts in zip(meshes, baked):
        rr, cc, _ = _island_pixels(m, ("side",), SIZE)
        L = _lightness(ts)[rr, cc]
        local = ndimage.median_filter(L, size=(1, 9))  # across the grain
        counts.append(float(np.mean(L < local - 6.0)))
    print("side texels in a weathering check, by Section", [round(c, 4) for c in counts])
    assert counts[0] < 0.002, counts
    assert counts[-1] > 3 * max(counts[1], 1e-4) and counts[-1] > 0.01, counts
