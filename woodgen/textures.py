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

from dataclasses import dataclass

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
#: zlib level of the PNG files: 2 writes 2048 maps about 2x faster than 4 for
#: files a few per cent larger.
PNG_LEVEL = 2
#: Relief of fresh sawn/split wood (fibres), m.
FIBRE_RELIEF = 0.04e-3


@dataclass
class TextureSet:
    """One Section's maps, (size, size) images, row 0 at the top."""

    size: int
    base_color: np.ndarray  # (H, W, 3) uint8, sRGB
    roughness: np.ndarray  # (H, W) uint8, linear
    normal: np.ndarray  # (H, W, 3) uint8, linear, OpenGL convention
    section: int = -1  # the Section it was baked for

    def png_bytes(self, name: str) -> bytes:
        return png_bytes(getattr(self, name))


def png_bytes(arr: np.ndarray) -> bytes:
    """PNG of a uint8 image (H, W) grey or (H, W, 3) RGB."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(arr, "L" if arr.ndim == 2 else "RGB").save(buf, "PNG", compress_level=PNG_LEVEL)
    return buf.getvalue()


# --------------------------------------------------------------------------
# rasterisation


def rasterise(uv_tri: np.ndarray, attr: np.ndarray, size: int, out=None, cover=None):
    """Rasterise triangles given in atlas UV (T, 3, 2) with attributes (T, 3, C)
    into (size, size, C) float32 images (row 0 = v 1); returns (out, cover)."""
    from ._texture_kernels import raster
    C = attr.shape[2]
    if out is None:
        out = np.zeros((size, size, C), np.float32)
    if cover is None:
        cover = np.zeros((size, size), np.uint8)
    px = np.empty(uv_tri.shape, float)
    px[..., 0] = uv_tri[..., 0] * size
    px[..., 1] = (1.0 - uv_tri[..., 1]) * size
    raster(np.ascontiguousarray(px), np.ascontiguousarray(attr, dtype=float), out, cover)
    return out, cover


# --------------------------------------------------------------------------
# noise


def fbm(x: np.ndarray, y: np.ndarray, seed: int, octaves: int = 3) -> np.ndarray:
    """Value-noise fBm in -1..1 at points (x, y) in lattice units (any shape)."""
    from ._texture_kernels import fbm as kernel

    xf = np.ascontiguousarray(np.asarray(x, float).ravel())
    yf = np.ascontiguousarray(np.asarray(y, float).ravel())
    out = np.empty(len(xf))
    kernel(xf, yf, np.int64(seed), int(octaves), out)
    return out.reshape(np.shape(x))


# --------------------------------------------------------------------------
# the bake (kernels in woodgen._texture_kernels)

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
    # a hairline check is narrower than a texel: the texels its slit happens to
    # cover are specks in a row along the log; join them into one line
    reach = max(1, int(round(3e-3 / texel_m)))
    holes = ndimage.binary_dilation(~solid, structure=np.ones((2 * reach + 1, 1), bool))
    d[box] = ndimage.distance_transform_edt(~holes) * texel_m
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

    from ._texture_kernels import shade
    inside = cover > 0
    tex_m = _texel_metres(mesh, size, img[..., _A_LABEL])
    edge = _check_edges(mesh, img, cover, size)
    rgb8 = np.zeros((size, size, 3), np.uint8)
    rough8 = np.full((size, size), 255, np.uint8)
    height = np.zeros((size, size))
    shade(img, cover, edge, tex_m, ap.species_params(species), t, np.int64(spec.seed),
           1.0 / mesh.meta["atlas"].texel_per_metre, float(species.ring_width),
           EDGE_BAND + EDGE_BAND_PER_YEAR * t, float(species.erosion_rate), float(ap.LATEWOOD_EROSION),
           rgb8, rough8, height)
    # fill the texels outside the islands from the nearest inside (no bleeding)
    if not inside.all():
        ii, jj = ndimage.distance_transform_edt(~inside, return_distances=False, return_indices=True)
        rgb8, rough8, height, tex_m = rgb8[ii, jj], rough8[ii, jj], height[ii, jj], tex_m[ii, jj]
    return TextureSet(size=size, base_color=rgb8, roughness=rough8, normal=_normal_map(height, tex_m))


def _normal_map(height: np.ndarray, texel_m: np.ndarray) -> np.ndarray:
    """Tangent-space normal map (uint8 RGB) of a height field (m) with texel size
    (m): n = normalise(-dh/du, -dh/dv, 1) by central differences, +v up the image."""
    from ._texture_kernels import normals
    out = np.empty(height.shape + (3,), np.uint8)
    normals(np.ascontiguousarray(height, np.float64), np.ascontiguousarray(texel_m, np.float64), out)
    return out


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
