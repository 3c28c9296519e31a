"""Baked textures of one log mesh: base colour (sRGB), roughness and a
tangent-space normal map (linear), in the mesh's UV atlas (:mod:`woodgen.uvatlas`).

Every texel is evaluated from the model, not painted:

* **what wood is there**: the mesh's faces are rasterised into the atlas with
  their attributes (surface label, the normal's vertical component, continuous
  ring position, heartwood, depth into a crack, the Section its crack opened);
  on the end faces the *lattice's* triangles, at this Section's node positions,
  are rasterised too, so the growth rings are as fine as the lattice resolves
  them (a ring position per node, interpolated linearly: the earlywood/latewood
  bands come from its fractional part per texel);
* **its colour and roughness with age**: :mod:`woodgen.appearance` (the same
  model as ``displayColor``), plus a cavity term in cracks (darker with depth),
  darkened check edges on the side, and seeded fibre streaks along the grain;
* **relief**: a height field (earlywood eroded below latewood by
  ``appearance.relief_depth``, fibre grooves along the side, fibres in crack
  walls), turned into a normal map by finite differences in metres, with the
  OpenGL convention (+Y = +v, what glTF and UsdPreviewSurface expect).

Texels outside every island are filled from the nearest texel inside (so
filtering and mipmaps do not bleed background into the surface). The image's
first row is the top of the texture (v = 1), as PNG files are read by USD and,
with v flipped in the texture coordinates, by glTF. Deterministic: the noise is
seeded by ``spec.seed``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import appearance as ap

SIDE, END, CRACK = 0, 1, 2
#: Maps of a texture set, and their file suffixes.
MAPS = ("base_color", "roughness", "normal")
#: Depth into a check over which its walls darken (cavity occlusion), m.
CAVITY_DEPTH = 0.008
#: Darkest cavity factor on lightness (deep inside a check).
CAVITY_MIN = 0.25
#: Width of the darkened band along a check's edges on the side: fresh, and its
#: growth per year of exposure, m.
EDGE_BAND, EDGE_BAND_PER_YEAR = 0.8e-3, 0.5e-3
#: Relief of fresh sawn/split wood (fibres), m.
FIBRE_RELIEF = 0.04e-3


@dataclass
class TextureSet:
    """One Section's maps, (size, size) images, row 0 at the top."""

    size: int
    base_color: np.ndarray  # (H, W, 3) uint8, sRGB
    roughness: np.ndarray  # (H, W) uint8, linear
    normal: np.ndarray  # (H, W, 3) uint8, linear, OpenGL convention

    def png_bytes(self, name: str) -> bytes:
        import io

        from PIL import Image

        arr = getattr(self, name)
        buf = io.BytesIO()
        Image.fromarray(arr, "L" if arr.ndim == 2 else "RGB").save(buf, "PNG", compress_level=4)
        return buf.getvalue()

    def write(self, folder, stem: str) -> dict:
        """Write ``<stem>_<map>.png`` into ``folder`` (temporary name, then rename);
        returns {map: Path}."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        out = {}
        for name in MAPS:
            path = folder / f"{stem}_{name}.png"
            tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
            tmp.write_bytes(self.png_bytes(name))
            os.replace(tmp, path)
            out[name] = path
        return out


# --------------------------------------------------------------------------
# rasterisation


def _raster_kernel():
    from numba import njit

    @njit(cache=True)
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

    return raster


_RASTER = None


def rasterise(uv_tri: np.ndarray, attr: np.ndarray, size: int, out=None, cover=None):
    """Rasterise triangles given in atlas UV (T, 3, 2) with attributes (T, 3, C)
    into (size, size, C) float64 images (row 0 = v 1); returns (out, cover)."""
    global _RASTER
    if _RASTER is None:
        _RASTER = _raster_kernel()
    C = attr.shape[2]
    if out is None:
        out = np.zeros((size, size, C))
    if cover is None:
        cover = np.zeros((size, size), np.uint8)
    px = np.empty(uv_tri.shape, float)
    px[..., 0] = uv_tri[..., 0] * size
    px[..., 1] = (1.0 - uv_tri[..., 1]) * size
    _RASTER(np.ascontiguousarray(px), np.ascontiguousarray(attr, dtype=float), out, cover)
    return out, cover


# --------------------------------------------------------------------------
# noise


def _noise_kernel():
    from numba import njit

    @njit(cache=True, inline="always")
    def _hash(ix, iy, seed):
        v = (ix * 0x27D4EB2F + iy * 0x165667B1 + seed * 0x9E3779B1) & 0xFFFFFFFF
        v = ((v ^ (v >> 15)) * 0x2C1B3C6D) & 0xFFFFFFFF
        v = ((v ^ (v >> 12)) * 0x297A2D39) & 0xFFFFFFFF
        v ^= v >> 15
        return (v & 0xFFFFFF) / float(0x7FFFFF) - 1.0

    @njit(cache=True)
    def fbm(x, y, seed, octaves, out):
        """Value-noise fBm in -1..1 at points (x, y) (lattice units), seeded."""
        for n in range(x.shape[0]):
            tot = 0.0
            amp = 1.0
            acc = 0.0
            for o in range(octaves):
                f = 2.0 ** o
                xx, yy = x[n] * f, y[n] * f
                xi, yi = np.int64(np.floor(xx)), np.int64(np.floor(yy))
                fx, fy = xx - xi, yy - yi
                sx, sy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
                so = np.int64(seed + 7919 * o)
                a, b = _hash(xi, yi, so), _hash(xi + 1, yi, so)
                c, d = _hash(xi, yi + 1, so), _hash(xi + 1, yi + 1, so)
                acc += amp * ((a + (b - a) * sx) * (1 - sy) + (c + (d - c) * sx) * sy)
                tot += amp
                amp *= 0.5
            out[n] = acc / tot

    return fbm


_FBM = None


def fbm(x: np.ndarray, y: np.ndarray, seed: int, octaves: int = 3) -> np.ndarray:
    """Value-noise fBm in -1..1 at points (x, y) in lattice units (any shape)."""
    global _FBM
    if _FBM is None:
        _FBM = _noise_kernel()
    xf = np.ascontiguousarray(np.asarray(x, float).ravel())
    yf = np.ascontiguousarray(np.asarray(y, float).ravel())
    out = np.empty(len(xf))
    _FBM(xf, yf, np.int64(seed), int(octaves), out)
    return out.reshape(np.shape(x))


# --------------------------------------------------------------------------
# the bake

# attribute channels of the mesh raster
_A_LABEL, _A_UP, _A_RING, _A_RN, _A_HW, _A_DEPTH, _A_OPEN, _A_S, _A_X = range(9)


def _mesh_attributes(mesh, section_times) -> np.ndarray:
    """(V, 9) per-vertex attributes for the raster."""
    V = len(mesh.vertices)
    raw = np.asarray(mesh.meta["uv_raw"], float)
    label = mesh.vertex_label.astype(float)
    opened = np.where(mesh.crack_section >= 0,
                      np.asarray(section_times)[np.maximum(mesh.crack_section, 0)], 0.0)
    a = np.zeros((V, 9))
    a[:, _A_LABEL] = label
    a[:, _A_UP] = np.asarray(mesh.normals, float)[:, 1]
    a[:, _A_RING] = np.asarray(mesh.meta["ring_pos"], float)
    a[:, _A_RN] = mesh.radius_norm
    a[:, _A_HW] = mesh.heartwood
    a[:, _A_DEPTH] = np.where(mesh.vertex_label == CRACK, raw[:, 0], 0.0)
    a[:, _A_OPEN] = opened
    a[:, _A_S] = raw[:, 0]  # side: arc fraction; crack: m from the mouth
    a[:, _A_X] = mesh.vertices[:, 0]
    return a


def _end_rings(mesh, lattice, positions, size, img):
    """Overwrite ring position, radius and heartwood on end-face texels with the
    lattice's own values at this Section's node positions."""
    atlas = mesh.meta["atlas"]
    diameter = 2.0 * float(lattice.outer_radius)
    tri = np.asarray(lattice.triangles, np.int64)
    p = np.asarray(positions, float)[tri]  # (T, 3, 2)
    ringpos = (lattice.ring_index + lattice.ring_phase).astype(float)
    attr = np.stack([ringpos[tri], np.asarray(lattice.radius_norm, float)[tri],
                     np.asarray(lattice.heartwood, float)[tri]], axis=-1)
    for side in (-1, 1):
        isl = atlas.island(("end", side))
        if isl is None:
            continue
        uv = isl.offset + (p / diameter + 0.5 - isl.raw_min) * isl.scale
        out, cov = rasterise(uv, attr, size)
        # only texels of this island that the mesh's end face covers
        sel = (cov > 0) & (img[..., _A_LABEL] > 0.5) & (img[..., _A_LABEL] < 1.5)
        img[sel, _A_RING] = out[sel, 0]
        img[sel, _A_RN] = out[sel, 1]
        img[sel, _A_HW] = out[sel, 2]


def _texel_metres(mesh, size: int, label_img: np.ndarray) -> np.ndarray:
    """Size of a texel on the surface, m (the end faces have twice the density)."""
    from .uvatlas import END_DENSITY

    side = 1.0 / (mesh.meta["atlas"].texel_per_metre * size)
    return np.where(np.rint(label_img) == END, side / END_DENSITY, side)


def _check_edges(mesh, img, cover, size):
    """Distance, m, from each side texel to the nearest crack mouth: the texels
    of the side island that no side face covers are where the checks cut it."""
    from scipy import ndimage

    d = np.full(img.shape[:2], np.inf)
    isl = mesh.meta["atlas"].island(("side",))
    if isl is None or not (mesh.vertex_label == CRACK).any():
        return d
    c0 = int(np.ceil(isl.offset[0] * size - 0.5))
    c1 = int(np.floor((isl.offset[0] + isl.size[0]) * size - 0.5))
    r0 = int(np.ceil((1.0 - isl.offset[1] - isl.size[1]) * size - 0.5))
    r1 = int(np.floor((1.0 - isl.offset[1]) * size - 0.5))
    if c1 <= c0 or r1 <= r0:
        return d
    box = (slice(r0 + 1, r1), slice(c0 + 1, c1))  # inside the island's border texels
    lab = np.rint(img[box + (_A_LABEL,)])
    solid = (cover[box] > 0) & (lab == SIDE)
    if solid.all():
        return d
    texel_m = 1.0 / (mesh.meta["atlas"].texel_per_metre * size)
    d[box] = ndimage.distance_transform_edt(solid) * texel_m
    return d


def bake(mesh, result, spec, size: int | None = None, section_times=None) -> TextureSet:
    """Bake the texture set of one :class:`~woodgen.mesh.SectionMesh`.

    Parameters
    ----------
    mesh : SectionMesh (its ``uv`` is the atlas; ``meta`` has ``atlas``,
        ``uv_raw``, ``ring_pos``)
    result : SimulationResult (the lattice and the Section's node positions)
    spec : Spec (species, seed; ``texture_size`` when ``size`` is None)
    size : texture resolution, texels
    section_times : (S,) years of every Section (crack exposure); default from result
    """
    from scipy import ndimage

    size = int(size if size is not None else getattr(spec, "texture_size", 2048))
    species = spec.resolved_species()
    if section_times is None:
        section_times = np.array([s.time for s in result.states], float)
    t = float(mesh.time)
    attr = _mesh_attributes(mesh, section_times)
    f = mesh.faces
    # crack walls last, so their texels win where a wall meets the side at the mouth
    order = np.argsort(mesh.face_label, kind="stable")
    img, cover = rasterise(np.asarray(mesh.uv, float)[f[order]], attr[f[order]], size)
    _end_rings(mesh, result.lattice, result.states[mesh.section].positions, size, img)

    inside = cover > 0
    lab = np.rint(img[..., _A_LABEL]).astype(np.int64)
    lab[~inside] = SIDE
    ring = img[..., _A_RING]
    phase = ring - np.floor(ring)
    exposure = np.where(lab == CRACK, t - img[..., _A_OPEN], t)
    up = img[..., _A_UP]
    tex_m = _texel_metres(mesh, size, img[..., _A_LABEL])
    # noise coordinates in metres on each surface: side (around, along), end
    # (section position from the atlas), crack (depth, along)
    seed = int(spec.seed)
    rows, cols = np.nonzero(inside)
    m_per_unit = 1.0 / mesh.meta["atlas"].texel_per_metre
    nx = (cols + 0.5) / size * m_per_unit  # metres in the atlas (side density)
    ny = (size - rows - 0.5) / size * m_per_unit
    streak_f = fbm(nx / 1.2e-3, ny / 40e-3, seed, 4)  # fibres: fine around, long along
    fine_f = fbm(nx / 0.35e-3, ny / 0.35e-3, seed + 1, 2)
    blotch_f = fbm(nx / 60e-3, ny / 150e-3, seed + 2, 3)  # weathering blotches
    streak, fine, blotch = (_fill(a, inside, 0.0) for a in (streak_f, fine_f, blotch_f))

    flat = lambda a: a[inside]  # noqa: E731
    L_ = flat(lab)
    fresh = ap.fresh_lab(species, flat(img[..., _A_RN]), flat(phase), flat(img[..., _A_HW]), L_)
    lab_col = ap.weathered_lab(fresh, flat(exposure), L_, flat(phase), species, up=flat(up))
    # fibre streaks on the side and in crack walls, fine grain on the end
    lab_col[:, 0] += np.where(L_ == END, 1.5 * flat(fine), 3.0 * flat(streak))
    # weathering is uneven: broad blotches on the side (more with age)
    lab_col[:, 0] += np.where(L_ == SIDE, (2.0 + 0.6 * min(t, 10.0)) * flat(blotch), 0.0)
    # cavity: crack walls darken with depth into the check
    depth = flat(img[..., _A_DEPTH])
    cav = np.where(L_ == CRACK, CAVITY_MIN + (1 - CAVITY_MIN) * np.exp(-depth / CAVITY_DEPTH), 1.0)
    lab_col[:, 0] *= cav
    # check edges on the side: darkened, wider with age (rounded, dirty)
    edge = flat(_check_edges(mesh, img, cover, size))
    band = EDGE_BAND + EDGE_BAND_PER_YEAR * t
    lab_col[:, 0] *= 1.0 - 0.35 * np.exp(-np.maximum(edge, 0.0) / band)
    rgb = ap.linear_to_srgb(ap.lab_to_linear(lab_col))
    rough = ap.roughness(L_, flat(exposure), flat(phase), species, up=flat(up))
    rough = np.clip(rough + 0.04 * flat(streak), 0.0, 1.0)

    # height, m: eroded earlywood (latewood stands), fibre grooves
    relief = ap.relief_depth(flat(exposure), species)
    w_late = ap.latewood_weight(flat(phase), species)
    h = relief * (w_late - 1.0)
    h += np.where(L_ == END, FIBRE_RELIEF * 0.5 * flat(fine),
                  (FIBRE_RELIEF + 0.5 * relief) * flat(streak))
    full = lambda vals, fill: _fill(vals, inside, fill)  # noqa: E731
    height = full(h, 0.0)
    # fill the texels outside the islands from the nearest inside (no bleeding)
    if not inside.all():
        idx = ndimage.distance_transform_edt(~inside, return_distances=False, return_indices=True)
    else:
        idx = None
    base = _spread(full_rgb := _fill(rgb, inside, 0.0), idx)
    del full_rgb
    rough_img = _spread(full(rough, 1.0), idx)
    height = _spread(height, idx)
    tm = _spread(tex_m, idx)
    normal = _normal_map(height, tm, inside if idx is None else None)
    return TextureSet(size=size,
                      base_color=np.clip(np.rint(base * 255), 0, 255).astype(np.uint8),
                      roughness=np.clip(np.rint(rough_img * 255), 0, 255).astype(np.uint8),
                      normal=normal)


def _fill(vals: np.ndarray, inside: np.ndarray, fill: float) -> np.ndarray:
    shape = inside.shape + vals.shape[1:]
    out = np.full(shape, fill, float)
    out[inside] = vals
    return out


def _spread(img: np.ndarray, idx) -> np.ndarray:
    if idx is None:
        return img
    return img[idx[0], idx[1]]


def _normal_map(height: np.ndarray, texel_m: np.ndarray, _unused=None) -> np.ndarray:
    """Tangent-space normal map (uint8 RGB) of a height field (m) with texel size
    (m): n = normalise(-dh/du, -dh/dv, 1), +v up the image."""
    dhdx = np.zeros_like(height)
    dhdy = np.zeros_like(height)
    dhdx[:, 1:-1] = 0.5 * (height[:, 2:] - height[:, :-2])
    dhdy[1:-1, :] = 0.5 * (height[:-2, :] - height[2:, :])  # row 0 is the top: +v is up
    nx, ny = -dhdx / texel_m, -dhdy / texel_m
    nz = np.ones_like(height)
    ln = np.sqrt(nx * nx + ny * ny + nz * nz)
    n = np.stack([nx / ln, ny / ln, nz / ln], axis=-1)
    return np.clip(np.rint((n * 0.5 + 0.5) * 255), 0, 255).astype(np.uint8)


def vertex_tangents(mesh, flip_v: bool = False) -> np.ndarray:
    """Per-vertex tangents (V, 4) float32 from the UVs (Lengyel's method): xyz the
    direction of increasing u, orthogonalised against the normal, w = +-1 the
    handedness of (T, B, N) with B the direction of increasing v (of 1 - v with
    ``flip_v``, glTF's convention)."""
    v = np.asarray(mesh.vertices, float)
    uv = np.asarray(mesh.uv, float).copy()
    if flip_v:
        uv[:, 1] = 1.0 - uv[:, 1]
    n = np.asarray(mesh.normals, float)
    f = mesh.faces
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    t0, t1, t2 = uv[f[:, 0]], uv[f[:, 1]], uv[f[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    d1, d2 = t1 - t0, t2 - t0
    r = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    r = np.where(np.abs(r) < 1e-20, 1e-20, r)
    # area-weighted unit directions: slivers at the crack mouths (whose snapped
    # UVs are noisy) count for little
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)[:, None]
    sdir = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * np.sign(r)[:, None]
    tdir = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * np.sign(r)[:, None]
    sdir *= area / np.maximum(np.linalg.norm(sdir, axis=1), 1e-300)[:, None]
    tdir *= area / np.maximum(np.linalg.norm(tdir, axis=1), 1e-300)[:, None]
    T = np.zeros_like(v)
    B = np.zeros_like(v)
    for k in range(3):
        np.add.at(T, f[:, k], sdir)
        np.add.at(B, f[:, k], tdir)
    # the side and the end faces have analytic frames: u around the log
    # (counter-clockwise in the section), v along it; ends: section u and v
    lab = np.asarray(mesh.vertex_label)
    side, end = lab == SIDE, lab == END
    T[side] = np.c_[np.zeros(side.sum()), -n[side, 2], n[side, 1]]
    B[side] = [-1.0 if flip_v else 1.0, 0.0, 0.0]
    T[end] = [0.0, 0.0, -1.0]
    B[end] = [0.0, -1.0 if flip_v else 1.0, 0.0]
    T = T - n * np.einsum("ij,ij->i", n, T)[:, None]
    ln = np.linalg.norm(T, axis=1)
    bad = ln < 1e-20
    # a vertex without a usable UV gradient: any direction orthogonal to n
    alt = np.cross(n, np.where(np.abs(n[:, 0:1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    T[bad] = alt[bad]
    T /= np.linalg.norm(T, axis=1)[:, None]
    w = np.where(np.einsum("ij,ij->i", np.cross(n, T), B) < 0.0, -1.0, 1.0)
    return np.c_[T, w].astype(np.float32)
