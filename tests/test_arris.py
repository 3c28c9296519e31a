"""The arris rounded in the mesh as the log weathers (woodgen.mesh.arris).

On real simulations (small node counts, 3 Sections), both topologies, straight
logs (no stem form, so the mesh is the straight frame) and one with the species'
default form:

* the side's end row is pulled back from the outline by the model's radius at
  every Section (within 3 % + 20 micrometres), at every angle; the side's points
  in the round lie on the quarter circle of that radius tangent to side and end
  face (where the radius is at least AXIAL_FLOOR of the row extent);
* 0 (square) at Section 0 of the fresh-cut log; the mean radius grows with age;

* the length stays; the volume drops by the model's fillet volume (10 %);
* the map itself (no simulation): its Jacobian determinant positive over random
  points of the corner region (injective, orientation kept).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from woodgen import Spec
from woodgen.mesh import CRACK, END, SIDE, build_meshes
from woodgen.mesh.arris import AXIAL_FLOOR, Arris, _variation, resolve_arris
from woodgen.mesh.geometry import to_plane

# (species, diameter m, length m, years, seed, arris_rate mm/yr or None, straight)
CASES = [
    ("norway_spruce", 0.3, 1.0, 10.0, 3, 1.0, True),
    ("white_oak", 0.45, 1.5, 8.0, 21, None, True),
    ("sugi", 0.2, 0.8, 6.0, 5, 0.6, False),
]
STRAIGHT = dict(taper=0.0, ovality=1.0, sweep=0.0, flare=0.0)

_CACHE: dict = {}


def _spec(case, **kw):
    sp, d, L, y, seed, rate, straight = case
    extra = dict(STRAIGHT) if straight else {}
    extra.update(kw)
    # debarked: the side's end rows, the turned faces against the unrounded wood
    # (_unrounded rebuilds the wood only) and the fillet volume are the wood's; the
    # arris under the default log's bark is not measured here
    extra.setdefault("bark", "off")
    return Spec(species=sp, diameter=d, length=L, years=y, seed=seed, nodes=2000, sections=3,
                arris_rate=rate, **extra)


def _get(case, topology):
    if case not in _CACHE:
        simulation = pytest.importorskip("woodgen.simulation")
        spec = _spec(case)
        _CACHE[case] = {"spec": spec, "result": simulation.simulate(spec)}
    got = _CACHE[case]
    if topology not in got:
        got[topology] = build_meshes(got["result"], got["spec"], topology)
    return got


@pytest.fixture(scope="module", autouse=True)
def _drop_cache():
    yield
    _CACHE.clear()


def _model(got, years):
    return resolve_arris(got["spec"], years)


def _side_end_rows(m, L):
    """Plane points, angle, end and inset of the side's points at each end plane."""
    uv, x = to_plane(m.vertices)
    pith = np.asarray(m.meta["pith"], float)
    side = (m.vertex_label == SIDE) & ~_mouth(m)
    at_end = side & (np.abs(np.abs(x) - 0.5 * L) < 1e-9)
    q = uv - pith
    theta = np.arctan2(q[:, 1], q[:, 0])
    return side, at_end, q, theta, x, uv


def _mouth(m):
    """Points of the side on a crack's mouth (they follow the crack's map in the
    stable topology: at the crack's centre line while it is shut)."""
    weld = np.asarray(m.meta["weld"])
    return np.isin(weld, weld[m.vertex_label == CRACK])


def _outline_radius(m, theta):
    """The side's polar radius at angles theta, from its points away from the
    ends (a straight prism there; the stable topology's meta outline is the last
    Section's)."""
    from woodgen.mesh.arris import polar_radius

    if not m.meta.get("stable"):  # the Section's own outline: the prism's
        return polar_radius(m.meta["outline"], m.meta["pith"], theta)
    uv, x = to_plane(m.vertices)
    L = float(m.meta["length"])
    ext = m.meta["arris"]["extent"]
    far = (m.vertex_label == SIDE) & ~_mouth(m) & (np.abs(x) <= 0.5 * L - 2.0 * ext + 1e-9 * L)
    return polar_radius(uv[far], m.meta["pith"], theta)


@pytest.mark.parametrize("topology", ["varying", "stable"])
@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}-{c[1]}m-{c[3]:g}y-s{c[4]}")
def test_radius_measured_on_the_mesh(case, topology):
    """The pull-back of each side point from where it is without the round (same
    topology and Section): at the end plane the model's radius at its angle; in
    the round on the quarter circle of that radius tangent to side and end face."""
    got = _get(case, topology)
    seq, spec = got[topology], got["spec"]
    L = float(spec.length)
    meshes, flat = _unrounded(got, topology)
    stable_build = resolve_arris(spec, got["result"].states[-1].time)
    means = []
    for m, v0 in zip(meshes, flat):
        model = _model(got, m.time) if topology == "varying" else stable_build
        tm = m.to_trimesh(welded=True)
        assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0, (case, topology, m.section)
        if not case[6]:  # the stem form's map follows: measured in the straight frame only
            continue
        assert np.ptp(m.vertices[:, 0]) == pytest.approx(L, abs=1e-9 * L)
        uv1, x1 = to_plane(m.vertices)
        uv0, _ = to_plane(v0)
        pith = np.asarray(m.meta["pith"], float)
        side = (m.vertex_label == SIDE) & ~_mouth(m)
        q0 = uv0 - pith
        theta = np.arctan2(q0[:, 1], q0[:, 0])
        inset = np.hypot(*q0.T) - np.hypot(*(uv1 - pith).T)
        ap = 0.5 * L - np.abs(x1)
        at_end = side & (ap < 1e-9 * L)
        end = (x1 > 0).astype(int)
        b = model.radius(m.time, theta, end) if model.rows else np.zeros(len(theta))
        if m.section == 0 or not model.rows:
            assert m.meta["arris"]["radius"] == 0.0 or not model.rows
            assert np.abs(inset[side]).max() < 1e-9, (case, topology, m.section)
            means.append(0.0)
            continue
        # the inset on the end face (r / R of the Section's outline scales it: the
        # stable topology's side points lie near, not on, that outline)
        err = np.abs(inset[at_end] - b[at_end])
        assert np.all(err <= 0.03 * b[at_end] + 2e-5), (case, topology, m.section, float(err.max()))
        # the round: side points on the circle of radius b about (inset b, a' b)
        # where b >= AXIAL_FLOOR B (points between rows on the chord: within its sagitta)
        circ = side & (ap < b - 1e-9) & (b >= AXIAL_FLOOR * model.extent * 1.001)
        if circ.any():
            dist = np.hypot(b[circ] - inset[circ], b[circ] - ap[circ])
            sag = 1.0 - math.cos(0.25 * math.pi / model.rows)
            err = np.abs(dist - b[circ])
            assert np.all(err <= (0.03 + sag) * b[circ] + 2e-5), (case, topology, m.section, float(err.max()))
        means.append(float(inset[at_end].mean()))
    if case[6]:
        # (0 at Sections whose radius is under two rows' spacing: not in the mesh)
        assert all(b > a or b == a == 0.0 for a, b in zip(means, means[1:])) and means[-1] > 0, (
            case, topology, means)


def _unrounded(got, topology):
    """The same topology's vertices at every Section without the round (the
    arris map's rate set to 0): (rounded meshes, unrounded vertex arrays)."""
    from woodgen.mesh import builder, stable
    from woodgen.mesh.geometry import to_3d

    res, spec = got["result"], got["spec"]
    seq = got[topology]
    out = []
    if topology == "varying":
        for m in seq.meshes:
            st = res.states[m.section]
            b = builder._build(res, st, st.cracks, spec)
            assert b.mesh.faces.tobytes() == m.faces.tobytes()
            out.append(to_3d(*b.form.apply(*b.plane)))
        return seq.meshes, out
    last = res.states[-1]
    b = builder._build(res, last, last.cracks, spec)
    flat_last = to_3d(*b.form.apply(*b.plane))
    flat = dataclasses.replace(b, arris=dataclasses.replace(b.arris, rate=0.0),
                               mesh=dataclasses.replace(b.mesh, vertices=flat_last))
    secs = [m.section for m in seq.meshes]
    return seq.meshes, [m.vertices for m in stable._build_stable(res, flat, secs)]


def _tri(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, c - a)
    longest = np.max([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                      np.linalg.norm(a - c, axis=1)], axis=0)
    return n, np.linalg.norm(n, axis=1), longest


@pytest.mark.parametrize("topology", ["varying", "stable"])
@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}-{c[1]}m-{c[3]:g}y-s{c[4]}")
def test_round_turns_no_face_over(case, topology):
    """Every face of the rounded mesh against the same face without the round (same
    topology, same Section): none turned over (the round turns faces by less than
    90 degrees; thin faces aside), none made degenerate (twice its area at most 1e-9 of its longest
    edge squared) that was not a sliver already (1e-6: the boolean's side
    slivers, cut by the rows, are of 1e-9 and less)."""
    got = _get(case, topology)
    meshes, flat = _unrounded(got, topology)
    moved_any = False
    for m, v0 in zip(meshes, flat):
        n1, a1, l1 = _tri(m.vertices, m.faces)
        n0, a0, l0 = _tri(v0, m.faces)
        # thin faces (twice the area under 0.1 of the longest edge squared) that
        # the slicing left across a row (a point within woodgen.mesh.form.SLIVER
        # of it is taken as on it) bend at the row's kink by some micrometres,
        # more than their width: 1-4 crack-wall faces of aspect 0.01-0.05 a
        # Section turn over so (measured); the rest may not
        ok = (a0 > 0.1 * l0 ** 2) & (a1 > 0)
        cosang = (n1[ok] * n0[ok]).sum(1) / (a1[ok] * a0[ok])
        assert np.all(cosang > 0.0), (case, topology, m.section, int((cosang <= 0).sum()))
        made = (a1 <= 1e-9 * l1 ** 2) & (a0 > 1e-6 * l0 ** 2)
        assert not made.any(), (case, topology, m.section, int(made.sum()))
        moved_any |= bool(np.any(np.abs(m.vertices - v0) > 1e-6))
    assert moved_any or not meshes[-1].meta["arris"]["rows"]


@pytest.mark.parametrize("case", [c for c in CASES if c[6]], ids=lambda c: f"{c[0]}-{c[3]:g}y")
def test_volume_drop_is_the_fillet(case):
    """The last Section with the round against the same Section square
    (arris_rate 0): the volume drops by the model's fillet volume, the length
    stays."""
    got = _get(case, "varying")
    res, spec = got["result"], got["spec"]
    last = len(res.states) - 1
    m = got["varying"].meshes[-1]
    sq = build_meshes(res, dataclasses.replace(spec, arris_rate=0.0), "varying", sections=[last]).meshes[0]
    dv = sq.to_trimesh(welded=True).volume - m.to_trimesh(welded=True).volume
    assert np.ptp(m.vertices[:, 0]) == pytest.approx(np.ptp(sq.vertices[:, 0]), abs=1e-12)
    model = _model(got, m.time)
    # expected: per end, integral over theta and depth of the section's area lost
    # to the radial pull-back, R^2 / 2 (1 - (1 - c / R)^2), times da'/da
    th = np.linspace(-math.pi, math.pi, 721)[:-1]
    R = _outline_radius(m, th)
    # the mesh's profile: straight between the rows (a polygon inside the circle)
    rows = np.concatenate([[0.0], np.arange(1, model.rows + 1) * model.extent / model.rows,
                           [2.0 * model.extent]])
    t = np.linspace(0.0, 1.0, 201)
    expected = 0.0
    for end in (0, 1):
        b = model.radius(m.time, th, end)
        A, Bb = np.meshgrid(rows, b)
        c, ap = model.profile(A.ravel(), Bb.ravel())
        c, ap = c.reshape(A.shape), ap.reshape(A.shape)
        # per segment between rows: c and a' linear in t
        cs = c[:, :-1, None] + (c[:, 1:, None] - c[:, :-1, None]) * t
        dap = (ap[:, 1:] - ap[:, :-1])[:, :, None]
        k = 1.0 - cs / R[:, None, None]
        lost = 0.5 * R[:, None, None] ** 2 * (1.0 - k ** 2) * dap
        expected += np.trapezoid(lost, t, axis=2).sum() * 2 * math.pi / len(th)
    assert dv > 0
    assert dv == pytest.approx(expected, rel=0.1), (dv, expected)


@pytest.mark.parametrize("case", [c for c in CASES if c[6]], ids=lambda c: f"{c[0]}-{c[3]:g}y")
def test_rows_cost_a_ring_of_quads_not_a_fan_of_cuts(case):
    """The arris rows are in the prism's side and the crack cutters before the
    boolean, so the planes cut no long sliver: the side gains at most the rows'
    quads (2 triangles an outline segment a row, both ends) and a few per crack
    mouth, and the whole mesh stays under 1.6x the square one. (Slicing the
    boolean's side after the fact gave 6.4x the side's and 2.9x all triangles
    on the spruce case.)"""
    got = _get(case, "varying")
    res, spec = got["result"], got["spec"]
    last = len(res.states) - 1
    m = got["varying"].meshes[-1]
    sq = build_meshes(res, dataclasses.replace(spec, arris_rate=0.0), "varying", sections=[last]).meshes[0]
    rows = m.meta["arris"]["rows"]
    assert rows > 0
    planes = 2 * (rows + 1)
    n_side = int(np.sum(m.face_label == SIDE))
    n_side_sq = int(np.sum(sq.face_label == SIDE))
    mouths = len(m.meta["cracks"])
    assert n_side <= n_side_sq + planes * (2 * spec.segments + 8 * mouths), (n_side, n_side_sq, planes)
    assert len(m.faces) < 1.6 * len(sq.faces), (len(m.faces), len(sq.faces))


@pytest.mark.parametrize("b_frac", [0.0, 0.2, 0.5, 0.8, 1.0])
@pytest.mark.parametrize("seed", [1, 7])
def test_map_is_orientation_preserving(b_frac, seed):
    """The map's Jacobian determinant over random points of the slab (polar
    outline of a lumpy section) is positive: injective, no face flips."""
    rng = np.random.default_rng(seed)
    L, B = 1.0, 0.01
    coeffs = _variation(seed)
    gmax = 1.6
    ar = Arris(length=L, extent=B, rows=3, coeffs=coeffs, rate=b_frac * B / gmax, cap=1.0)
    th = np.linspace(-math.pi, math.pi, 257)[:-1]
    rad = 0.15 * (1 + 0.05 * np.cos(3 * th + seed))
    outline = np.c_[rad * np.cos(th), rad * np.sin(th)]
    n = 4000
    t = rng.uniform(-math.pi, math.pi, n)
    r = 0.15 * rng.uniform(0.05, 0.99, n)
    uv = np.c_[r * np.cos(t), r * np.sin(t)]
    x = np.where(rng.random(n) < 0.5, -1, 1) * (0.5 * L - rng.uniform(1e-5, 2.2 * B, n))
    h = 1e-7

    def f(uv, x):
        p, xx = ar.apply(uv, x, 1.0, outline, (0.0, 0.0))
        return np.c_[p, xx]

    base = f(uv, x)
    J = np.stack([(f(uv + [h, 0], x) - base) / h, (f(uv + [0, h], x) - base) / h,
                  (f(uv, x + h) - base) / h], axis=2)
    det = np.linalg.det(J)
    if b_frac == 0.0:
        assert np.allclose(base, np.c_[uv, x])
    assert np.all(det > 0), (b_frac, float(det.min()))
    # the end planes stay planes, points stay inside the log
    assert np.all(np.abs(base[:, 2]) <= 0.5 * L + 1e-12)


def test_spec_field_and_species_rate():
    """arris_rate: its range is checked with one line; the species' rate is 5 x
    its erosion rate (denser oak slower than spruce); 0 gives no rows (square)."""
    from woodgen.errors import SpecError
    from woodgen.mesh.arris import EDGE_FACTOR, growth_rate

    with pytest.raises(SpecError, match="arris_rate"):
        Spec(arris_rate=-1.0)
    for key in ("norway_spruce", "white_oak", "sugi"):
        sp = Spec(species=key, arris_rate=None)
        assert growth_rate(sp) == pytest.approx(EDGE_FACTOR * sp.resolved_species().erosion_rate)
    assert growth_rate(Spec(species="white_oak", arris_rate=None)) < growth_rate(
        Spec(species="norway_spruce", arris_rate=None))
    assert Spec().arris_rate == 0.0  # off by default for now (the LOD floor and tests of main)
    assert growth_rate(Spec(arris_rate=0.8)) == pytest.approx(0.8e-3)
    spec = Spec(arris_rate=0.0)
    assert resolve_arris(spec, 10.0).rows == 0
    assert resolve_arris(Spec(arris_rate=1.0, years=10.0), 10.0).rows >= 2


def test_normal_map_does_not_round_twice(monkeypatch):
    """Where the mesh rounds the arris (here by more than the normal map's own
    radius), the baked normal map's rounding at the arris is taken out: the
    normal map tilts less there than with its full quarter circle, and nowhere
    else changes."""
    from woodgen.appearance import textures as tx

    got = _get(CASES[0], "varying")
    m = got["varying"].meshes[-1]
    assert m.meta["arris"]["radius"] > tx.edge_radius(m.time)
    with_share = tx.bake(m, got["result"], got["spec"], size=256)
    monkeypatch.setattr(tx, "_arris_share", lambda *a, **k: None)
    full = tx.bake(m, got["result"], got["spec"], size=256)
    a = with_share.normal.astype(float) - 127.5
    b = full.normal.astype(float) - 127.5
    changed = np.any(with_share.normal != full.normal, axis=2)
    assert 0 < changed.sum() < 0.2 * changed.size
    # tilt: the normal's xy over its z
    tilt = lambda n: np.hypot(n[..., 0], n[..., 1]) / np.maximum(n[..., 2], 1e-9)  # noqa: E731
    assert tilt(a)[changed].mean() < tilt(b)[changed].mean()
    assert np.array_equal(with_share.base_color, full.base_color)
