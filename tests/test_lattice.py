"""The cross-section lattice: counts, geometry, rings, wood zones, determinism."""

import numpy as np
import pytest

from woodgen import load_species, species_keys
from woodgen.simulation.lattice import build_lattice


@pytest.fixture(scope="module")
def hinoki():
    return load_species("hinoki")


@pytest.fixture(scope="module")
def lat(hinoki):
    return build_lattice(hinoki, 0.3, 20_000, seed=1)


@pytest.mark.parametrize("nodes", [2_000, 5_000, 20_000, 100_000])
@pytest.mark.parametrize("diameter", [0.1, 0.3, 0.8])
def test_node_count_within_budget(hinoki, nodes, diameter):
    lat = build_lattice(hinoki, diameter, nodes, seed=3)
    assert abs(lat.n_nodes - nodes) <= 0.1 * nodes


def test_springs_valid(lat):
    i, j = lat.springs.T
    assert np.all(i < j)
    assert np.all(lat.rest_length > 0)
    assert len(np.unique(lat.springs, axis=0)) == lat.n_springs
    # no dangling nodes: every node is on a spring and a triangle
    assert np.all(np.bincount(lat.springs.ravel(), minlength=lat.n_nodes) >= 2)
    assert np.all(np.bincount(lat.triangles.ravel(), minlength=lat.n_nodes) >= 1)


def _signed_area(pos, tri):
    a, b, c = pos[tri[:, 0]], pos[tri[:, 1]], pos[tri[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def test_planar_triangulation_covers_disc(lat):
    area = _signed_area(lat.positions, lat.triangles)
    assert np.all(area > 0), "every triangle counter-clockwise, none degenerate"
    # Euler characteristic of a triangulated disc: V - E + F = 1.
    assert lat.n_nodes - lat.n_springs + len(lat.triangles) == 1
    # Each spring borders one (outline) or two (interior) triangles.
    tri = lat.triangles
    e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    assert counts.max() == 2 and len(counts) == lat.n_springs
    # Positive areas summing to the outline polygon's area: no overlaps, no holes.
    b = lat.positions[lat.boundary]
    poly = 0.5 * np.sum(b[:, 0] * np.roll(b[:, 1], -1) - np.roll(b[:, 0], -1) * b[:, 1])
    assert area.sum() == pytest.approx(poly, rel=1e-9)
    assert poly == pytest.approx(np.pi * lat.outer_radius**2, rel=0.02)
    assert (counts == 1).sum() == len(lat.boundary)


def test_boundary_is_outline(lat):
    r = np.hypot(*lat.positions[lat.boundary].T)
    assert np.all(np.abs(r / lat.outer_radius - 1) < 0.03)
    ang = np.unwrap(np.arctan2(lat.positions[lat.boundary, 1], lat.positions[lat.boundary, 0]))
    assert np.all(np.diff(ang) > 0), "outline counter-clockwise"


def test_no_crossing_springs_small(hinoki):
    """Brute-force segment intersection on a small lattice."""
    lat = build_lattice(hinoki, 0.2, 2_000, seed=5)
    p, s = lat.positions, lat.springs
    a, b = p[s[:, 0]], p[s[:, 1]]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    crossings = 0
    for k in range(len(s)):
        cand = np.flatnonzero(np.all(lo <= hi[k], axis=1) & np.all(hi >= lo[k], axis=1))
        cand = cand[(cand > k)]
        share = np.isin(s[cand], s[k]).any(axis=1)
        cand = cand[~share]
        if not len(cand):
            continue

        def orient(p0, p1, q):
            return np.sign((p1[0] - p0[0]) * (q[:, 1] - p0[1]) - (p1[1] - p0[1]) * (q[:, 0] - p0[0]))

        o1, o2 = orient(a[k], b[k], a[cand]), orient(a[k], b[k], b[cand])
        o3 = np.sign((b[cand, 0] - a[cand, 0]) * (a[k, 1] - a[cand, 1]) - (b[cand, 1] - a[cand, 1]) * (a[k, 0] - a[cand, 0]))
        o4 = np.sign((b[cand, 0] - a[cand, 0]) * (b[k, 1] - a[cand, 1]) - (b[cand, 1] - a[cand, 1]) * (b[k, 0] - a[cand, 0]))
        crossings += int(np.sum((o1 * o2 < 0) & (o3 * o4 < 0)))
    assert crossings == 0


@pytest.mark.parametrize("key", ["hinoki", "douglas_fir", "norway_spruce"])
def test_ring_count(key):
    sp = load_species(key)
    lat = build_lattice(sp, 0.3, 20_000, seed=2)
    expected = 0.3 / (2 * sp.ring_width)
    assert abs(lat.n_rings - expected) <= 0.15 * expected
    assert len(np.unique(lat.ring_index)) >= 0.8 * lat.n_rings


@pytest.mark.slow
def test_latewood_cells_smaller(hinoki):
    lat = build_lattice(hinoki, 0.3, 200_000, seed=1)
    inner = lat.radius_norm < 0.98
    assert lat.node_area[inner & lat.latewood].mean() < 0.8 * lat.node_area[inner & ~lat.latewood].mean()
    lw = lat.latewood[lat.springs].all(axis=1)
    ew = ~lat.latewood[lat.springs].any(axis=1)
    assert lat.rest_length[lw].mean() < lat.rest_length[ew].mean()
    # The latewood share of the cross-section's area matches the species figure.
    share = lat.node_area[inner & lat.latewood].sum() / lat.node_area[inner].sum()
    # (rows are discrete: a few per ring at this resolution, so +-0.1)
    assert share == pytest.approx(hinoki.latewood_fraction, abs=0.1)


def test_heartwood_fraction(lat, hinoki):
    r_hw = lat.radius[lat.heartwood].max() / lat.outer_radius
    r_sw = lat.radius[~lat.heartwood].min() / lat.outer_radius
    assert r_hw < hinoki.heartwood_fraction <= r_sw + 1e-9
    area_share = lat.node_area[lat.heartwood].sum() / lat.node_area.sum()
    assert area_share == pytest.approx(hinoki.heartwood_fraction**2, abs=0.05)


def test_spring_properties(lat, hinoki):
    # Radial springs are stiffer than tangential ones (E_R > E_T in softwoods).
    radial = lat.cos2_theta > 0.9
    tangential = lat.cos2_theta < 0.1
    assert radial.sum() > 0.1 * lat.n_springs and tangential.sum() > 0.1 * lat.n_springs
    assert np.median(lat.stiffness[radial]) > np.median(lat.stiffness[tangential])
    assert np.all(lat.break_strain > 0) and np.all(np.isfinite(lat.break_strain))
    sp = lat.springs
    early_sap = ~lat.latewood[sp].any(axis=1) & ~lat.heartwood[sp].any(axis=1)
    late_heart = lat.latewood[sp].all(axis=1) & lat.heartwood[sp].all(axis=1)
    # Strength (break strain times modulus) is lower in earlywood sapwood.
    strength = lat.break_strain * lat.stiffness
    assert np.median(strength[early_sap]) < np.median(strength[late_heart])
    # Random strength: a broad distribution, not the lattice's symmetry.
    cv = np.std(lat.break_strain[radial & early_sap]) / np.mean(lat.break_strain[radial & early_sap])
    assert 0.1 < cv < 0.4
    # Radial direction: unit vectors pointing away from the pith.
    d = lat.positions - lat.pith
    outward = (d * lat.radial_dir).sum(axis=1)
    assert np.all(np.abs(np.hypot(*lat.radial_dir.T) - 1) < 1e-9)
    assert np.mean(outward[lat.radius_norm > 0.05] > 0) > 0.999


def test_irregular_rings(lat):
    # Pith off centre, rings not circles: the outline's radius varies with angle.
    assert np.hypot(*lat.pith) > 0.01 * lat.outer_radius
    r = np.hypot(*lat.positions[lat.boundary].T)
    assert r.std() / r.mean() > 1e-3


def test_ring_boundary_strength(hinoki):
    weak = build_lattice(hinoki, 0.3, 5_000, seed=1, ring_boundary_strength=0.3)
    sound = build_lattice(hinoki, 0.3, 5_000, seed=1)
    x = sound.crosses_ring
    assert x.any()
    np.testing.assert_allclose(weak.break_strain[x], 0.3 * sound.break_strain[x])
    np.testing.assert_array_equal(weak.break_strain[~x], sound.break_strain[~x])


def test_deterministic(hinoki):
    a = build_lattice(hinoki, 0.3, 10_000, seed=7)
    b = build_lattice(hinoki, 0.3, 10_000, seed=7)
    c = build_lattice(hinoki, 0.3, 10_000, seed=8)
    for name in ("positions", "springs", "triangles", "break_strain", "stiffness", "ring_index"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.n_nodes != c.n_nodes or not np.array_equal(a.positions, c.positions)
    assert not np.allclose(a.break_strain[: min(a.n_springs, c.n_springs)],
                           c.break_strain[: min(a.n_springs, c.n_springs)])


@pytest.mark.parametrize("key", species_keys())
def test_every_species_builds(key):
    lat = build_lattice(load_species(key), 0.3, 3_000, seed=1)
    assert abs(lat.n_nodes - 3000) < 300
