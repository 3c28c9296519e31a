"""The texture baker's numba kernels (woodgen._texture_kernels) against plain
numpy twins on random inputs: rasterisation, value noise, segment distance,
the nearest-texel fill and the normal map. (``shade`` composes the colour
model's kernels, which tests/test_appearance.py checks against numpy, with
these; tests/test_textures.py checks its output's physics.)"""

import numpy as np
import pytest
from scipy import ndimage

from woodgen.appearance import _texture_kernels as TK


def raster_np(px, attr, H, W):
    out = np.zeros((H, W, attr.shape[2]), np.float32)
    cover = np.zeros((H, W), np.uint8)
    jj, ii = np.mgrid[0:H, 0:W]
    cx, cy = ii + 0.5, jj + 0.5
    for t in range(len(px)):
        (x0, y0), (x1, y1), (x2, y2) = px[t]
        den = (y1 - y2) * (x0 - x2) + (x2 - x1) * (y0 - y2)
        if abs(den) < 1e-18:
            continue
        a = ((y1 - y2) * (cx - x2) + (x2 - x1) * (cy - y2)) / den
        b = ((y2 - y0) * (cx - x2) + (x0 - x2) * (cy - y2)) / den
        c = 1.0 - a - b
        inside = (a >= -1e-9) & (b >= -1e-9) & (c >= -1e-9)
        for k in range(attr.shape[2]):
            out[..., k] = np.where(inside, a * attr[t, 0, k] + b * attr[t, 1, k] + c * attr[t, 2, k], out[..., k])
        cover[inside] = 1
    return out, cover


def hash_np(ix, iy, seed):
    m = np.int64(0xFFFFFFFF)
    v = (ix * 0x27D4EB2F + iy * 0x165667B1 + seed * 0x9E3779B1) & m
    v = ((v ^ (v >> 15)) * 0x2C1B3C6D) & m
    v = ((v ^ (v >> 12)) * 0x297A2D39) & m
    v ^= v >> 15
    return (v & 0xFFFFFF) / float(0x7FFFFF) - 1.0


def fbm_np(x, y, seed, octaves):
    tot, amp, acc = 0.0, 1.0, 0.0
    for o in range(octaves):
        f = 2.0 ** o
        xx, yy = x * f, y * f
        xi, yi = np.floor(xx).astype(np.int64), np.floor(yy).astype(np.int64)
        fx, fy = xx - xi, yy - yi
        sx, sy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
        so = np.int64(seed + 7919 * o)
        a, b = hash_np(xi, yi, so), hash_np(xi + 1, yi, so)
        c, d = hash_np(xi, yi + 1, so), hash_np(xi + 1, yi + 1, so)
        acc = acc + amp * ((a + (b - a) * sx) * (1 - sy) + (c + (d - c) * sx) * sy)
        tot += amp
        amp *= 0.5
    return acc / tot


def segment_distance_np(seg, H, W):
    jj, ii = np.mgrid[0:H, 0:W]
    p = np.stack([ii + 0.5, jj + 0.5], -1).reshape(-1, 1, 2)
    a, b = seg[:, 0][None], seg[:, 1][None]
    d = b - a
    ln2 = (d ** 2).sum(-1)
    t = np.clip(((p - a) * d).sum(-1) / np.where(ln2 > 0, ln2, 1.0), 0, 1)
    q = a + t[..., None] * d
    return np.sqrt(((p - q) ** 2).sum(-1)).min(axis=1).reshape(H, W)


def normals_np(height, texel):
    dx = np.zeros_like(height)
    dy = np.zeros_like(height)
    dx[:, 1:-1] = 0.5 * (height[:, 2:] - height[:, :-2])
    dy[1:-1, :] = 0.5 * (height[:-2, :] - height[2:, :])
    nx, ny = -dx / texel, -dy / texel
    ln = np.sqrt(nx * nx + ny * ny + 1.0)
    out = np.stack([nx / ln, ny / ln, 1.0 / ln], -1)
    return np.rint((out * 0.5 + 0.5) * 255.0).astype(np.uint8)


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_raster_matches_its_twin(rng):
    H = W = 48
    px = rng.uniform(-4, 52, (30, 3, 2))
    attr = rng.normal(size=(30, 3, 2))
    out = np.zeros((H, W, 2), np.float32)
    cover = np.zeros((H, W), np.uint8)
    TK.raster(px, attr, out, cover)
    o2, c2 = raster_np(px, attr, H, W)
    np.testing.assert_array_equal(cover, c2)
    np.testing.assert_allclose(out, o2, rtol=0, atol=1e-5)


def test_noise_fields_match_the_numpy_value_noise(rng):
    H, W, m, seed = 40, 56, 0.7, 11
    out = np.empty((H, W, 4))
    TK.noise_fields(m, np.int64(seed), 0, H, out)
    rr, cc = np.mgrid[0:H, 0:W]
    ny, nx = (H - rr - 0.5) / H * m, (cc + 0.5) / W * m
    want = [fbm_np(nx / 1.2e-3, ny / 40e-3, seed, 4), fbm_np(nx / 0.35e-3, ny / 0.35e-3, seed + 1, 2),
            fbm_np(nx / 60e-3, ny / 150e-3, seed + 2, 3), fbm_np(nx / 25e-3, ny / 25e-3, seed + 3, 3)]
    for k in range(4):
        np.testing.assert_allclose(out[..., k], want[k], rtol=0, atol=1e-12)
    assert np.abs(out).max() <= 1.0 and out[..., 0].std() > 0.1


def test_segment_distance_matches_its_twin(rng):
    H, W = 40, 30
    seg = rng.uniform(0, 40, (12, 2, 2))
    seg[3, 1] = seg[3, 0]  # a zero-length segment: a point
    d = np.full((H, W), np.inf)
    TK.segment_distance(seg, 6.0, d)
    want = segment_distance_np(seg, H, W)
    near = want <= 6.0 - 1.5  # inside every segment's reach box for sure
    np.testing.assert_allclose(d[near], want[near], rtol=0, atol=1e-12)
    assert np.all(d[np.isfinite(d)] >= want[np.isfinite(d)] - 1e-12)


def test_fill_outside_copies_a_nearest_covered_texel(rng):
    H, W = 64, 50
    cover = (ndimage.gaussian_filter(rng.random((H, W)), 4) > 0.52).astype(np.uint8)
    assert 0.05 < cover.mean() < 0.6
    rgb = rng.integers(0, 255, (H, W, 3)).astype(np.uint8)
    rough = rng.integers(0, 255, (H, W)).astype(np.uint8)
    height = rng.normal(size=(H, W))
    texel = rng.random((H, W)) + 1.0
    ids = np.arange(H * W, dtype=float).reshape(H, W)  # which texel each value came from
    before = (rgb.copy(), rough.copy(), height.copy())
    TK.fill_outside(cover, rgb, rough, height, ids)
    inside = cover > 0
    for a, b in zip((rgb, rough, height), before):
        np.testing.assert_array_equal(a[inside], b[inside])  # covered texels untouched
    src = ids.astype(np.int64)
    sr, sc = np.divmod(src, W)
    assert inside[sr, sc].all()  # every texel now holds a covered texel's values
    np.testing.assert_array_equal(rgb, before[0][sr, sc])
    np.testing.assert_array_equal(height, before[2][sr, sc])
    rr, cc = np.mgrid[0:H, 0:W]
    dist = np.hypot(sr - rr, sc - cc)
    exact = ndimage.distance_transform_edt(~inside)
    assert np.all(dist <= exact + 1.5)  # nearest to within the propagation's ties
    assert np.mean(np.abs(dist - exact) < 1e-9) > 0.9


def test_normals_match_their_twin(rng):
    height = ndimage.gaussian_filter(rng.normal(size=(33, 41)), 2) * 1e-3
    texel = np.full(height.shape, 1e-3)
    texel[:, 20:] = 0.5e-3
    out = np.empty(height.shape + (3,), np.uint8)
    TK.normals(height, texel, out)
    np.testing.assert_array_equal(out, normals_np(height, texel))
