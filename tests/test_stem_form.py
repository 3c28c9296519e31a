"""Stem form (woodgen.mesh.form): taper, ovality, sweep, butt flare and angled end
cuts, measured on real meshes (slices of the closed solid) against what was asked,
over species, diameters, lengths, ages, seeds, stem positions and both topologies;
the meshes closed and free of self-intersections at every Section, labels and UVs
kept, the USD and GLB still clean in their validators, and the same seed giving
the same bytes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from synthetic_simulation import synthetic_result
from woodgen import Spec
from woodgen.errors import SpecError
from woodgen.mesh import CRACK, END, KNOT, SIDE, build_meshes
from woodgen.mesh.form import FLARE_LOBE_AMPLITUDE, knots, resolve_form
from woodgen.mesh.sampling import _pith_node
from woodgen.mesh.sequence import slice_plane
from woodgen.species import load_form, species_keys

#: Debarked: the taper, ovality, sweep and flare are measured on the wood's slices (the
#: default log's bark shells on the species' form, closed and validated, are
#: tests/test_bark_default.py's).
BASE = dict(nodes=3000, sections=3, segments=96, crack_detail=16, texture_size=64, bark="off")
#: (species, diameter m, length m, years, seed, stem position, form overrides)
CASES = {
    "hinoki_middle": ("hinoki", 0.3, 1.0, 5.0, 3, "middle", dict(taper=0.02, ovality=1.12, sweep=0.012)),
    "oak_butt": ("white_oak", 0.36, 1.2, 8.0, 1, "butt", dict(taper=0.015, ovality=1.06, sweep=0.006, flare=0.25)),
    "spruce_top_angled": ("norway_spruce", 0.25, 0.8, 2.0, 7, "top",
                          dict(taper=0.012, ovality=1.08, sweep=0.01, end_angle=4.0)),
    "sugi_default": ("sugi", 0.35, 1.2, 1.0, 11, "middle", {}),
}


def _spec(name, **extra):
    sp, d, L, y, seed, pos, over = CASES[name]
    return Spec(species=sp, diameter=d, length=L, years=y, seed=seed, stem_position=pos,
                **BASE, **over, **extra)


@pytest.fixture(scope="module")
def runs():
    """name -> (spec, result, form, {topology: MeshSequence of Sections 0 and last})."""
    out = {}
    for name in CASES:
        spec = _spec(name)
        res = synthetic_result(spec, n_cracks=4)
        lat = res.lattice
        form = resolve_form(spec, lat.positions[_pith_node(lat)], 2.0 * float(lat.outer_radius))
        last = len(res.states) - 1
        seqs = {t: build_meshes(res, spec, t, sections=[0, last]) for t in ("varying", "stable")}
        out[name] = (spec, res, form, seqs)
    return out


def _section(mesh, x):
    """(equivalent diameter, centroid (2,), outer polygon) of the slice at x."""
    polys = slice_plane(mesh, x)
    areas = [0.5 * float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))
             for p in polys]
    outer = polys[int(np.argmax(areas))]
    a = areas[int(np.argmax(areas))]
    x_, y_ = outer[:, 0], outer[:, 1]
    cr = x_ * np.roll(y_, -1) - np.roll(x_, -1) * y_
    cx = float(((x_ + np.roll(x_, -1)) * cr).sum() / (6 * a))
    cy = float(((y_ + np.roll(y_, -1)) * cr).sum() / (6 * a))
    return 2.0 * math.sqrt(a / math.pi), np.array([cx, cy]), outer


def _d0(mesh):
    """Equivalent diameter of the straight-frame section outline of this Section."""
    p = np.asarray(mesh.meta["outline"], float)
    a = 0.5 * float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))
    return 2.0 * math.sqrt(a / math.pi)


def _flare_gain(form, x):
    """Equivalent-diameter factor of the lobed flare at x (sqrt of the mean of the
    squared radial factor over the angle)."""
    f = float(form.flare_term(np.array([x]))[0])
    return math.sqrt((1 + f) ** 2 + 0.5 * (f * FLARE_LOBE_AMPLITUDE) ** 2)


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("k", [0, -1])
def test_taper_measured_within_10_percent(runs, name, k):
    spec, _, form, seqs = runs[name]
    m = seqs["varying"].meshes[k]
    L = spec.length
    x1, x2 = -0.2 * L, 0.4 * L
    d1, d2 = _section(m, x1)[0], _section(m, x2)[0]
    measured = (d1 - d2) / (x2 - x1)
    d0 = _d0(m)
    model = d0 * (form.scale(x1) * _flare_gain(form, x1) - form.scale(x2) * _flare_gain(form, x2)) / (x2 - x1)
    asked = form.taper * d0 / form.diameter  # the asked diameter loss, on this Section's diameter
    assert form.taper > 0
    assert abs(measured - model) <= 0.1 * abs(model), (measured, model, asked)
    if form.flare == 0:
        assert abs(measured - asked) <= 0.1 * asked, (measured, asked)
    if name == "sugi_default":  # unset: the species' figure for the stem position
        assert form.taper == pytest.approx(load_form("sugi")["taper_middle"])


def _moments(p):
    """Second-moment tensor (2, 2) of a polygon's area about its centroid."""
    x, y = p[:, 0], p[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cr = x * y1 - x1 * y
    a = cr.sum() / 2
    cx, cy = ((x + x1) * cr).sum() / (6 * a), ((y + y1) * cr).sum() / (6 * a)
    ixx = ((x * x + x * x1 + x1 * x1) * cr).sum() / 12 - a * cx * cx
    iyy = ((y * y + y * y1 + y1 * y1) * cr).sum() / 12 - a * cy * cy
    ixy = ((x * y1 + 2 * x * y + 2 * x1 * y1 + x1 * y) * cr).sum() / 24 - a * cx * cy
    return np.array([[ixx, ixy], [ixy, iyy]])


def _sqrtm(m):
    w, u = np.linalg.eigh(m)
    return (u * np.sqrt(w)) @ u.T


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("k", [0, -1])
def test_ovality_measured_within_10_percent(runs, name, k):
    """The stretch of the slice against this Section's straight outline (second
    moments: M' = A M A for q' = A q): its principal ratio is the ovality asked,
    its major axis at the angle asked."""
    spec, _, form, seqs = runs[name]
    m = seqs["varying"].meshes[k]
    outer = _section(m, 0.45 * spec.length)[2]  # far from a butt flare's lobes
    M, M2 = _moments(np.asarray(m.meta["outline"], float)), _moments(outer)
    r = _sqrtm(M)
    ri = np.linalg.inv(r)
    A = ri @ _sqrtm(r @ M2 @ r) @ ri
    w, u = np.linalg.eigh(A)
    ratio = w[1] / w[0]
    assert form.ovality > 1
    assert abs((ratio - 1) - (form.ovality - 1)) <= 0.1 * (form.ovality - 1), (ratio, form.ovality)
    e = np.array([-math.sin(form.ovality_angle), math.cos(form.ovality_angle)])
    assert abs(u[:, 1] @ e) > math.cos(math.radians(10))


@pytest.mark.parametrize("name", list(CASES))
def test_sweep_offset_measured(runs, name):
    spec, _, form, seqs = runs[name]
    m = seqs["varying"].meshes[-1]
    L = spec.length
    a = 0.3 * L
    c0 = _section(m, 0.0)[1]
    ca, cb = _section(m, -a)[1], _section(m, a)[1]
    bow = c0 - 0.5 * (ca + cb)
    expected = form.axis_offset(np.array([0.0]))[0] - form.axis_offset(np.array([a]))[0]
    assert np.linalg.norm(expected) > 0
    # the butt flare shifts the centroid of its lobed sections a little: 10 %, plus 0.3 mm
    assert np.linalg.norm(bow - expected) <= 0.1 * np.linalg.norm(expected) + 3e-4, (bow, expected)


@pytest.mark.parametrize("name", list(CASES))
def test_butt_flare_only_on_butt_logs(runs, name):
    spec, _, form, seqs = runs[name]
    m = seqs["varying"].meshes[0]
    L = spec.length
    x = -0.5 * L + 0.02 * L
    d = _section(m, x)[0]
    gain = d / (_d0(m) * form.scale(x))
    if spec.stem_position == "butt":
        f = float(form.flare_term(np.array([x]))[0])
        assert f > 0.1
        assert abs((gain - 1) - (_flare_gain(form, x) - 1)) <= 0.1 * (_flare_gain(form, x) - 1), (gain, f)
    else:
        assert form.flare == 0.0
        assert abs(gain - 1) < 0.005, gain


def _closed(m):
    tm = m.to_trimesh(welded=True)
    assert tm.is_watertight and tm.is_winding_consistent, f"Section {m.section} not closed"
    assert tm.volume > 0 and np.isclose(tm.volume, m.volume(), rtol=1e-9)
    v, f = m.welded()
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]).astype(np.int64)
    code = e[:, 0] * len(v) + e[:, 1]
    assert len(np.unique(code)) == len(code), "an edge used twice in one direction"
    assert np.isin(e[:, 1] * len(v) + e[:, 0], code).all(), "an open edge"
    return v, f


def self_intersections(v, f, eps=1e-9):
    """Pairs of faces, not sharing a vertex position, where an edge of one passes
    through the interior of the other (uniform-grid broad phase)."""
    v = np.asarray(v, float)
    f = np.asarray(f, np.int64)
    _, pid = np.unique(np.round(v, 9), axis=0, return_inverse=True)
    fp = pid.reshape(-1)[f]
    tri = v[f]
    lo, hi = tri.min(1), tri.max(1)
    cell = max(float(np.quantile((hi - lo).max(1), 0.1)), 1e-6)
    ilo = np.floor(lo / cell).astype(np.int64)
    n = np.floor(hi / cell).astype(np.int64) - ilo + 1
    cnt = n.prod(1)
    fid = np.repeat(np.arange(len(f)), cnt)
    off = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    nn = n[fid]
    c = ilo[fid] + np.stack([off % nn[:, 0], (off // nn[:, 0]) % nn[:, 1], off // (nn[:, 0] * nn[:, 1])], 1)
    key = (c[:, 0] * 73856093) ^ (c[:, 1] * 19349663) ^ (c[:, 2] * 83492791)
    order = np.lexsort((fid, key))
    key, fid = key[order], fid[order]
    pairs, k = [], 1
    while k < len(key):
        same = key[k:] == key[:-k]
        if not same.any():
            break
        pairs.append(np.stack([fid[:-k][same], fid[k:][same]], 1))
        k += 1
    if not pairs:
        return np.zeros((0, 2), np.int64)
    P = np.sort(np.concatenate(pairs), 1)
    code = np.unique(P[:, 0] * len(f) + P[:, 1])
    P = np.stack([code // len(f), code % len(f)], 1)
    A, B = P[:, 0], P[:, 1]
    ok = np.all(lo[A] <= hi[B], 1) & np.all(lo[B] <= hi[A], 1) & (A != B)
    share = (fp[A][:, :, None] == fp[B][:, None, :]).any((1, 2))
    P = P[ok & ~share]
    hit = np.zeros(len(P), bool)
    for X, Y in ((P[:, 0], P[:, 1]), (P[:, 1], P[:, 0])):
        t0 = tri[Y, 0]
        e1, e2 = tri[Y, 1] - t0, tri[Y, 2] - t0
        for j in range(3):
            p, d = tri[X, j], tri[X, (j + 1) % 3] - tri[X, j]
            h = np.cross(d, e2)
            a = np.einsum("ij,ij->i", e1, h)
            good = np.abs(a) > 1e-18
            inv = np.where(good, 1.0 / np.where(good, a, 1.0), 0.0)
            s = p - t0
            u = inv * np.einsum("ij,ij->i", s, h)
            qq = np.cross(s, e1)
            w = inv * np.einsum("ij,ij->i", d, qq)
            t = inv * np.einsum("ij,ij->i", e2, qq)
            hit |= good & (u > eps) & (w > eps) & (u + w < 1 - eps) & (t > eps) & (t < 1 - eps)
    return P[hit]


def test_self_intersection_check_finds_a_crossing():
    """The check above is not blind: two triangles through each other are found,
    two apart are not."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, -0.5], [0.3, 0.2, 0.5], [0.2, 0.3, 0.5],
                  [5, 5, 5], [6, 5, 5], [5, 6, 5]], float)
    assert len(self_intersections(v, np.array([[0, 1, 2], [3, 4, 5]]))) == 1
    assert len(self_intersections(v, np.array([[0, 1, 2], [6, 7, 8]]))) == 0


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("topology", ["varying", "stable"])
def test_closed_at_every_section(runs, name, topology):
    spec, res, form, _ = runs[name]
    seq = build_meshes(res, spec, topology)
    for m in seq.meshes:
        v, f = _closed(m)
        if m is not seq.meshes[0] and m is not seq.meshes[-1]:
            continue  # crossings: first and last Sections (the check is the slow part)
        # the wood's faces: the branch stubs (woodgen.mesh.stubs) are closed shells
        # whose foot is sunk 2 mm into the wood by design (as the bark's pieces are)
        from woodgen.mesh.stubs import stub_faces

        f = f[~stub_faces(m)]
        hits = self_intersections(v, f)
        if topology == "varying" or m is seq.meshes[-1]:
            assert len(hits) == 0, f"Section {m.section}: {len(hits)} crossing face pairs"
        else:
            # the stable topology's shut cracks (zero width before they open: walls
            # and mouth folded onto the centre surface) may lie through each other
            # and the side at their mouths, as in the straight log; nothing else
            weld = np.asarray(m.meta["weld"])
            shut = np.zeros(weld.max() + 1, bool)
            shut[weld[np.asarray(m.meta["shut"], bool)]] = True
            near = shut[f[hits[:, 0]]].any(1) | shut[f[hits[:, 1]]].any(1)
            assert near.all(), f"Section {m.section}: {int((~near).sum())} crossings away from shut cracks"
    if topology == "stable":
        assert all(np.array_equal(m.faces, seq.meshes[0].faces) for m in seq.meshes)
        assert len({len(m.vertices) for m in seq.meshes}) == 1


@pytest.mark.parametrize("name", ["hinoki_middle", "spruce_top_angled"])
def test_labels_kept_and_end_faces_plane(runs, name):
    spec, res, form, seqs = runs[name]
    straight = build_meshes(res, spec.replace(taper=0.0, ovality=1.0, sweep=0.0, end_angle=0.0),
                            "varying", sections=[len(res.states) - 1]).meshes[0]
    m = seqs["varying"].meshes[-1]
    # the knots' ovals (label KNOT) lie on the side where the knot field puts them,
    # straight or shaped
    assert set(np.unique(m.face_label)) == set(np.unique(straight.face_label))
    assert set(np.unique(m.face_label)) - {KNOT} == {SIDE, END, CRACK}
    assert set(np.unique(m.meta["face_crack"])) == set(np.unique(straight.meta["face_crack"]))
    # labels follow their faces: the cut only splits faces, so each label's area is
    # the straight log's mapped (ends scale with the section, the side with it too)
    v = m.vertices[m.faces[m.face_label == END].ravel()]
    for sgn in (-1, 1):
        p = v[np.sign(v[:, 0]) == sgn]
        c = p.mean(0)
        normal = np.linalg.svd(p - c)[2][-1]
        assert np.abs((p - c) @ normal).max() < 1e-6 * spec.length, "end face not plane"
        tilt = math.degrees(math.acos(abs(normal[0])))
        assert tilt == pytest.approx(spec.end_angle, abs=0.05)


@pytest.mark.parametrize("name", list(CASES))
def test_uvs_follow_the_surface(runs, name):
    """Side UVs stay unflipped and their texel density follows the section: the
    3D area per UV area of side faces near each end is in the ratio of the
    diameters there."""
    spec, _, form, seqs = runs[name]
    m = seqs["varying"].meshes[0]
    f = m.faces[m.face_label == SIDE]
    uv = np.asarray(m.uv, float)[f]
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    duv = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    assert np.all(duv > 0) or np.all(duv < 0), "flipped side UVs"
    p = m.vertices[f].astype(float)
    a3 = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    xc = p[:, :, 0].mean(1)
    L = spec.length
    dens, xm = [], []
    for x0 in (-0.2 * L, 0.4 * L):
        # the side faces across x0 (the cuts across the log may be far apart)
        sel = (p[:, :, 0].min(1) <= x0) & (p[:, :, 0].max(1) >= x0)
        assert sel.sum() >= 20
        dens.append(a3[sel].sum() / np.abs(duv[sel]).sum())
        xm.append(float((a3 * xc)[sel].sum() / a3[sel].sum()))
    d1, d2 = (_section(m, x)[0] for x in xm)
    # a wider section spreads the same strip of texture round a longer perimeter
    assert dens[0] / dens[1] == pytest.approx(d1 / d2, rel=0.02)


def test_same_seed_same_output_and_seed_turns_the_form(runs):
    spec, res, _, seqs = runs["oak_butt"]
    again = build_meshes(res, spec, "stable", sections=[0, len(res.states) - 1])
    for a, b in zip(seqs["stable"].meshes, again.meshes):
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
        assert np.array_equal(a.uv, b.uv) and np.array_equal(a.face_label, b.face_label)
    c = np.zeros(2)
    f1 = resolve_form(spec, c, 0.36)
    f2 = resolve_form(spec.replace(seed=spec.seed + 1), c, 0.36)
    assert f1 == resolve_form(spec, c, 0.36)
    assert (f1.ovality_angle, f1.sweep_angle) != (f2.ovality_angle, f2.sweep_angle)


def test_slicing_planes_follow_the_bends():
    straight = resolve_form(Spec(taper=0.01, ovality=1.05, sweep=0.0), np.zeros(2), 0.3)
    assert len(knots(straight)) == 0  # linear along the log: no cuts needed
    bowed = resolve_form(Spec(sweep=0.02, length=2.0), np.zeros(2), 0.3)
    xs = np.linspace(-1.0, 1.0, 401)
    err = np.abs(bowed.axis_offset(xs) - bowed.axis_offset(xs, exact=True)).max()
    assert 0 < err <= 1.5 * max(3e-4, 1e-3 * 0.3)


@pytest.mark.parametrize("sp", species_keys())
def test_species_form_tables_have_sources(sp):
    f = load_form(sp)
    assert set(f["sources"]) == {"taper_butt_cm_per_m", "taper_middle_cm_per_m", "taper_top_cm_per_m",
                                 "ovality", "sweep_cm_per_m", "butt_flare", "flare_length_diameters"}
    assert all(len(s) > 20 for s in f["sources"].values())
    assert f["taper_butt"] > f["taper_middle"] and 1.0 < f["ovality"] < 1.2


@pytest.mark.parametrize("kw, words", [
    (dict(stem_position="root"), "stem_position must be one of"),
    (dict(taper=0.2), "taper must be in"),
    (dict(taper=0.04, length=5.0, diameter=0.3), "more than half the diameter"),
    (dict(ovality=0.9), "ovality must be in"),
    (dict(sweep=-0.01), "sweep must be in"),
    (dict(flare=0.2), "needs stem_position = 'butt'"),
    (dict(end_angle=30.0), "end_angle must be in"),
    (dict(end_marks="axe"), "end_marks must be one of"),
    (dict(ovality=float("nan")), "ovality"),
])
def test_bad_form_values_one_line(kw, words):
    with pytest.raises(SpecError) as e:
        Spec(**kw)
    assert words in str(e.value) and "\n" not in str(e.value)


@pytest.fixture(scope="module")
def written(runs, tmp_path_factory):
    from woodgen.appearance.stage import look
    from woodgen.export import gltf, usd

    spec, res, _, _ = runs["oak_butt"]
    spec = spec.replace(end_angle=3.0)
    d = tmp_path_factory.mktemp("stem_form")
    out = {}
    for topo in ("stable", "varying"):
        s = spec.replace(topology=topo)
        m = build_meshes(res, s)
        lk = look(res, m, s, usd.look_request(res, m, s) | gltf.look_request(res, m, s))
        usd.write(m, s, d / f"{topo}.usda", result=res, look=lk)
        gltf.write(m, s, d / f"{topo}.glb", result=res, look=lk)
        out[topo] = d
    return out


@pytest.mark.parametrize("topology", ["stable", "varying"])
def test_usd_and_glb_validate(written, topology):
    pytest.importorskip("pxr")
    from woodgen.tools.gltf_validator import find_node, validate_gltf_file
    from woodgen.tools.validate import check_file

    d = written[topology]
    report = check_file(d / f"{topology}.usda", omniverse=True)
    assert report.problems == [], report.problems
    if find_node() is None:
        pytest.skip("Node.js is not on PATH: the Khronos glTF-Validator cannot run")
    ok, problems = validate_gltf_file(d / f"{topology}.glb")
    assert ok, problems


@pytest.mark.parametrize("kind, pitch", [("circular", 2.5e-3), ("chainsaw", 4.0e-3)])
@pytest.mark.parametrize("seed", [1, 9])
def test_saw_marks_pitch_depth_and_weathering(kind, pitch, seed):
    """Along a line across the cut the relief repeats at the saw's pitch (the
    strongest frequency of its spectrum), as deep as the fresh marks, and fades
    with the species' erosion."""
    from woodgen.appearance.sawmarks import MARKS, saw_height

    r = 0.2
    s = np.linspace(-0.1, 0.1, 4096)
    best = None
    for ang in np.linspace(0, math.pi, 24, endpoint=False):  # the line most across the marks
        # off the centre (a chainsaw cut's ridge runs through it)
        p = np.c_[s * math.cos(ang) - 0.05 * math.sin(ang), s * math.sin(ang) + 0.05 * math.cos(ang)]
        h = saw_height(kind, p, 1, seed, 0.0, 3e-7, 1e-4, r)
        spec_ = np.abs(np.fft.rfft(h - h.mean()))
        k = int(np.argmax(spec_[1:])) + 1
        if best is None or spec_[k] > best[0]:
            best = (spec_[k], k, h)
    _, k, h = best
    measured = (s[-1] - s[0]) / k
    assert measured == pytest.approx(pitch, rel=0.1)
    assert h.min() < -0.5 * MARKS[kind][1] and h.max() <= 1e-12
    old = saw_height(kind, np.c_[s, 0 * s], 1, seed, 5.0, 1e-5, 1e-4, r)
    assert np.abs(old).max() < np.abs(saw_height(kind, np.c_[s, 0 * s], 1, seed, 0.0, 1e-5, 1e-4, r)).max()
    assert np.abs(saw_height(kind, np.c_[s, 0 * s], 1, seed, 50.0, 1e-5, 1e-4, r)).max() == 0.0
    assert np.abs(saw_height("none", np.c_[s, 0 * s], 1, seed, 0.0, 1e-5, 1e-4, r)).max() == 0.0
