"""Crack volumes: each crack of a Section, from its polyline in the cross-section, as
closed cutter solids for manifold3d to subtract from the log.

In the cross-section plane a crack's walls pass through the cut points at the broken
springs' midpoints (the crack polyline), offset by +-width/2, so it is wide at
the mouth on the bark side and closes to a point at the tip; a lone broken
spring gives a 4-point lens across the spring. Its half-widths are scaled so the
section polygon's area equals the simulated opening area
(:func:`crack_opening_area`). **Both end faces show the simulated section** (the
ends dry first and fastest, which is where checks open widest): each crack is cut
as two lobes, one from each end face, with width factor
``f = (1 - (d/E)^p)^q`` and depth factor ``g = g0 + (1 - g0)(1 - (d/E)^p)^(q/2)``
at distance ``d`` from the end, ``f = g = 1`` at the face; the lobe lengths ``E``
(4-14x the crack's depth), exponents and ``g0`` are drawn from
``(spec.seed, crack.id)``, so no two cracks look copied and the same inputs give
the same mesh; lobes that meet make one check the whole length. The crack follows
spiral grain: each row is rotated about the pith by ``x tan(beta) / radius``
(beta within +-:data:`SPIRAL_GRAIN_DEG`, none at the middle;
``meta['cracks'][i]['end_rotation']``). Cracks narrower than
:data:`MIN_VISIBLE_WIDTH` everywhere are not cut.

Each cutter vertex carries the crack's property rows (:mod:`.properties`: label
CRACK, crack id, wall UV, centre point and wall offset, wall side).
:func:`_crack_cutters` makes them Manifolds; :func:`_union_cutters` unions the
cutters whose bounding boxes overlap and composes the rest, so the builder
subtracts the whole set in one boolean.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import _polygon_area
from .labels import CRACK
from .properties import _NPROP, _P_CRACK, _P_CX, _P_CY, _P_DX, _P_DY, _P_LABEL, _P_SIDE, _P_U, _P_V
from .sampling import _pith_node

#: Cracks whose widest opening is below this are not cut, m: hairlines under
#: 0.05 mm are invisible at asset scale (a 4k texture over a 0.3 m end face has
#: 0.07 mm texels); they hold a fraction of a percent of the opening area.
MIN_VISIBLE_WIDTH = 5e-5
#: Minimum half-width of an open crack's interior, m (keeps the walls apart).
MIN_HALF_WIDTH = 5e-6
#: Spiral grain: maximum angle of the grain to the log axis, degrees.
SPIRAL_GRAIN_DEG = 1.5


def crack_opening_area(crack) -> float:
    """Area of a crack in its section, m^2: the trapezoid integral of its width
    along its polyline (the region the mesh cuts at the crack's widest point)."""
    p = np.asarray(crack.polyline, float)
    w = np.asarray(crack.width, float)
    if len(p) < 2:
        return 0.0
    ds = np.hypot(*np.diff(p, axis=0).T)
    return float(np.sum(0.5 * (w[1:] + w[:-1]) * ds))


@dataclass
class _CrackShape:
    """One crack's cutter, in the (u, v, x) frame."""

    id: int
    mesh_props: np.ndarray  # (n, _NPROP)
    tris: np.ndarray  # (t, 3)
    merge_from: np.ndarray
    merge_to: np.ndarray
    info: dict


def _prep_polyline(crack, positions, lattice, detail: int, ds_target: float):
    """Centre line (K, 2) from the mouth to the tip, half-widths (K,) and
    arc length (K,), resampled to at most ``detail`` points and lightly smoothed.
    Returns None for a crack with nothing to cut."""
    pw = _polyline_points(crack)
    if pw is None:
        return None
    p, w = pw
    spacing = float(lattice.meta.get("spacing", 2.0 * lattice.outer_radius / np.sqrt(lattice.n_nodes)))
    if len(p) == 1:
        pw = _lone_spring_points(crack, p, w, positions, lattice, spacing)
        if pw is None:
            return None
        p, w = pw
    seg = np.hypot(*np.diff(p, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    S = cum[-1]
    if S <= 0 or w.max() < MIN_VISIBLE_WIDTH:
        return None
    p, w, cum, S = _close_crack_ends(crack, p, w, seg, cum, S, spacing)
    c, hw = _resample_centre_line(p, w, cum, S, ds_target, detail)
    _match_opening_area(crack, c, hw)
    # open everywhere between its closed ends (a zero width mid-crack would pinch
    # the cavity into pieces that touch along a line)
    inner = np.ones(len(hw), bool)
    inner[-1] = False
    if not crack.reaches_surface:
        inner[0] = False
    hw[inner] = np.maximum(hw[inner], MIN_HALF_WIDTH)
    seg = np.hypot(*np.diff(c, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return c, hw, s


def _polyline_points(crack):
    """The crack's polyline points and widths (>= 0) without repeated points, or
    None when they are missing, mismatched or not finite."""
    p = np.asarray(crack.polyline, float).reshape(-1, 2)
    w = np.maximum(np.asarray(crack.width, float).reshape(-1), 0.0)
    if len(p) != len(w) or len(p) == 0 or not np.all(np.isfinite(p)) or not np.all(np.isfinite(w)):
        return None
    if len(p) >= 2:
        keep = np.concatenate([[True], np.hypot(*np.diff(p, axis=0).T) > 1e-12])
        p, w = p[keep], w[keep]
    return p, w


def _lone_spring_points(crack, p, w, positions, lattice, spacing: float):
    """Points and widths of a crack of one broken spring, or None when too narrow."""
    # A lone broken spring: a 4-point region across the spring, one cell long,
    # its width the spring's opening.
    if w[0] < MIN_VISIBLE_WIDTH:
        return None
    if len(crack.springs):
        i, j = lattice.springs[int(crack.springs[0])]
        d = positions[j] - positions[i]
        ln = float(np.hypot(*d))
    else:
        d, ln = np.array([1.0, 0.0]), spacing
    t = np.array([-d[1], d[0]]) / max(np.hypot(*d), 1e-300)
    if crack.reaches_surface:  # mouth = the end nearest the outline
        r = p[0] - positions[_pith_node(lattice)]
        if np.dot(t, r) < 0:
            t = -t
    half = 0.5 * max(ln, spacing * 0.5)
    if crack.reaches_surface:  # open through the bark, closing one half cell in
        p = np.array([p[0], p[0] - half * t])
        w = np.array([w[0], 0.0])
    else:
        p = np.array([p[0] + half * t, p[0], p[0] - half * t])
        w = np.array([0.0, w[0], 0.0])
    return p, w


def _close_crack_ends(crack, p, w, seg, cum, S, spacing: float):
    """Extend an open tip (and an interior crack's open mouth) half a cell to a
    zero width: points, widths, arc length and total length."""
    # Close the tip: extend half a cell beyond the last cut point when the
    # simulation's last point is still open (the crack closes at the next node).
    if w[-1] > 0:
        tdir = (p[-1] - p[-2]) / max(seg[-1], 1e-300)
        p = np.vstack([p, p[-1] + 0.5 * spacing * tdir])
        w = np.append(w, 0.0)
        cum = np.append(cum, S + 0.5 * spacing)
        S = cum[-1]
    if not crack.reaches_surface and w[0] > 0:
        # an interior crack closes at both ends
        tdir = (p[0] - p[1]) / max(cum[1], 1e-300)
        p = np.vstack([p[0] + 0.5 * spacing * tdir, p])
        w = np.concatenate([[0.0], w])
        cum = np.concatenate([[0.0], cum + 0.5 * spacing])
        S = cum[-1]
    return p, w, cum, S


def _resample_centre_line(p, w, cum, S, ds_target: float, detail: int):
    """The centre line resampled evenly by arc length and lightly smoothed, and its
    half-widths."""
    # points along the crack from the outline resolution (not the lattice's)
    n = int(np.clip(np.ceil(S / ds_target) + 1, 3, max(3, detail)))
    # resample so the original vertices' widths are honoured in the integral:
    # n points evenly by arc length, then a light smoothing of the centre line
    # (the zig-zag through spring midpoints is a lattice artefact).
    s = np.linspace(0.0, S, n)
    c = np.stack([np.interp(s, cum, p[:, 0]), np.interp(s, cum, p[:, 1])], axis=1)
    hw = 0.5 * np.interp(s, cum, w)
    if n > 3:
        cs = c.copy()
        cs[1:-1] = 0.25 * c[:-2] + 0.5 * c[1:-1] + 0.25 * c[2:]
        c = cs
    return c, hw


def _match_opening_area(crack, c, hw) -> None:
    """Scale the half-widths ``hw`` in place so the wall polygon's area matches the
    crack's simulated opening area."""
    # The cut's area in the section is the simulated one (the area the slice test
    # compares): scale the half-widths so the wall polygon's area (not just the
    # width integral, which a bent centre line overstates) matches it.
    target = crack_opening_area(crack) if len(crack.polyline) >= 2 else 0.0  # lone spring: as drawn
    if target > 0:
        nrm = _normals2d(c)
        for _ in range(3):  # area is ~linear in the width: converges in 2-3 steps
            cur = _strip_area(c, hw, nrm)
            if cur <= 0:
                break
            hw *= target / cur


def _strip_area(c: np.ndarray, hw: np.ndarray, nrm: np.ndarray) -> float:
    """Area of the crack's section polygon: walls c +- hw n, m^2 (a surface
    crack's mouth is closed straight across)."""
    poly = np.vstack([c + hw[:, None] * nrm, (c - hw[:, None] * nrm)[::-1]])
    return abs(_polygon_area(poly))


def _normals2d(c: np.ndarray) -> np.ndarray:
    t = np.gradient(c, axis=0)
    t /= np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-300)[:, None]
    return np.stack([-t[:, 1], t[:, 0]], axis=1)  # left of the mouth->tip direction


def _crack_rng(seed: int, cid: int):
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(cid) & 0x7FFFFFFF, 0x4D455348]))


def _lobe_rows(e: float, extent: float, p_exp: float, q_exp: float, g0: float, L: float,
               detail: int, rows=()):
    """Rows of one end lobe along the log: (xs, f width factor, g depth factor,
    pinched at its inner end). The lobe opens through the end face x = e L/2
    (f = g = 1 there and beyond it) and closes ``extent`` into the log. ``rows``:
    planes x = const (the arris rows, :mod:`.arris`) that get a row of their own
    where they cross the lobe, so the planes later cut none of its walls."""
    margin = 0.02 * L
    end = 0.5 * L * e
    inner = end - e * extent
    far = -end - e * margin  # the other end face, outside the log
    pinch = abs(inner - end) < abs(far - end)
    x_in = inner if pinch else far
    J = int(max(4, np.ceil(max(6, int(detail) // 6) * min(1.0, extent / L))))
    # rows dense towards the lens tip, where the taper changes fastest
    t = np.sin(0.5 * np.pi * np.linspace(0.0, 1.0, J + 1))
    d = t * abs(x_in - end)  # distance from the end face into the log
    xi = np.clip(d / extent, 0.0, 1.0)
    env = np.clip(1.0 - xi ** p_exp, 0.0, 1.0)
    f = env ** q_exp
    g = g0 + (1.0 - g0) * env ** (0.5 * q_exp)
    if pinch:
        f[-1] = 0.0
    extra = e * (end - np.asarray(rows, float))  # the planes' distances from this end
    extra = extra[(extra > 0.0) & (extra < d[-1])]
    if len(extra):
        # rows on the planes, interpolated between the lobe's own (the cutter's
        # shape stays that of the rows without them, up to the spiral grain's
        # turn between two rows)
        dd = np.union1d(d, extra)
        f, g, d = np.interp(dd, d, f), np.interp(dd, d, g), dd
    xs = end - e * d
    # one row outside the end face, at full width, so the end plane cuts the
    # simulated section exactly
    xs = np.concatenate([[end + e * margin], xs])
    f = np.concatenate([[1.0], f])
    g = np.concatenate([[1.0], g])
    if e > 0:  # rows in increasing x
        xs, f, g = xs[::-1], f[::-1], g[::-1]
        return xs, f, g, pinch, False
    return xs, f, g, False, pinch


def _crack_shape(crack, positions, lattice, spec, pith, radius, ds_target, rows=()) -> list:
    """Closed cutter meshes of one crack, one per end lobe (see the module
    docstring); ``rows`` planes x = const each lobe gets rows at (:func:`_lobe_rows`)."""
    prep = _prep_polyline(crack, positions, lattice, spec.crack_detail, ds_target)
    if prep is None:
        return []
    c, hw, s = prep
    L = float(spec.length)
    S = s[-1]
    rng = _crack_rng(spec.seed, crack.id)
    surface = bool(crack.reaches_surface)
    depth = max(float(crack.depth), S if surface else 0.0, 1e-6)
    # Lengthwise: the simulated section is what both end faces show (the ends
    # dry first and fastest, so that is where checks open widest); from each end
    # the check runs into the log as a lens-shaped fissure several times (here
    # 4-14x) longer than it is deep (surface checks) or wide in the section
    # (interior cracks): wood splits far more easily along the grain than across.
    size = depth if surface else S
    lobes = []
    for e in (-1.0, 1.0):
        extent = float(np.clip(rng.uniform(4.0, 14.0) * size, 0.08 * L, 1.6 * L))
        lobes.append((e, extent, rng.uniform(1.6, 2.6), rng.uniform(0.55, 1.0), rng.uniform(0.12, 0.35)))
    beta = np.deg2rad(rng.uniform(-SPIRAL_GRAIN_DEG, SPIRAL_GRAIN_DEG))
    shapes = []
    for e, extent, p_exp, q_exp, g0 in lobes:
        xs, f, g, pinch_lo, pinch_hi = _lobe_rows(e, extent, p_exp, q_exp, g0, L, spec.crack_detail, rows)
        shapes.append(_lobe_cutter(crack, c, hw, s, surface, pith, radius, xs, f, g,
                                   pinch_lo, pinch_hi, beta, L))
    reach = [lb[1] for lb in lobes]
    info = {"id": int(crack.id), "kind": str(crack.kind), "opened_section": int(crack.opened_section),
            "x_widest": -0.5 * L * (1.0 - 2e-6), "lobe_extent": (float(reach[0]), float(reach[1])),
            "x_extent": (-0.5 * L, 0.5 * L), "reaches_ends": (True, True),
            "end_check": True, "reaches_surface": surface,
            "opening_area": (crack_opening_area(crack) if len(crack.polyline) >= 2 else
                             float(np.sum((hw[1:] + hw[:-1]) * np.diff(s)))),
            "end_rotation": (float(-0.5 * L * np.tan(beta) / max(radius, 1e-9)),
                             float(0.5 * L * np.tan(beta) / max(radius, 1e-9))),
            "drift": float(abs(np.tan(beta)) * 0.5 * L * (np.hypot(*(c - pith).T).max() / max(radius, 1e-9))),
            "centre_line": c.copy()}
    shapes[0].info = info
    return shapes


def _lobe_cutter(crack, c, hw, s, surface, pith, radius, xs, f, g, pinch_lo, pinch_hi, beta, L):
    """The closed cutter of one lobe: rows ``xs`` along the log with width and
    depth factors ``f``, ``g``; the spiral grain rotates each row about the pith by
    ``x tan(beta) / radius`` (no drift at the log's middle)."""
    cj, nj, hj, uu = _lobe_profiles(c, hw, s, surface, pith, radius, xs, f, g)
    cj, nj = _spiral_grain(cj, nj, xs, beta, radius, pith)
    dj = hj[..., None] * nj  # (nr, Kp, 2) wall offset
    nr = len(xs)
    Kp = len(c) + (1 if surface else 0)
    # property vertices: row j, left k -> j*2Kp + k, right k -> j*2Kp + Kp + k
    props = _lobe_props(crack, cj, dj, uu, xs, L, nr, Kp)
    # merge: right onto left wherever the half-width is zero (tip, interior mouth,
    # pinched lens ends)
    jj, kk = np.nonzero(hj <= 0.0)
    merge_from = (jj * 2 * Kp + Kp + kk).astype(np.int64)
    merge_to = (jj * 2 * Kp + kk).astype(np.int64)
    root = np.arange(len(props))
    root[merge_from] = merge_to
    tris = _lobe_tris(nr, Kp, surface, pinch_lo, pinch_hi)
    rt = root[tris]
    ok = (rt[:, 0] != rt[:, 1]) & (rt[:, 1] != rt[:, 2]) & (rt[:, 0] != rt[:, 2])
    tris = tris[ok]
    # The merged copies must sit exactly on their targets.
    props[merge_from, 0:3] = props[merge_to, 0:3]
    return _CrackShape(int(crack.id), props, tris, merge_from, merge_to, None)


def _lobe_profiles(c, hw, s, surface, pith, radius, xs, f, g):
    """Section profile per row, all rows at once: (nr, Kp) points, normals,
    half-widths and u parameters (a surface crack gets an extra point out through
    the bark first)."""
    n_hat = _normals2d(c)
    # parameter of the points: scaled about the mouth (surface cracks) or the
    # widest point (interior cracks), so a shallower slice keeps the mouth
    s_anchor = 0.0 if surface else float(s[np.argmax(hw)])
    K = len(c)
    if surface:
        # extension out through the bark so the cut opens cleanly
        out = c[0] - pith
        out /= max(np.hypot(*out), 1e-300)
        tdir = c[0] - c[1]
        tdir /= max(np.hypot(*tdir), 1e-300)
        d = out + tdir
        d /= max(np.hypot(*d), 1e-300)
        ext = 0.05 * radius + 4.0 * hw[0]
    nr = len(xs)
    # all rows at once: (nr, K) parameters, points, normals, half-widths
    sj = s_anchor + (s[None, :] - s_anchor) * g[:, None]
    flat = sj.ravel()
    cj = np.stack([np.interp(flat, s, c[:, 0]), np.interp(flat, s, c[:, 1])], axis=-1).reshape(nr, K, 2)
    nj = np.stack([np.interp(flat, s, n_hat[:, 0]), np.interp(flat, s, n_hat[:, 1])], axis=-1).reshape(nr, K, 2)
    nj /= np.maximum(np.hypot(nj[..., 0], nj[..., 1]), 1e-300)[..., None]
    hj = np.interp(flat, s, hw).reshape(nr, K) * f[:, None]
    hj[:, -1] = 0.0
    if not surface:
        hj[:, 0] = 0.0
    uu = sj
    if surface:
        cj = np.concatenate([cj[:, :1] + ext * d, cj], axis=1)
        nj = np.concatenate([nj[:, :1], nj], axis=1)
        hj = np.concatenate([hj[:, :1], hj], axis=1)
        uu = np.concatenate([np.zeros((nr, 1)), sj], axis=1)
    return cj, nj, hj, uu


def _spiral_grain(cj, nj, xs, beta, radius, pith):
    """Rotate each row's points and normals about the pith by ``x tan(beta) / radius``."""
    xc = 0.0
    # spiral grain: rotate about the pith, no drift at the widest point
    ang = (xs - xc) * np.tan(beta) / max(radius, 1e-9)
    ca, sa = np.cos(ang)[:, None], np.sin(ang)[:, None]
    rel = cj - pith
    cj = np.stack([ca * rel[..., 0] - sa * rel[..., 1], sa * rel[..., 0] + ca * rel[..., 1]], axis=-1) + pith
    nj = np.stack([ca * nj[..., 0] - sa * nj[..., 1], sa * nj[..., 0] + ca * nj[..., 1]], axis=-1)
    return cj, nj


def _lobe_props(crack, cj, dj, uu, xs, L, nr, Kp):
    """(nr * 2 * Kp, _NPROP) property rows of the lobe's left and right wall vertices."""
    props = np.zeros((nr, 2, Kp, _NPROP))
    for side, sgn in ((0, 1.0), (1, -1.0)):
        pv = props[:, side]
        pv[..., 0:2] = cj + sgn * dj
        pv[..., 2] = xs[:, None]
        pv[..., 3 + _P_LABEL] = CRACK
        pv[..., 3 + _P_CRACK] = crack.id
        pv[..., 3 + _P_U] = uu
        pv[..., 3 + _P_V] = (xs + 0.5 * L)[:, None]
        pv[..., 3 + _P_CX:3 + _P_CY + 1] = cj
        pv[..., 3 + _P_DX:3 + _P_DY + 1] = sgn * dj
        pv[..., 3 + _P_SIDE] = sgn
    return props.reshape(nr * 2 * Kp, _NPROP)


def _lobe_tris(nr, Kp, surface, pinch_lo, pinch_hi):
    """(T, 3) int64 triangles of the lobe's walls, mouth cap and end caps (before
    the merged vertices' degenerate triangles are dropped)."""
    def L_(j, k):
        return j * 2 * Kp + k

    def R_(j, k):
        return j * 2 * Kp + Kp + k

    tris = []
    jv = np.arange(nr - 1)[:, None]
    kv = np.arange(Kp - 1)[None, :]
    # left wall (outward +n): (Lk^j, Lk^j+1, Lk+1^j+1), (Lk^j, Lk+1^j+1, Lk+1^j)
    a, b, cc, dd = L_(jv, kv), L_(jv + 1, kv), L_(jv + 1, kv + 1), L_(jv, kv + 1)
    tris += [np.stack([a, b, cc], -1).reshape(-1, 3), np.stack([a, cc, dd], -1).reshape(-1, 3)]
    a, b, cc, dd = R_(jv, kv), R_(jv, kv + 1), R_(jv + 1, kv + 1), R_(jv + 1, kv)
    tris += [np.stack([a, b, cc], -1).reshape(-1, 3), np.stack([a, cc, dd], -1).reshape(-1, 3)]
    if surface:  # mouth cap, outside the log (outward -t)
        j1 = np.arange(nr - 1)
        tris += [np.stack([L_(j1, 0), R_(j1, 0), R_(j1 + 1, 0)], -1),
                 np.stack([L_(j1, 0), R_(j1 + 1, 0), L_(j1 + 1, 0)], -1)]
    k1 = np.arange(Kp - 1)
    if not pinch_lo:  # cap at the first row (outward -x)
        tris += [np.stack([L_(0, k1), L_(0, k1 + 1), R_(0, k1)], -1),
                 np.stack([L_(0, k1 + 1), R_(0, k1 + 1), R_(0, k1)], -1)]
    if not pinch_hi:
        jl = nr - 1
        tris += [np.stack([L_(jl, k1), R_(jl, k1), L_(jl, k1 + 1)], -1),
                 np.stack([L_(jl, k1 + 1), R_(jl, k1), R_(jl, k1 + 1)], -1)]
    return np.concatenate(tris).astype(np.int64)


def _crack_cutters(shapes: list):
    """The crack shapes as Manifolds (degenerate ones skipped) and the crack id of
    each cutter's original id."""
    import manifold3d as m3

    id_to_crack = {}
    cutters = []
    if shapes:
        cid0 = m3.Manifold.reserve_ids(len(shapes))
        for q, sh in enumerate(shapes):
            mesh = m3.Mesh64(vert_properties=np.ascontiguousarray(sh.mesh_props),
                             tri_verts=np.ascontiguousarray(sh.tris, dtype=np.uint32),
                             merge_from_vert=sh.merge_from.astype(np.uint32),
                             merge_to_vert=sh.merge_to.astype(np.uint32),
                             run_index=np.array([0, 3 * len(sh.tris)], dtype=np.uint32),
                             run_original_id=np.array([cid0 + q], dtype=np.uint32))
            man = m3.Manifold(mesh)
            if man.status() != m3.Error.NoError or man.volume() <= 0:
                continue  # a degenerate cutter (collapsed to nothing): skip it
            id_to_crack[cid0 + q] = sh.id
            cutters.append(man)
    return cutters, id_to_crack


def _union_cutters(cutters: list):
    """One manifold of all cutters: cutters whose bounding boxes overlap are
    unioned (manifold3d boolean), the disjoint groups then composed (a purely
    topological join, exact for disjoint solids and much cheaper than a union)."""
    import manifold3d as m3

    if len(cutters) == 1:
        return cutters[0]
    box = np.array([c.bounding_box() for c in cutters])  # (n, 6)
    lo, hi = box[:, :3], box[:, 3:]
    over = np.all((lo[:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :]), axis=2)
    from scipy.sparse.csgraph import connected_components

    _, comp = connected_components(over, directed=False)
    groups = []
    for g in range(comp.max() + 1):
        idx = np.flatnonzero(comp == g)
        groups.append(cutters[idx[0]] if len(idx) == 1 else
                      m3.Manifold.batch_boolean([cutters[i] for i in idx], m3.OpType.Add))
    if len(groups) == 1:
        return groups[0]
    compose = getattr(m3.Manifold, "compose", None)
    if compose is not None:
        return compose(groups)
    return m3.Manifold.batch_boolean(groups, m3.OpType.Add)  # pragma: no cover
