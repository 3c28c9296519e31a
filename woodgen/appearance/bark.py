"""Bark textures: colour, roughness and relief of the bark's atlas island, and
the wood where bark lay.

A function of the surface point ``(u, x)`` (the bark's raw UV, recovered from each
texel's position in the ``('bark',)`` island, :mod:`woodgen.mesh.uvatlas`) and
of the layout (:func:`woodgen.simulation.bark.layout`, recomputed from the spec:
deterministic), so any texel of a piece shades the same whichever face covers
it (the hidden underside's shrunk UVs, :mod:`woodgen.mesh.bark`).

* **Crowns** (inside a piece's rectangle): the species' bark colour, varied per
  piece, with a pattern in colour and height (metres, into the normal map):
  ``strips`` (hinoki, sugi) fine fibres along the log and lighter, redder
  bands where the outer layer has peeled; ``plates`` (pines, larch, spruce)
  flakes in layers, lighter where a flake has come off; ``ridges`` (oak,
  Douglas fir) coarse fibres along the ridge crossed by fine transverse checks.
  Darker towards the fissures (occlusion, as deep as the relief).
* **Walls** (unfolded into the fissures, outside the rectangle by their height
  below the crown): from the outer colour at the rim to the fissure / inner
  bark colour at the foot; also the bark's ring on the end faces.
* **Side texels** (the wood) by the piece whose column and row they lie in:
  under an attached piece (seen only in its fissures and at a split over a
  check) the inner bark's colour; where the piece has fallen, the side's own
  weathered colour blended back towards the fresh wood by
  ``exp(-(t - t_fall) / greying_time)`` (the species' greying time; wood just
  bared has had less time to grey), so newly bared patches read paler than
  wood bared years ago.
"""

from __future__ import annotations

import threading

import numpy as np

from . import colour as ap
from ..mesh.labels import BARK, SIDE
from .params import A_LABEL

#: Greying of the outer bark outdoors: share of the way to grey, and its time, years.
BARK_GREY, BARK_GREY_YEARS = 0.45, 2.5
#: Spread of the crown's brightness between pieces (weathered or fresh-broken), by pattern.
PIECE_SHADE = {"ridges": 0.3, "plates": 0.45, "strips": 0.25}
#: Roughness of bark crowns and fissures (8-bit).
ROUGH_CROWN, ROUGH_FISSURE = 232, 250


def _hash(i: np.ndarray, j: np.ndarray, seed: int) -> np.ndarray:
    """Deterministic uniform [0, 1) per integer lattice point (64-bit mixing)."""
    with np.errstate(over="ignore"):
        h = (i.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)) ^ (j.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F))
        h ^= np.uint64(seed & 0xFFFFFFFF) * np.uint64(0x165667B19E3779F9)
        h ^= h >> np.uint64(29)
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(32)
    return (h >> np.uint64(11)).astype(np.float64) / float(1 << 53)


def vnoise(a: np.ndarray, b: np.ndarray, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1) at (a, b) in lattice units."""
    i0, j0 = np.floor(a), np.floor(b)
    fa, fb = a - i0, b - j0
    fa, fb = fa * fa * (3 - 2 * fa), fb * fb * (3 - 2 * fb)
    i0 = i0.astype(np.int64) + (1 << 20)
    j0 = j0.astype(np.int64) + (1 << 20)
    v00, v10 = _hash(i0, j0, seed), _hash(i0 + 1, j0, seed)
    v01, v11 = _hash(i0, j0 + 1, seed), _hash(i0 + 1, j0 + 1, seed)
    return (v00 * (1 - fa) + v10 * fa) * (1 - fb) + (v01 * (1 - fa) + v11 * fa) * fb


def _lin(hexval: str) -> np.ndarray:
    return ap.srgb_to_linear(ap.hex_to_srgb(hexval))


def locate(lay, u: np.ndarray, x: np.ndarray, full: bool = False):
    """(piece (n,), inside distance to the piece's edge (n,), m: negative outside
    it, in a fissure) of points (u, x), by the layout's wandering fissures and
    jagged ends (:class:`woodgen.simulation.bark.BarkLayout`). With ``full``
    also the column fraction s, the depth factor and the half width (m) of the nearest fissure."""
    perim, L = lay.perimeter, lay.length
    u = np.mod(np.asarray(u, float), 1.0)
    x = np.asarray(x, float)
    C = len(lay.col_tau)
    # the column: by the fissures' mean positions, then one step either way
    # (a fissure never wanders past half its columns' widths)
    u0 = np.mod(u - lay.spiral * x, 1.0)  # the fissures' mean lines wind round by the spiral
    j = np.clip(np.searchsorted(lay.col_u, u0, side="right") - 1, 0, C - 1)
    u = np.where(u - u0 > 0.5, u - 1.0, np.where(u0 - u > 0.5, u + 1.0, u))
    for _ in range(2):
        lo_c, hi_c = lay.curve_u(j, x), lay.curve_u(j + 1, x)
        j = np.where(u < lo_c, j - 1, np.where(u >= hi_c, j + 1, j))
        u = np.where(j < 0, u + 1.0, np.where(j >= C, u - 1.0, u))
        j = np.mod(j, C)
    s = lay.column_s(j, u, x)
    # the piece: by the pieces' nominal starts in the column, then by the jagged ends
    key_p = lay.col + (lay.x0 + 0.5 * L) / (L * 1.000001)
    order = np.argsort(key_p, kind="stable")
    key_t = j + np.clip(x + 0.5 * L, 0.0, L) / (L * 1.000001)
    k = order[np.clip(np.searchsorted(key_p[order], key_t, side="right") - 1, 0, len(order) - 1)]
    P = len(lay.col)
    for _ in range(2):
        b0, b1 = lay.break_of[k, 0], lay.break_of[k, 1]
        below = (b0 >= 0) & (x < lay.break_x(np.maximum(b0, 0), s))
        above = (b1 >= 0) & (x >= lay.break_x(np.maximum(b1, 0), s))
        k = np.clip(np.where(below, k - 1, np.where(above, k + 1, k)), 0, P - 1)
    hl, hr = lay.half_u(j, x), lay.half_u(j + 1, x)
    dl = (u - (lay.curve_u(j, x) + hl)) * perim
    dr = ((lay.curve_u(j + 1, x) - hr) - u) * perim
    lo, hi = lay.end_x(k, s)
    dx = np.minimum(x - lo, hi - x)
    d = np.minimum(np.minimum(dl, dr), dx)
    if not full:
        return k, d
    near_l = dl < dr
    depth = np.where(near_l, lay.depth(j, x), lay.depth(j + 1, x))
    cross = dx < np.minimum(dl, dr)
    depth = np.where(cross, 1.0, depth)
    half = np.where(cross, lay.fissure_u, np.where(near_l, hl, hr)) * perim
    return k, d, s, depth, half


def _texel_uv(isl, rows, cols, size):
    """Raw UV of texel centres (rows, cols) of atlas island ``isl``."""
    a = np.stack([(cols + 0.5) / size, 1.0 - (rows + 0.5) / size], axis=1)
    return isl.to_raw(a)


def _flakes(u_m, x_m, across: float, along: float, seed: int, crack_w: float = 0.0009):
    """(brightness 0..1, height 0..1, crack 0..1) of flakes: cells of a warped
    brick grid ``across`` x ``along`` (m), each its own height and shade, split
    by thin cracks along their borders."""
    warp = vnoise(u_m / (2.0 * across), x_m / (1.5 * along), seed)
    a = u_m / across + 0.8 * (warp - 0.5)
    col = np.floor(a)
    b = x_m / along + _hash(col.astype(np.int64) + (1 << 20), np.zeros_like(col, np.int64), seed + 1) \
        + 0.6 * (vnoise(u_m / across, x_m / (0.7 * along), seed + 2) - 0.5)
    row = np.floor(b)
    fa, fb = a - col, b - row
    e = np.minimum(np.minimum(fa, 1 - fa) * across, np.minimum(fb, 1 - fb) * along)
    ci, ri = col.astype(np.int64) + (1 << 20), row.astype(np.int64) + (1 << 20)
    crack = np.clip(1.0 - e / crack_w, 0.0, 1.0)
    return _hash(ci, ri, seed + 3), _hash(ci, ri, seed + 4), crack


def _pattern(fig, u_m, x_m, seed, piece):
    """(relative brightness, height m, redness 0..1) of the crown pattern."""
    kind = fig["pattern"]
    t = float(fig["thickness"])
    pv = _hash(piece, np.zeros_like(piece), seed + 7)
    if kind == "strips":
        f1 = vnoise(u_m / 0.003, x_m / 0.2, seed)  # fibres along the log
        gap = np.clip(1.0 - np.abs(vnoise(u_m / 0.007, x_m / 0.45, seed + 14) - 0.5) / 0.05, 0.0, 1.0)
        f2 = vnoise(u_m / 0.0045, x_m / 0.25, seed + 1)
        peel = vnoise(u_m / 0.012, x_m / 0.12, seed + 2)
        peeled = np.clip((peel - 0.62) / 0.08, 0.0, 1.0)
        f3 = vnoise(u_m / 0.0008, x_m / 0.03, seed + 6)
        bright = 0.45 + 0.45 * f1 + 0.35 * f2 * f2 + 0.15 * f3 + 0.25 * peeled - 0.45 * gap
        height = 0.0009 * (f1 - 0.5) + 0.0005 * f2 + 0.0003 * f3 - 0.0008 * peeled - 0.0007 * gap
        red = 0.7 * peeled
    elif kind == "plates":
        s = fig["piece_width"]
        fl = vnoise(u_m / (0.18 * s), x_m / (0.12 * s), seed)
        layers = np.floor(fl * 4.0) / 4.0
        edge = np.abs(fl * 4.0 - np.round(fl * 4.0))
        fine = vnoise(u_m / 0.002, x_m / 0.002, seed + 3)
        sb, sh, crack = _flakes(u_m, x_m, 0.22 * s, 0.16 * s, seed + 13)
        bright = 0.75 + 0.3 * layers + 0.15 * sb + 0.12 * fine - 0.25 * np.clip(0.12 - edge, 0, 1) / 0.12 - 0.4 * crack
        height = 0.0012 * layers + 0.0006 * sh + 0.0002 * fine - 0.0010 * crack
        red = 0.45 * layers + 0.2 * crack
    else:  # ridges: blocky flakes on the ridge's top, split by fine cracks, fibres along
        f1 = vnoise(u_m / 0.003, x_m / 0.05, seed)
        bright_f, height_f, crack = _flakes(u_m, x_m, 0.012, 0.045, seed + 12, 0.0016)
        fine = vnoise(u_m / 0.0015, x_m / 0.0015, seed + 5)
        bright = 0.78 + 0.35 * bright_f + 0.15 * f1 + 0.08 * fine - 0.45 * crack
        height = 0.0018 * height_f + 0.0004 * (f1 - 0.5) - 0.0015 * crack + 0.0002 * fine
        red = 0.12 * f1 + 0.25 * crack
    # pieces differ: weathered or fresh-broken, redder or greyer (woodgen estimate)
    pr = _hash(piece, np.ones_like(piece), seed + 8)
    bright *= 1.0 + PIECE_SHADE[kind] * (pv - 0.5)
    red = np.clip(red + 0.5 * (pr - 0.5), 0.0, 1.0)
    return bright, np.minimum(height, 0.3 * t), red


#: Per-texel fields of an island that do not change with the Section (the
#: layout's piece, distance to its edge, the crown pattern), by island and
#: size: the stable topology's Sections share one atlas, so they are computed
#: once a size (a few entries; the same values as computing them each bake).
_FIELDS: dict = {}
_FIELDS_LOCK = threading.Lock()
_FIELDS_MAX = 4


def _window(isl, size: int, pad: int = 2) -> tuple:
    """(row0, col0, rows, cols) of the texels an atlas island covers, padded."""
    c0 = max(int(np.floor(isl.offset[0] * size)) - pad, 0)
    c1 = min(int(np.ceil((isl.offset[0] + isl.size[0]) * size)) + pad, size)
    r0 = max(int(np.floor((1.0 - isl.offset[1] - isl.size[1]) * size)) - pad, 0)
    r1 = min(int(np.ceil((1.0 - isl.offset[1]) * size)) + pad, size)
    return r0, c0, max(r1 - r0, 0), max(c1 - c0, 0)


def _in_window(isl, size: int, rows: np.ndarray, cols: np.ndarray) -> tuple:
    """The texels (rows, cols) inside an island's window (:func:`_window`): the
    label image also marks texels of other islands with the same label (the
    branch stubs' island shades as the side)."""
    r0, c0, nr, nc = _window(isl, size)
    keep = (rows >= r0) & (rows < r0 + nr) & (cols >= c0) & (cols < c0 + nc)
    return rows[keep], cols[keep]


def _island_fields(lay, fig, isl, size: int, seed: int, which: str):
    """({name: (rows, cols) array over the island's window}, (row0, col0)):
    ``u``, ``x`` (the layout's centred x), ``k`` (piece) and for the bark island
    ``d``, ``bright``, ``h``, ``red`` (:func:`locate`, :func:`_pattern`)."""
    key = (which, int(size), isl.offset.tobytes(), isl.scale.tobytes(), isl.raw_min.tobytes(), isl.size.tobytes(),
           int(seed), lay.length, lay.perimeter, tuple(sorted((k, v) for k, v in fig.items() if k != "sources")))
    with _FIELDS_LOCK:
        hit = _FIELDS.get(key)
    if hit is not None:
        return hit
    r0, c0, nr, nc = _window(isl, size)
    rows, cols = np.meshgrid(np.arange(r0, r0 + nr), np.arange(c0, c0 + nc), indexing="ij")
    uv = _texel_uv(isl, rows.ravel(), cols.ravel(), size)
    if which == "side":
        uv[:, 1] -= 0.5 * lay.length  # the side's raw v is m from the -X end; the layout's x is centred
    k, d, _, depth, half = locate(lay, uv[:, 0], uv[:, 1], full=True)
    out = {"u": uv[:, 0], "x": uv[:, 1], "k": k}
    bright, h, red = _pattern(fig, uv[:, 0] * lay.perimeter, uv[:, 1], seed, k)
    out.update(d=d, bright=bright, h=h, red=red, depth=depth, half=half)
    out = {n: a.reshape(nr, nc) for n, a in out.items()}
    with _FIELDS_LOCK:
        if len(_FIELDS) >= _FIELDS_MAX:
            _FIELDS.pop(next(iter(_FIELDS)))
        _FIELDS[key] = (out, (r0, c0))
    return out, (r0, c0)


#: Side texels under attached bark within this of the piece's edge shade as the inner bark, m.
SIDE_INNER_BAND = 0.0015
#: Strips fray at their long edges: the frayed band's width (m) at the loosening onset and per year after it.
FRAY_M, FRAY_M_PER_YEAR = 0.002, 0.0012


def _shade(lay, fig, f: dict, outer, fissure, t: float, seed: int):
    """(linear RGB (n, 3), roughness 8-bit (n,), height m (n,)) of bark texels
    from their fields (:func:`_island_fields`): crowns (d >= 0) by the pattern,
    darker towards the fissures by the fissure's depth there; walls (d < 0) from
    the outer colour at the rim to the inner bark at the foot, deeper furrows
    darker; strips fray at their long edges, more with age."""
    k, d, bright, h, red, depth = (np.asarray(f[n]) for n in ("k", "d", "bright", "h", "red", "depth"))
    d, bright, h, red, depth = (a.astype(np.float64) for a in (d, bright, h, red, depth))
    u = f["u"].astype(np.float64)
    x = f["x"].astype(np.float64)
    crown = lay.crown[k]
    u_m = u * lay.perimeter
    pw = float(fig["piece_width"])
    occl = np.clip(d / (0.25 * pw), 0.0, 1.0) ** (0.5 + depth)
    base = outer[None, :] * (bright * (0.7 + 0.3 * occl))[:, None]
    base = base * (1 - red[:, None] * 0.5) + fissure[None, :] * (red[:, None] * 0.5) * bright[:, None]
    if fig["pattern"] == "strips":  # frayed edges: fibres parting from the strip, lighter and redder
        fw = FRAY_M + FRAY_M_PER_YEAR * max(float(t) - 0.5 * float(fig["loosening_onset"]), 0.0)
        fw = fw * (0.5 + vnoise(x / 0.07, u_m / 0.05, seed + 21))
        fib = vnoise(u_m / 0.0009, x / 0.05, seed + 22)
        fray = (d >= 0) & (d < fw)
        parted = fray & (fib < 0.45)
        base = np.where(parted[:, None], fissure[None, :] * 0.7, base)
        lifted = fray & ~parted
        base = np.where(lifted[:, None], base * 1.25 + 0.08 * fissure[None, :], base)
        h = np.where(parted, h - 0.0008, np.where(lifted, h + 0.0004, h))
    # the wall's UVs span 0.9 of the half fissure (woodgen.mesh.bark): rim to foot
    wall = np.clip(-d / np.maximum(0.9 * np.asarray(f["half"], float), 1e-5), 0.0, 1.0)
    inside = d >= 0
    wcol = outer[None, :] * (1 - wall[:, None]) + fissure[None, :] * wall[:, None]
    wcol = wcol * ((0.45 + 0.3 * vnoise(u_m / 0.002, x / 0.002, seed + 9)) * (1.25 - 0.45 * depth)
                   * (0.8 + 0.4 * vnoise(u_m / 0.02, x / 0.15, seed + 10)))[:, None]
    # outer bark bleaches and greys outdoors (woodgen estimate: a third of
    # the way to its own grey within a few years, as weathered bark on
    # downed logs reads greyer than fresh bark)
    g = BARK_GREY * (1.0 - np.exp(-t / BARK_GREY_YEARS)) * np.clip(0.4 + 0.6 * bright - 0.3 * red, 0, 1)
    lum = base @ np.array([0.2126, 0.7152, 0.0722])
    base = base * (1 - g[:, None]) + (1.1 * lum)[:, None] * g[:, None]
    lin = np.where(inside[:, None], base, wcol)
    rough = np.where(inside, ROUGH_CROWN, ROUGH_FISSURE).astype(np.uint8)
    hgt = np.where(inside, h, -0.0008 * wall * (0.5 + depth))
    return lin, rough, hgt


def apply(mesh, spec, size: int, img, cover, rgb8, rough8, height, t: float, species, table) -> None:
    """Shade the bark island and the side texels where bark lies or lay (module
    docstring), in place. ``table``: linear to 8-bit sRGB
    (:func:`woodgen.appearance.textures.srgb8_table`)."""
    fig = spec.resolved_bark() if hasattr(spec, "resolved_bark") else None
    atlas = mesh.meta.get("atlas")
    if fig is None or atlas is None:
        return
    from ..simulation.bark import layout

    lay = layout(fig, float(mesh.meta.get("diameter", spec.diameter)), float(mesh.meta.get("length", spec.length)),
                 int(spec.seed))
    seed = int(spec.seed) * 7919 + 17
    to8 = lambda lin: table[np.rint(np.clip(lin, 0.0, 1.0) * (len(table) - 1)).astype(np.int64)]  # noqa: E731
    outer, fissure = _lin(fig["colour"]), _lin(fig["fissure_colour"])
    lab = np.rint(img[..., A_LABEL])
    covered = cover > 0
    isl = atlas.island(("bark",))
    if isl is not None:
        rows, cols = _in_window(isl, size, *np.nonzero(covered & (lab == BARK)))
        if len(rows):
            f, (r0, c0) = _island_fields(lay, fig, isl, size, seed, "bark")
            rr, cc = rows - r0, cols - c0
            lin, rough, hgt = _shade(lay, fig, {n: a[rr, cc] for n, a in f.items()}, outer, fissure, t, seed)
            rgb8[rows, cols] = to8(lin)
            rough8[rows, cols] = rough
            height[rows, cols] = hgt
    isl = atlas.island(("side",))
    if isl is not None:
        rows, cols = _in_window(isl, size, *np.nonzero(covered & (lab == SIDE)))
        if len(rows):
            f, (r0, c0) = _island_fields(lay, fig, isl, size, seed, "side")
            rr, cc = rows - r0, cols - c0
            k = f["k"][rr, cc]
            uv = np.stack([f["u"][rr, cc], f["x"][rr, cc]], axis=1).astype(np.float64)
            on = lay.fall[k] > t
            # under attached bark: the inner bark in the fissures and a band in from
            # each piece's edge (seen in the fissures, at splits and under a lifting
            # edge), the piece's own crown elsewhere (hidden at level 0; what the
            # levels of detail without the shells show: woodgen.mesh.lod)
            inner = fissure * 0.6
            sub = {n: a[rr, cc][on] for n, a in f.items()}
            lin, rough, _ = _shade(lay, fig, sub, outer, fissure, t, seed)
            band = (sub["d"] < SIDE_INNER_BAND)[:, None]
            dark = inner[None, :] * (0.8 + 0.4 * vnoise(uv[on, 0] * lay.perimeter / 0.002,
                                                        uv[on, 1] / 0.01, seed + 11))[:, None]
            ri, ci = rows[on], cols[on]
            rgb8[ri, ci] = to8(np.where(band, dark, lin))
            rough8[ri, ci] = np.where(band[:, 0], ROUGH_FISSURE, rough).astype(np.uint8)
            # bared: back towards fresh wood by the time since the piece fell
            off = ~on
            w = np.exp(-(t - lay.fall[k[off]]) / max(float(species.greying_time), 1e-6))
            fresh = _lin(species.colours["sapwood"]) * 0.7  # stained by the cambium's remains
            cur = ap.srgb_to_linear(rgb8[rows[off], cols[off]].astype(float) / 255.0)
            rgb8[rows[off], cols[off]] = to8(cur * (1 - w[:, None]) + fresh[None, :] * w[:, None])
