"""The UV atlas and the baked textures: islands that do not overlap, texel
densities within 2x, growth rings on the end grain, darker cracks, weathering
that keeps changing for years, a normal map of the relief, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from woodgen import Spec
from woodgen import appearance as ap
from woodgen.mesh import CRACK, END, SIDE, build_section_mesh, synthetic_result
from woodgen.textures import bake, rasterise, vertex_tangents

SPEC = Spec(nodes=4000, sections=6, seed=3, years=10.0)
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
    assert keys == {"side", "end", "crack"}
    assert sum(isl.key[0] == "end" for isl in atlas.islands) == 2
    # every face rasterised with its island's number: no texel is claimed twice
    ids = {isl.key: i for i, isl in enumerate(atlas.islands)}
    from woodgen.uvatlas import island_keys

    vk = island_keys(m.vertex_label, m.vertices[:, 0], m.meta["crack_id"], m.meta["wall_side"])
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


def test_texel_density_within_2x(meshes):
    m = meshes[-1]
    v, f = m.vertices, m.faces
    a3 = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    a2 = _uv_area(m.uv.astype(float), f)
    dens = {k: np.sqrt(a2[m.face_label == k].sum() / a3[m.face_label == k].sum()) for k in (SIDE, END, CRACK)}
    assert max(dens.values()) / min(dens.values()) <= 2.0 + 1e-6, dens
    assert dens[END] > 1.5 * dens[SIDE]  # end grain at twice the density, for the rings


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
