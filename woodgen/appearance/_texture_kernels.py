"""Numba kernels of the texture baker (woodgen.appearance.textures): triangle
rasterisation, value noise, the per-texel shading pass and the normal map.
They release the GIL, so Sections bake side by side in threads."""

from __future__ import annotations

import numpy as np
from numba import njit

from ..mesh.labels import CRACK
from ._colour_kernels import fractions, fresh, lab_to_linear, latewood, rough_f, weather_f
from .textures import (CAVITY_DEPTH, CAVITY_MIN, FIBRE_RELIEF, WEATHER_CHECK_CELL, WEATHER_CHECK_DEPTH,
                       WEATHER_CHECK_LENGTH)

@njit(cache=True, nogil=True)
def raster(px, attr, out, cover):
    """Rasterise triangles px (T, 3, 2) in pixel units (pixel (i, j) centre at
    (i + 0.5, j + 0.5)) with per-corner attributes attr (T, 3, C) into out
    (H, W, C); cover (H, W) is set to 1. Later triangles win on shared pixels."""
    H, W = cover.shape
    C = attr.shape[2]
    for t in range(px.shape[0]):
        x0, y0 = px[t, 0, 0], px[t, 0, 1]
        x1, y1 = px[t, 1, 0], px[t, 1, 1]
        x2, y2 = px[t, 2, 0], px[t, 2, 1]
        den = (y1 - y2) * (x0 - x2) + (x2 - x1) * (y0 - y2)
        if abs(den) < 1e-18:
            continue
        xmin = max(int(np.floor(min(x0, x1, x2) - 0.5)), 0)
        xmax = min(int(np.ceil(max(x0, x1, x2) - 0.5)), W - 1)
        ymin = max(int(np.floor(min(y0, y1, y2) - 0.5)), 0)
        ymax = min(int(np.ceil(max(y0, y1, y2) - 0.5)), H - 1)
        for j in range(ymin, ymax + 1):
            py = j + 0.5
            for i in range(xmin, xmax + 1):
                pxx = i + 0.5
                a = ((y1 - y2) * (pxx - x2) + (x2 - x1) * (py - y2)) / den
                b = ((y2 - y0) * (pxx - x2) + (x0 - x2) * (py - y2)) / den
                c = 1.0 - a - b
                if a < -1e-9 or b < -1e-9 or c < -1e-9:
                    continue
                for k in range(C):
                    out[j, i, k] = a * attr[t, 0, k] + b * attr[t, 1, k] + c * attr[t, 2, k]
                cover[j, i] = 1


@njit(cache=True, inline="always")
def _hash(ix, iy, seed):
    v = (ix * 0x27D4EB2F + iy * 0x165667B1 + seed * 0x9E3779B1) & 0xFFFFFFFF
    v = ((v ^ (v >> 15)) * 0x2C1B3C6D) & 0xFFFFFFFF
    v = ((v ^ (v >> 12)) * 0x297A2D39) & 0xFFFFFFFF
    v ^= v >> 15
    return (v & 0xFFFFFF) / float(0x7FFFFF) - 1.0

@njit(cache=True, inline="always")
def fbm1(x, y, seed, octaves):
    """Value-noise fBm in -1..1 at (x, y) (lattice units), seeded."""
    tot = 0.0
    amp = 1.0
    acc = 0.0
    for o in range(octaves):
        f = 2.0 ** o
        xx, yy = x * f, y * f
        xi, yi = np.int64(np.floor(xx)), np.int64(np.floor(yy))
        fx, fy = xx - xi, yy - yi
        sx, sy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
        so = np.int64(seed + 7919 * o)
        a, b = _hash(xi, yi, so), _hash(xi + 1, yi, so)
        c, d = _hash(xi, yi + 1, so), _hash(xi + 1, yi + 1, so)
        acc += amp * ((a + (b - a) * sx) * (1 - sy) + (c + (d - c) * sx) * sy)
        tot += amp
        amp *= 0.5
    return acc / tot

#: 8-bit sRGB of linear values 0..1 in SRGB_STEPS steps: the transfer curve's
#: steepest slope (12.92 x 255) moves less than 0.05 of a level a step, so the
#: table rounds as the formula does but in rare ties; the power law is the
#: costliest part of a texel otherwise.
SRGB_STEPS = 65536
_lin = np.linspace(0.0, 1.0, SRGB_STEPS + 1)
SRGB8 = np.rint(255.0 * np.where(_lin <= 0.0031308, 12.92 * _lin,
                                 1.055 * _lin ** (1.0 / 2.4) - 0.055)).clip(0, 255).astype(np.uint8)
del _lin

#: channels of the noise fields (:func:`noise_fields`)
N_STREAK, N_FINE, N_BLOTCH, N_STAIN = range(4)


@njit(cache=True, nogil=True)
def noise_fields(m_per_unit, seed, r0, r1, out):
    """The bake's seeded noise at the texels of rows r0..r1 of an (H, W) atlas,
    into out (H, W, 4): fibre streaks (fine around the log, long along it), fine
    end-grain speckle, broad weathering blotches on the side, end-grain stains.
    They depend only on the texel's place in the atlas (metres), so one
    computation serves every Section of a shared atlas."""
    H, W = out.shape[0], out.shape[1]
    for r in range(r0, r1):
        ny = (H - r - 0.5) / H * m_per_unit
        for c in range(W):
            nx = (c + 0.5) / W * m_per_unit
            out[r, c, 0] = fbm1(nx / 1.2e-3, ny / 40e-3, seed, 4)
            out[r, c, 1] = fbm1(nx / 0.35e-3, ny / 0.35e-3, seed + 1, 2)
            out[r, c, 2] = fbm1(nx / 60e-3, ny / 150e-3, seed + 2, 3)
            out[r, c, 3] = fbm1(nx / 25e-3, ny / 25e-3, seed + 3, 3)


@njit(cache=True, inline="always")
def weather_check(x, y, texel, seed, share, width):
    """Cover (0..1) of the texel at (x around, y along the log; m) by the small
    weathering checks of the side: one candidate a cell of WEATHER_CHECK_CELL,
    present with probability ``share``, a lens along the grain of half-length
    WEATHER_CHECK_LENGTH (drawn) and up to ``width`` wide in its middle,
    anti-aliased over the texel (m)."""
    cw, ch = WEATHER_CHECK_CELL
    ix = np.int64(np.floor(x / cw))
    best = 0.0
    for dy in range(-1, 2):
        iy = np.int64(np.floor(y / ch)) + dy
        if 0.5 * (_hash(ix, iy, seed) + 1.0) >= share:
            continue
        u0 = (ix + 0.5 + 0.35 * _hash(ix, iy, seed + 1)) * cw
        v0 = (iy + 0.5 + 0.5 * _hash(ix, iy, seed + 2)) * ch
        half = WEATHER_CHECK_LENGTH[0] + (WEATHER_CHECK_LENGTH[1] - WEATHER_CHECK_LENGTH[0]) * 0.5 * (
            _hash(ix, iy, seed + 3) + 1.0)
        s = (y - v0) / half
        if abs(s) >= 1.0:
            continue
        w = width * (0.5 + 0.25 * (_hash(ix, iy, seed + 4) + 1.0)) * (1.0 - s * s)
        # the slit follows the grain with a slight lean
        du = abs(x - (u0 + 0.02 * (y - v0) * _hash(ix, iy, seed + 5)))
        cover = min(max((0.5 * w - du) / texel + 0.5, 0.0), 1.0) * min(w / texel, 1.0)
        best = max(best, cover)
    return best


@njit(cache=True, nogil=True)
def shade(img, cover, edge, texel, noise, P, t, ring_width, band, radius, erosion, late_eros,
          check_share, check_width, m_per_unit, seed, rgb8, rough8, height):
    """Colour (sRGB), roughness and relief height (m) of every covered texel from
    the raster's attributes (textures._A_*), the distance to an edge (m; checks'
    mouths and arrises, darkened over ``band`` and rounded to ``radius``), the
    texel size (m) and the noise fields; the side's weathering checks
    (:func:`weather_check`) at their share of cells and width."""
    H, W = cover.shape
    tmp = np.empty(3)
    lab = np.empty(3)
    lin = np.empty(3)
    last_texel, con = -1.0, 0.0
    for r in range(H):
        for c in range(W):
            if cover[r, c] == 0:
                continue
            label = np.int64(np.rint(img[r, c, 0]))
            up = img[r, c, 1]
            ring = img[r, c, 2]
            phase = ring - np.floor(ring)
            hw = img[r, c, 4]
            tau = t - img[r, c, 6] if label == CRACK else t
            if texel[r, c] != last_texel:  # one texel size an island kind
                last_texel = texel[r, c]
                con = np.exp(-(2.5 * last_texel / ring_width) ** 2)  # appearance.ring_contrast
            fresh(P, label, hw, phase, con, tmp)
            fy, fg, fd = fractions(P, tau, label, up)
            weather_f(P, tmp, fy, fg, fd, label, phase, up, con, lab)
            streak = noise[r, c, 0]
            if label == 1:
                fine = noise[r, c, 1]
                lab[0] += 1.5 * fine
            else:
                fine = 0.0
                lab[0] += (3.0 + 0.4 * min(t, 10.0)) * streak  # fibres open up with age
            wc = 0.0
            if label == 0:  # uneven weathering: broad blotches, more with age
                lab[0] += (2.0 + 0.6 * min(t, 10.0)) * noise[r, c, 2]
                if check_share > 0.0:
                    wc = weather_check((c + 0.5) / W * m_per_unit, (H - r - 0.5) / H * m_per_unit,
                                       texel[r, c], seed + 17, check_share, check_width)
                    lab[0] *= 1.0 - 0.55 * wc
            if label == 1:  # end grain stains unevenly (water and dirt soak in), more with age
                lab[0] += (1.0 + 0.8 * min(tau, 10.0)) * noise[r, c, 3]
            e = max(edge[r, c], 0.0)
            if label != CRACK:  # edges of checks and arrises: darker (dirt), rounded
                lab[0] *= 1.0 - 0.35 * np.exp(-e / band)
            if label == CRACK:  # cavity: darker with depth into the check
                lab[0] *= CAVITY_MIN + (1.0 - CAVITY_MIN) * np.exp(-img[r, c, 5] / CAVITY_DEPTH)
            lab_to_linear(lab, lin)
            for k in range(3):
                rgb8[r, c, k] = SRGB8[np.int64(lin[k] * SRGB_STEPS + 0.5)]
            ro = min(max(rough_f(P, label, fg, phase, con) + 0.04 * streak + 0.1 * wc, 0.0), 1.0)
            rough8[r, c] = np.uint8(np.rint(ro * 255.0))
            relief = erosion * max(tau, 0.0) * (1.0 - late_eros)
            h = relief * (latewood(P, phase, con) - 1.0)
            if label == 1:
                h += FIBRE_RELIEF * 0.5 * fine
            else:
                h += (FIBRE_RELIEF + 0.5 * relief) * streak
            if label != CRACK and e < radius:  # a quarter circle down to the edge
                q = radius - e
                h -= radius - np.sqrt(max(radius * radius - q * q, 0.0))
            h -= WEATHER_CHECK_DEPTH * wc
            height[r, c] = h


@njit(cache=True, nogil=True)
def segment_distance(seg, reach, dist):
    """Distance, in texels, from every texel centre to the nearest of the line
    segments seg (S, 2, 2) (pixel units, (column, row)), into dist (H, W) where
    it is smaller than what dist holds; texels farther than ``reach`` from every
    segment are left alone. Analytic, so a mouth narrower than a texel draws a
    continuous line, not the specks its point samples would hit."""
    H, W = dist.shape
    for k in range(seg.shape[0]):
        ax, ay = seg[k, 0, 0], seg[k, 0, 1]
        bx, by = seg[k, 1, 0], seg[k, 1, 1]
        dx, dy = bx - ax, by - ay
        ln2 = dx * dx + dy * dy
        c0 = max(int(np.floor(min(ax, bx) - reach)), 0)
        c1 = min(int(np.ceil(max(ax, bx) + reach)), W - 1)
        r0 = max(int(np.floor(min(ay, by) - reach)), 0)
        r1 = min(int(np.ceil(max(ay, by) + reach)), H - 1)
        for r in range(r0, r1 + 1):
            py = r + 0.5
            for c in range(c0, c1 + 1):
                px = c + 0.5
                t = 0.0 if ln2 <= 0.0 else min(max(((px - ax) * dx + (py - ay) * dy) / ln2, 0.0), 1.0)
                ex, ey = px - (ax + t * dx), py - (ay + t * dy)
                d = np.sqrt(ex * ex + ey * ey)
                if d < dist[r, c]:
                    dist[r, c] = d


@njit(cache=True, nogil=True)
def fill_outside(cover, rgb8, rough8, height, texel):
    """Give every texel outside the islands (cover 0) the values of its nearest
    covered texel, so filtering and mipmaps do not bleed background into the
    surface. Two raster sweeps propagate the nearest seed (8-neighbour sequential
    Euclidean distance transform, Danielsson): O(texels), exact to within a texel
    of the true nearest in the few ambiguous places."""
    H, W = cover.shape
    BIG = np.int64(1) << 40
    sr = np.full((H, W), -1, np.int64)
    sc = np.full((H, W), -1, np.int64)
    dist = np.full((H, W), BIG, np.int64)
    any_ = False
    for r in range(H):
        for c in range(W):
            if cover[r, c] != 0:
                sr[r, c], sc[r, c], dist[r, c] = r, c, 0
                any_ = True
    if not any_:
        return
    for sweep in range(2):
        step = 1 if sweep == 0 else -1
        r0, r1 = (0, H) if sweep == 0 else (H - 1, -1)
        c0, c1 = (0, W) if sweep == 0 else (W - 1, -1)
        for r in range(r0, r1, step):
            for c in range(c0, c1, step):
                if dist[r, c] == 0:
                    continue
                for k in range(4):  # the neighbours already swept past
                    dr = -step if k < 3 else 0
                    dc = (k - 1) * step if k < 3 else -step
                    rr, cc = r + dr, c + dc
                    if rr < 0 or rr >= H or cc < 0 or cc >= W or sr[rr, cc] < 0:
                        continue
                    a, b = sr[rr, cc], sc[rr, cc]
                    dd = (a - r) * (a - r) + (b - c) * (b - c)
                    if dd < dist[r, c]:
                        dist[r, c], sr[r, c], sc[r, c] = dd, a, b
    for r in range(H):
        for c in range(W):
            if cover[r, c] == 0 and sr[r, c] >= 0:
                a, b = sr[r, c], sc[r, c]
                for k in range(3):
                    rgb8[r, c, k] = rgb8[a, b, k]
                rough8[r, c] = rough8[a, b]
                height[r, c] = height[a, b]
                texel[r, c] = texel[a, b]


@njit(cache=True, nogil=True)
def normals(height, texel_m, out):
    H, W = height.shape
    for r in range(H):
        for c in range(W):
            dx = 0.0 if c == 0 or c == W - 1 else 0.5 * (height[r, c + 1] - height[r, c - 1])
            dy = 0.0 if r == 0 or r == H - 1 else 0.5 * (height[r - 1, c] - height[r + 1, c])
            nx, ny = -dx / texel_m[r, c], -dy / texel_m[r, c]  # row 0 is the top: +v is up
            ln = np.sqrt(nx * nx + ny * ny + 1.0)
            out[r, c, 0] = np.uint8(np.rint((nx / ln * 0.5 + 0.5) * 255.0))
            out[r, c, 1] = np.uint8(np.rint((ny / ln * 0.5 + 0.5) * 255.0))
            out[r, c, 2] = np.uint8(np.rint((1.0 / ln * 0.5 + 0.5) * 255.0))
