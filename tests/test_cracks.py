"""Crack grouping, ordering, identity and classification on synthetic cuts."""

import numpy as np
import pytest

from woodgen.simulation.cracks import CrackTracker
from woodgen.simulation.lattice import build_lattice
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


def _wedge(lat, broken, r_tip, phi, w0):
    """Node positions that open the radial cut at angle ``phi`` as a wedge: the
    nodes on one side of it beyond ``r_tip`` move by ``w(r) = w0 (r - r_tip) /
    (R - r_tip)`` along the cut's normal, the other side stays. Returns
    (positions, w as a function of radius)."""
    R = lat.outer_radius
    t = np.array([np.cos(phi), np.sin(phi)])
    n = np.array([-t[1], t[0]])
    d = lat.positions - lat.pith
    side = d @ n > 0

    def w(r):
        return w0 * np.clip((r - r_tip) / (R - r_tip), 0.0, None)

    r = d @ t
    pos = lat.positions + np.where(side & (r > r_tip), w(r), 0.0)[:, None] * n
    return pos, w


def test_width_is_the_flank_separation_of_an_imposed_wedge(lat, tracker):
    """A radial cut opened as a wedge (one flank moved along the cut's normal by a
    width growing linearly from 0 at the tip to w0 at the bark): the crack's width
    at each point of its polyline is the imposed opening there, whatever the
    springs' angles to the cut (their elongations, the former width, scatter by
    a factor of several), and a rigid motion of the whole section changes
    nothing (positions, not displacements, are measured)."""
    R = lat.outer_radius
    phi, r_tip, w0 = 5.0, 0.6 * R, 1e-3
    broken = _cut(lat, _polar(lat, r_tip, phi), _polar(lat, 1.2 * R, phi))
    pos, w = _wedge(lat, broken, r_tip, phi, w0)
    bs = np.where(broken, 1, -1).astype(np.int32)
    sp = lat.springs
    el = np.hypot(*(pos[sp[:, 1]] - pos[sp[:, 0]]).T) - lat.rest_length
    opening = np.where(broken, np.maximum(el, 0.0), 0.0)
    (c,) = tracker.update(1, broken, bs, pos, opening)
    assert len(c.width) == len(c.polyline)
    ps = c.springs[c.path]
    mid0 = 0.5 * (lat.positions[sp[ps, 0]] + lat.positions[sp[ps, 1]])
    r = np.hypot(*(mid0 - lat.pith).T)
    assert np.allclose(c.width, w(r), rtol=0.0, atol=0.05 * w0), np.c_[c.width, w(r)] * 1e3
    # widest at the mouth, at the bark: there the imposed opening is w(r_bark), the
    # bark's distance from the pith along the cut (w0 only for a centred pith; the
    # growth field sets the pith off the centre)
    d = lat.positions - lat.pith
    t = np.array([np.cos(phi), np.sin(phi)])
    along, across = d @ t, d @ np.array([-t[1], t[0]])
    r_bark = along[np.abs(across) < 2.0 * lat.rest_length.mean()].max()
    assert r_bark > 0.8 * R and r[0] > r_bark - 3.0 * lat.rest_length.mean()
    assert c.width[0] > 0.9 * w(r_bark) and c.width[-1] < 0.25 * w0
    # the former width, each spring's elongation, is the opening times a cosine
    assert np.max(np.abs(opening[ps] - w(r))) > 0.3 * w0
    # a rigid motion: rotate the section by 0.4 rad about the pith and shift it
    rot = np.array([[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]])
    moved = (pos - lat.pith) @ rot.T + lat.pith + np.array([0.01, -0.02])
    (c2,) = tracker.update(1, broken, bs, moved, opening)
    assert np.allclose(c2.polyline, (c.polyline - lat.pith) @ rot.T + lat.pith + np.array([0.01, -0.02]))
    assert np.allclose(c2.width, c.width, rtol=1e-9, atol=1e-12)
    # the flanks closed (no displacement): width 0
    (c0,) = tracker.update(1, broken, bs, lat.positions, opening)
    assert np.all(c0.width < 1e-15)


def test_preview_draws_the_three_thesis_patterns(lat, tracker):
    from types import SimpleNamespace

    from woodgen.tools.preview import CRACK_COLOUR, crack_polygons, draw_state, to_pixels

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
    import twins.simulation as T
    from woodgen.simulation import _crack_kernels as CK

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
    twin = T.local_axis_cos2_np(mg, group, win2, radial, fallback, block=64)
    both = CK.local_axis_cos2(mg, group, win2, radial, fallback)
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

    import twins.simulation as T
    from woodgen.simulation import _crack_kernels as CK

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
    order, pred, dist, offs = CK.bfs_forest(ip, ix, sources)
    order2, pred2, dist2, offs2 = T.bfs_forest_np(ip, ix, sources)
    assert np.array_equal(order, order2) and np.array_equal(offs, offs2)
    assert np.array_equal(pred, pred2) and np.array_equal(dist, dist2)
    assert sorted(order.tolist()) == list(range(n))
    for c, s in enumerate(sources):
        bfs, pr = csgraph.breadth_first_order(g, int(s), directed=False, return_predecessors=True)
        assert np.array_equal(order[offs[c]:offs[c + 1]], bfs)
        assert np.array_equal(pred[bfs[1:]], pr[bfs[1:]])


# --- Width on a real simulation: the flank separation, smooth along the crack --------


@pytest.fixture(scope="module")
def run(default_run_3000):
    """Default preset (hinoki, moisture schedule), 3,000 nodes x 12 Sections
    (conftest's session run, shared with test_simulation)."""
    return default_run_3000


@pytest.fixture(scope="module")
def run_debarked(debarked_run_3000):
    """``run`` debarked (``bark='off'``; conftest's session run, shared with
    test_simulation): the first year's V-shaped surface checks and the widths
    measured against the flank separation are those of the bare side, whose checks
    open from the first Section (in bark no check reaches the surface in Section 1)."""
    return debarked_run_3000


def _jumps(cracks):
    """Relative jumps |w[i+1] - w[i]| / max(w[i], w[i+1]) between neighbouring
    points of every crack (pairs where both are 0 left out)."""
    out = []
    for c in cracks:
        a, b = c.width[1:], c.width[:-1]
        m = np.maximum(a, b)
        out.append(np.abs(a - b)[m > 0] / m[m > 0])
    return np.concatenate(out) if out else np.zeros(0)


def test_width_nonnegative_and_smooth_along_the_crack(run):
    """Widths are >= 0, one per polyline point, and change little between
    neighbouring points: the median relative jump is under 0.15 (measured 0.09 at
    the last Section, 0.08-0.12 in Sections 2-12). The broken springs'
    elongations, the former width, jump by 0.56 on the same cracks (0.54 on the
    default 10,000-node log)."""
    for st in run.states[1:]:
        for c in st.cracks:
            assert len(c.width) == len(c.polyline)
            assert np.all(np.isfinite(c.width)) and np.all(c.width >= 0.0)
    last = run.states[-1]
    assert np.median(_jumps(last.cracks)) < 0.15
    pooled = np.concatenate([_jumps(st.cracks) for st in run.states[2:]])
    assert np.median(pooled) < 0.15
    # the elongations the width replaced are far rougher on the same cracks
    class _Old:
        def __init__(self, c):
            self.width = last.opening[c.springs[c.path]].astype(float)
    assert np.median(_jumps([_Old(c) for c in last.cracks])) > 0.3


def _outer_third(c):
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(c.polyline, axis=0).T))])
    return s[np.argmax(c.width)] <= s[-1] / 3.0


def test_surface_checks_are_widest_at_the_bark(run_debarked):
    """While the shell dries (the first year: the outer wood in tension) surface
    checks are V-shaped: width at the mouth >= width at the tip in at least 80 %
    of them (measured 16 of the 18 of 3 points or more in Sections 1-2). Later the seasons swell the shell and close many mouths (width 0 at the
    bark, open below, as the flank positions give); the main check (the widest
    crack reaching the bark) is widest at the mouth end in every Section: mouth
    >= tip and its widest point within the outer third of its length."""
    run = run_debarked
    v = []
    for st in run.states[1:]:
        if st.time <= 1.0:
            v += [c.width[0] >= c.width[-1] for c in st.cracks
                  if c.kind == "surface_check" and len(c.width) >= 3 and c.width.max() > 0]
        main = max((c for c in st.cracks if c.reaches_surface), key=lambda c: c.width.max())
        assert main.width[0] >= main.width[-1], st.index
        assert _outer_third(main), st.index
    assert len(v) >= 10 and np.mean(v) >= 0.8, v


def test_in_bark_the_surface_checks_open_later_and_are_widest_at_the_bark(run, run_debarked):
    """The default log, in bark: the first check to reach the surface opens later
    than on the debarked log (the bark slows the side's drying), and from then on
    the main check is wider at the mouth than at the tip in every Section. (Its
    widest point is not always in its outer third as on the debarked log: at
    Section 8 of this run it is deeper.)"""
    def first_surface(res):
        return next(st.index for st in res.states[1:] if any(c.reaches_surface for c in st.cracks))

    k = first_surface(run)
    assert k > first_surface(run_debarked)
    for st in run.states[k:]:
        main = max((c for c in st.cracks if c.reaches_surface), key=lambda c: c.width.max())
        assert main.width[0] >= main.width[-1], st.index


def _flank_separation(lat, pos, broken, c, i, offset=2.0):
    """The flank separation at point i of crack c, computed independently of
    woodgen.simulation.cracks: the crack's normal from the chord of its green polyline over
    +-2 points; each flank's motion an affine least-squares fit x = F (X - q) + x_q
    over the nodes within 1.5 spacings of the material point q, ``offset``
    spacings off the crack line, that intact springs join to the node nearest q
    (one piece of wood); the width is the normal component of
    x_qB - x_qA - F (q_B - q_A), F the mean of the two fits."""
    import scipy.sparse as ssp
    from scipy.sparse import csgraph

    sp = float(lat.meta["spacing"])
    s = lat.springs
    ps = c.springs[c.path]
    m0 = 0.5 * (lat.positions[s[ps, 0]] + lat.positions[s[ps, 1]])
    t = m0[min(i + 2, len(ps) - 1)] - m0[max(i - 2, 0)]
    t = t / np.hypot(*t)
    n0 = np.array([-t[1], t[0]])
    fits = []
    for side in (-1.0, 1.0):
        q = m0[i] + side * offset * sp * n0
        dist = np.hypot(*(lat.positions - q).T)
        ball = dist < 1.5 * sp
        ok = ~broken & ball[s[:, 0]] & ball[s[:, 1]]
        g = ssp.coo_matrix((np.ones(ok.sum()), (s[ok, 0], s[ok, 1])), shape=(lat.n_nodes,) * 2)
        _, lab = csgraph.connected_components(g, directed=False)
        piece = np.flatnonzero(ball & (lab == lab[int(np.argmin(dist))]))
        a = np.c_[lat.positions[piece] - q, np.ones(len(piece))]
        coef = np.linalg.lstsq(a, pos[piece], rcond=None)[0]
        fits.append((q, coef[:2].T, coef[2]))
    (qa, fa, xa), (qb, fb, xb) = fits
    f = 0.5 * (fa + fb)
    n = np.linalg.inv(f).T @ n0
    n /= np.hypot(*n)
    return max(float(n @ (xb - xa - f @ (qb - qa))), 0.0)


def test_width_equals_the_flank_separation_from_node_positions(run_debarked):
    """At every point of the three widest cracks of the last Section the width
    matches the flank separation computed independently from the node positions
    (:func:`_flank_separation`: another normal, affine fits instead of the
    intact triangles' gradients, no smoothing): median difference under 6 % of
    the crack's widest opening and 80 % of the points within 15 % (measured 3 %
    and 90 %; the rest are points where one of the two estimates samples a
    flank on another crack or across a sharp bend)."""
    run = run_debarked
    lat = run.lattice
    st = run.states[-1]
    pos = st.positions.astype(float)
    rel = []
    for c in sorted(st.cracks, key=lambda c: -c.width.max())[:3]:
        assert c.width.max() > 2e-4
        for i in range(len(c.width)):
            rel.append(abs(_flank_separation(lat, pos, st.broken, c, i) - c.width[i]) / c.width.max())
    rel = np.array(rel)
    assert len(rel) >= 40
    assert np.median(rel) < 0.06, np.median(rel)
    assert np.mean(rel < 0.15) >= 0.8, np.mean(rel < 0.15)


def test_opening_area_matches_the_springs_openings(run):
    """The opening area (trapezoid integral of width along the polyline,
    :func:`woodgen.mesh.crack_volumes.crack_opening_area`) against an independent physical
    measure: the sum over the broken springs of opening (elongation) x facet (the
    spring's share of crack surface, ``Lattice.facet``). For a crack opening by w
    normal to itself, a spring at angle theta to the normal elongates by
    w cos(theta) and its facet spans facet cos(theta) of the crack's length, so
    the sum is the integral of w along the crack's true length. The polyline
    zig-zags between spring midpoints (1.15-1.25x the true length), and the
    sum also counts side branches the polyline leaves out, so the ratio is stated
    as 1.0-1.8 (measured 1.29-1.46 in Sections 2-12 of this run, 1.43 and 1.48 at
    the last Section of the default 10,000-node hinoki and of the 0.32 m Norway
    spruce over 4 years; the former width, the elongations along the polyline,
    gave 1.13 and 1.09 there)."""
    from woodgen.mesh.crack_volumes import crack_opening_area

    lat = run.lattice
    for st in run.states[2:]:
        area = sum(crack_opening_area(c) for c in st.cracks)
        b = np.flatnonzero(st.broken)
        springs = float((st.opening[b] * lat.facet[b]).sum())
        assert 1.0 <= area / springs <= 1.8, (st.index, area / springs)
    # crack by crack, for the cracks with a visible opening (1.03-1.52 measured)
    for c in st.cracks:
        if len(c.width) >= 8 and crack_opening_area(c) > 2e-6:
            own = float((st.opening[c.springs] * lat.facet[c.springs]).sum())
            assert 0.8 <= crack_opening_area(c) / own <= 2.0, (c.id, crack_opening_area(c) / own)


def test_widths_are_deterministic(run):
    """The same state gives bit-identical widths, from a fresh tracker or again."""
    lat = run.lattice
    st = run.states[-1]
    args = (st.index, st.broken, run.break_section, st.positions.astype(float), st.opening.astype(float))
    a = CrackTracker(lat).update(*args)
    t = CrackTracker(lat)
    t.update(*args)
    b = t.update(*args)
    assert [c.id for c in a] == [c.id for c in b] == [c.id for c in st.cracks]
    for x, y, z in zip(a, b, st.cracks):
        assert np.array_equal(x.width, y.width)
        assert np.allclose(x.width, z.width, rtol=1e-5, atol=1e-9)   # positions stored as float32 or 64


def test_cracks_are_a_stage_of_their_own():
    """simulate(classify=False) leaves every state's cracks to the cracks stage;
    cracks.classify fills them, the same cracks simulate's default gives."""
    from woodgen import Spec, simulate
    from woodgen.simulation.cracks import classify

    spec = Spec(nodes=2000, sections=3, years=1.0, seed=4)
    bare = simulate(spec, classify=False)
    assert all(st.cracks is None for st in bare.states)
    assert classify(bare) is bare
    full = simulate(spec)
    assert len(full.cracks) > 0
    for a, b in zip(bare.states, full.states):
        assert [(c.id, c.kind, c.opened_section) for c in a.cracks] == [(c.id, c.kind, c.opened_section) for c in b.cracks]
        for ca, cb in zip(a.cracks, b.cracks):
            np.testing.assert_array_equal(ca.width, cb.width)
            np.testing.assert_array_equal(ca.springs, cb.springs)
