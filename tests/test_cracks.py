"""Crack grouping, ordering, identity and classification on synthetic cuts."""

import numpy as np
import pytest

from woodgen.cracks import CrackTracker
from woodgen.lattice import build_lattice
from woodgen.species import load_species


@pytest.fixture(scope="module")
def lat():
    return build_lattice(load_species("hinoki"), 0.3, 4000, 3)


@pytest.fixture(scope="module")
def tracker(lat):
    return CrackTracker(lat)


def _cut(lat, a, b):
    """Springs crossed by the segment a-b (a cut through the lattice)."""
    p, q = lat.positions[lat.springs[:, 0]], lat.positions[lat.springs[:, 1]]
    a, b = np.asarray(a, float), np.asarray(b, float)

    def orient(u, v, w):
        return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0])

    d1 = orient(p, q, a[None, :])
    d2 = orient(p, q, b[None, :])
    d3 = orient(a[None, :], b[None, :], p)
    d4 = orient(a[None, :], b[None, :], q)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def _polar(lat, r, phi):
    return lat.pith + r * np.array([np.cos(phi), np.sin(phi)])


def _run(tracker, lat, broken, section=1):
    bs = np.where(broken, section, -1).astype(np.int32)
    opening = np.where(broken, 1e-4, 0.0)
    return tracker.update(section, broken, bs, lat.positions, opening)


def test_radial_cut_from_bark_is_one_deep_radial_check(lat, tracker):
    R = lat.outer_radius
    phi = 0.7
    broken = _cut(lat, _polar(lat, 0.3 * R, phi), _polar(lat, 1.2 * R, phi))
    cracks = _run(tracker, lat, broken)
    assert len(cracks) == 1
    c = cracks[0]
    assert c.kind == "radial_check"
    assert c.reaches_surface
    assert set(c.springs.tolist()) == set(np.flatnonzero(broken).tolist())
    # mouth at the bark, tip inward: radius decreases along the polyline
    rad = np.hypot(*(c.polyline - lat.pith).T)
    assert rad[0] > 0.95 * R and rad[-1] < 0.4 * R
    assert np.corrcoef(np.arange(len(rad)), rad)[0, 1] < -0.95
    assert c.depth == pytest.approx(0.7 * R, abs=0.08 * R)
    assert c.length == pytest.approx(0.7 * R, rel=0.2)
    assert c.radial_fraction > 0.8


def test_short_cut_at_bark_is_surface_check(lat, tracker):
    R = lat.outer_radius
    broken = _cut(lat, _polar(lat, 0.9 * R, 2.0), _polar(lat, 1.2 * R, 2.0))
    (c,) = _run(tracker, lat, broken)
    assert c.kind == "surface_check"
    assert c.depth < 0.2 * R


def _ring_arc(lat, phi1, n):
    """Springs cut by an arc along the ring nearest half the radius, from angle 0 to
    phi1 in n chords; and that ring's radius."""
    r = lat.ring_radii[np.searchsorted(lat.ring_radii, 0.5 * lat.outer_radius)]
    arc = np.zeros(lat.n_springs, bool)
    angles = np.linspace(0.0, phi1, n)
    for a0, a1 in zip(angles[:-1], angles[1:]):
        arc |= _cut(lat, _polar(lat, r, a0), _polar(lat, r, a1 + 1e-3))
    return arc, r


def test_arc_along_a_ring_is_ring_shake(lat, tracker):
    broken, _ = _ring_arc(lat, 1.0, 12)
    cracks = _run(tracker, lat, broken)
    main = max(cracks, key=lambda c: len(c.springs))
    assert main.kind == "ring_shake"
    assert main.tangential_fraction > 0.6
    assert not main.reaches_surface


def test_ring_shake_joined_to_a_radial_check_is_two_cracks(lat, tracker):
    """A radial check from the bark that runs into an arc along a ring is one
    connected network; the arc is cut out as a ring shake of its own and the
    check stays a radial check (before: one crack, one kind for both)."""
    R = lat.outer_radius
    arc, r = _ring_arc(lat, 1.2, 14)
    check = _cut(lat, _polar(lat, r, 0.6), _polar(lat, 1.2 * R, 0.6))
    cracks = _run(tracker, lat, arc | check)
    shakes = [c for c in cracks if c.kind == "ring_shake"]
    others = [c for c in cracks if c.kind != "ring_shake"]
    assert len(shakes) >= 1 and len(others) >= 1
    shake = max(shakes, key=lambda c: len(c.springs))
    outer = max(others, key=lambda c: len(c.springs))
    assert outer.kind == "radial_check" and outer.reaches_surface and outer.radial_fraction > 0.6
    assert shake.tangential_fraction > 0.6 and not shake.reaches_surface
    # every broken spring is in exactly one crack, the arc's mostly in the shakes
    listed = np.concatenate([c.springs for c in cracks])
    assert len(listed) == len(set(listed.tolist())) == int((arc | check).sum())
    in_shakes = np.isin(np.flatnonzero(arc & ~check), np.concatenate([c.springs for c in shakes]))
    assert in_shakes.mean() > 0.8


def test_interior_crack_near_pith_is_heart_check(lat, tracker):
    R = lat.outer_radius
    broken = _cut(lat, _polar(lat, 0.02 * R, 4.0), _polar(lat, 0.35 * R, 4.0))
    (c,) = _run(tracker, lat, broken)
    assert c.kind == "heart_check"
    assert not c.reaches_surface


def test_ids_stable_and_older_id_survives_merge(lat, tracker):
    R = lat.outer_radius
    a = _cut(lat, _polar(lat, 0.55 * R, 1.0), _polar(lat, 1.2 * R, 1.0))      # section 1
    b = _cut(lat, _polar(lat, 0.2 * R, 1.0), _polar(lat, 0.45 * R, 1.0))      # section 2, separate
    bs = np.full(lat.n_springs, -1, np.int32)
    bs[a] = 1
    op = np.where(a | b, 1e-4, 0.0)
    c1 = tracker.update(1, a, bs, lat.positions, op)
    assert len(c1) == 1
    id_a = c1[0].id
    bs[b & (bs < 0)] = 2
    c2 = tracker.update(2, a | b, bs, lat.positions, op)
    assert len(c2) == 2
    assert id_a in [c.id for c in c2]
    # section 3 joins them: the merged crack keeps the older id
    join = _cut(lat, _polar(lat, 0.4 * R, 1.0), _polar(lat, 0.6 * R, 1.0)) & (bs < 0)
    bs[join] = 3
    c3 = tracker.update(3, a | b | join, bs, lat.positions, op)
    assert len(c3) == 1
    assert c3[0].id == id_a
    assert c3[0].opened_section == 1


def test_polyline_follows_deformed_positions_and_widths(lat, tracker):
    R = lat.outer_radius
    broken = _cut(lat, _polar(lat, 0.6 * R, 5.0), _polar(lat, 1.2 * R, 5.0))
    shift = np.array([0.01, -0.02])
    bs = np.where(broken, 1, -1).astype(np.int32)
    opening = np.where(broken, lat.radius_norm[lat.springs[:, 0]] * 1e-3, 0.0)
    (c,) = tracker.update(1, broken, bs, lat.positions + shift, opening)
    (c0,) = tracker.update(1, broken, bs, lat.positions, opening)
    assert np.allclose(c.polyline, c0.polyline + shift)
    assert len(c.width) == len(c.polyline)
    assert np.all(c.width > 0)
    assert c.width[0] > c.width[-1]   # this synthetic opening grows with radius


def test_preview_draws_the_three_thesis_patterns(lat, tracker):
    from types import SimpleNamespace

    from woodgen.preview import CRACK_COLOUR, crack_polygons, draw_state, to_pixels

    R = lat.outer_radius
    broken = _cut(lat, _polar(lat, 0.5 * R, 0.3), _polar(lat, 1.2 * R, 0.3))
    single = np.zeros(lat.n_springs, bool)
    single[np.flatnonzero(~broken)[lat.n_springs // 3]] = True
    cracks = _run(tracker, lat, broken | single)
    assert sorted(len(c.springs) == 1 for c in cracks) == [False, True]
    size = 400
    xy = to_pixels(lat.positions, R, size)
    opening = np.where(broken | single, 2e-3, 0.0)
    for c in cracks:
        polys = crack_polygons(lat, c, lat.positions, opening, 1000.0, xy)
        if len(c.springs) == 1:   # pattern 1: spring ends and midpoint +- width/2
            assert len(polys) == 1 and polys[0].shape == (4, 2)
        else:                     # pattern 3: a band through the midpoints
            assert polys[0].shape[0] == 2 * len(c.polyline)
    pair = SimpleNamespace(springs=cracks[0].springs[:2], polyline=None, width=None)
    (p2,) = crack_polygons(lat, pair, lat.positions, opening, 1000.0, xy)   # pattern 2
    assert p2.shape == (4, 2)
    state = SimpleNamespace(positions=lat.positions, cracks=cracks, opening=opening, moisture=None)
    img = np.asarray(draw_state(lat, state, size=size))
    dark = (img == np.array(CRACK_COLOUR)).all(axis=2)
    main = max(cracks, key=lambda c: len(c.springs))
    px = np.round(to_pixels(main.polyline, R, size)).astype(int)
    hits = dark[np.clip(px[:, 1], 0, size - 1), np.clip(px[:, 0], 0, size - 1)]
    assert hits.mean() > 0.8


def test_local_axis_matches_eigendecomposition():
    """The closed-form principal axis equals numpy's eigh, point by point, on two
    cracks that cross (each spring sees only its own crack's midpoints): the grid
    kernel and its blocked all-pairs numpy twin."""
    from woodgen import _kernels as K

    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 0.05, 300)
    line1 = np.stack([0.02 + t + 0.001 * rng.standard_normal(300),
                      0.5 * t + 0.001 * rng.standard_normal(300)], axis=1)  # a noisy line
    line2 = np.stack([0.045 - 0.5 * t + 0.001 * rng.standard_normal(300),
                      t + 0.001 * rng.standard_normal(300)], axis=1)        # crossing it
    mg = np.concatenate([line1, line2])
    group = np.repeat([0, 1], 300)
    ang = rng.uniform(0, 2 * np.pi, 600)
    radial = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    fallback = rng.uniform(size=600)
    win2 = 0.004 ** 2
    twin = K.local_axis_cos2_np(mg, group, win2, radial, fallback, block=64)
    both = K.local_axis_cos2(mg, group, win2, radial, fallback)
    for a in range(600):
        near = (((mg - mg[a]) ** 2).sum(axis=1) <= win2) & (group == group[a])
        q = mg[near] - mg[near].mean(axis=0)
        if near.sum() < 3:
            assert both[a] == fallback[a]
            continue
        axis = np.linalg.eigh(q.T @ q)[1][:, 1]
        want = float(axis @ radial[a]) ** 2
        assert abs(both[a] - want) < 1e-9
        assert abs(twin[a] - want) < 1e-9


def test_bfs_forest_matches_scipy_breadth_first_order():
    """The one-pass breadth-first trees equal scipy's, component by component:
    same visiting order, predecessors and hop counts (random forest of graphs)."""
    import scipy.sparse as sp
    from scipy.sparse import csgraph

    from woodgen import _kernels as K

    rng = np.random.default_rng(3)
    n = 400
    a = rng.integers(0, n, 500)
    b = np.minimum(a + rng.integers(1, 6, 500), n - 1)
    g = sp.coo_matrix((np.ones(500), (a, b)), shape=(n, n)).tocsr()
    g = (g + g.T).tocsr()
    g.sort_indices()
    ncomp, labels = csgraph.connected_components(g, directed=False)
    assert ncomp > 20  # several components, some singletons
    sources = np.array([rng.choice(np.flatnonzero(labels == c)) for c in range(ncomp)], dtype=np.int64)
    ip, ix = g.indptr.astype(np.int64), g.indices.astype(np.int64)
    order, pred, dist, offs = K.bfs_forest(ip, ix, sources)
    order2, pred2, dist2, offs2 = K.bfs_forest_np(ip, ix, sources)
    assert np.array_equal(order, order2) and np.array_equal(offs, offs2)
    assert np.array_equal(pred, pred2) and np.array_equal(dist, dist2)
    assert sorted(order.tolist()) == list(range(n))
    for c, s in enumerate(sources):
        bfs, pr = csgraph.breadth_first_order(g, int(s), directed=False, return_predecessors=True)
        assert np.array_equal(order[offs[c]:offs[c + 1]], bfs)
        assert np.array_equal(pred[bfs[1:]], pr[bfs[1:]])
