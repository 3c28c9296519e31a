"""Numba kernels of the texture baker (woodgen.textures): triangle
rasterisation, value noise, the per-texel shading pass and the normal map.
They release the GIL, so Sections bake side by side in threads."""

from __future__ import annotations

import numpy as np
from numba import njit

from ._appearance_kernels import fresh, lab_to_srgb, latewood, rough, weather
from .textures import CAVITY_DEPTH, CAVITY_MIN, FIBRE_RELIEF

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

@njit(cache=True, nogil=True)
def fbm(x, y, seed, octaves, out):
    for n in range(x.shape[0]):
        out[n] = fbm1(x[n], y[n], seed, octaves)


@njit(cache=True, nogil=True)
def shade(img, cover, edge, texel, P, t, seed, m_per_unit, ring_width, band, erosion, late_eros,
          rgb8, rough8, height):
    H, W = cover.shape
    tmp = np.empty(3)
    lab = np.empty(3)
    srgb = np.empty(3)
    for r in range(H):
        ny = (H - r - 0.5) / H * m_per_unit
        for c in range(W):
            if cover[r, c] == 0:
                continue
            nx = (c + 0.5) / W * m_per_unit
            label = np.int64(np.rint(img[r, c, 0]))
            up = img[r, c, 1]
            ring = img[r, c, 2]
            phase = ring - np.floor(ring)
            hw = img[r, c, 4]
            tau = t - img[r, c, 6] if label == 2 else t
            d = texel[r, c] / ring_width
            con = np.exp(-(2.5 * d) ** 2)  # appearance.ring_contrast
            fresh(P, label, hw, phase, con, tmp)
            weather(P, tmp, tau, label, phase, up, con, lab)
            streak = fbm1(nx / 1.2e-3, ny / 40e-3, seed, 4)  # fibres: fine around, long along
            if label == 1:
                fine = fbm1(nx / 0.35e-3, ny / 0.35e-3, seed + 1, 2)
                lab[0] += 1.5 * fine
            else:
                fine = 0.0
                lab[0] += (3.0 + 0.4 * min(t, 10.0)) * streak  # fibres open up with age
            if label == 0:  # uneven weathering: broad blotches, more with age
                lab[0] += (2.0 + 0.6 * min(t, 10.0)) * fbm1(nx / 60e-3, ny / 150e-3, seed + 2, 3)
                lab[0] *= 1.0 - 0.35 * np.exp(-max(edge[r, c], 0.0) / band)  # check edges
            if label == 1:  # end grain stains unevenly (water and dirt soak in), more with age
                lab[0] += (1.0 + 0.8 * min(tau, 10.0)) * fbm1(nx / 25e-3, ny / 25e-3, seed + 3, 3)
            if label == 2:  # cavity: darker with depth into the check
                lab[0] *= CAVITY_MIN + (1.0 - CAVITY_MIN) * np.exp(-img[r, c, 5] / CAVITY_DEPTH)
            lab_to_srgb(lab, srgb)
            for k in range(3):
                rgb8[r, c, k] = np.uint8(min(max(np.rint(srgb[k] * 255.0), 0.0), 255.0))
            ro = min(max(rough(P, label, tau, phase, up, con) + 0.04 * streak, 0.0), 1.0)
            rough8[r, c] = np.uint8(np.rint(ro * 255.0))
            relief = erosion * max(tau, 0.0) * (1.0 - late_eros)
            h = relief * (latewood(P, phase, con) - 1.0)
            if label == 1:
                h += FIBRE_RELIEF * 0.5 * fine
            else:
                h += (FIBRE_RELIEF + 0.5 * relief) * streak
            height[r, c] = h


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
