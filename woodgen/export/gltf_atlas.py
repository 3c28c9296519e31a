"""One texture atlas for every Section of a glTF asset: tile rectangles, the UV
map into each tile, and the composed images.

A GLB's material is one: its three images hold every written Section's baked
set (:class:`woodgen.appearance.textures.TextureSet`) as a square tile. Each
Section node's ``TEXCOORD_0`` is its set's UV moved into the tile, ``uv_atlas
= offset + uv * scale`` (glTF UV, origin at the image's top left).

Layout rules
------------
* Tiles are power-of-two squares (the baked sizes), packed largest first into
  a power-of-two atlas (square, or twice as wide as high) by halving free
  squares (a quadtree): every tile sits at a multiple of its own size, so each
  mip level of the atlas is, down to one texel a tile, the tiles' own mip level
  (a 2x2 box never straddles two tiles) and the tile's UV scale and offset are
  powers of two, exact in float32.
* Gutters: the baker keeps every island :data:`woodgen.mesh.uvatlas.PADDING`
  of the set from its border and fills the texels outside the islands from the
  nearest island texel, so two neighbouring tiles' islands are at least as far
  apart as two islands of one tile, with each tile's own colours in between
  (bilinear and mip filtering near a tile's edge read that tile's fill).
* At most :data:`MAX_ATLAS` texels a side (mobile GPUs' common limit): when the
  tiles do not fit, :func:`fit_sizes` halves every tile (the same factor for all,
  so Sections keep their relative detail); the exporter asks the appearance
  stage to bake at the fitted sizes, so no image is resampled here.
* Texels outside every tile take :data:`FILL` (never sampled: no vertex maps
  there).

The API is arrays in, arrays out: :func:`pack` gives an :class:`AtlasLayout`
(tiles by key, ``uv_transform(key)``), :func:`compose` pastes images into it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Largest atlas edge, texels.
MAX_ATLAS = 4096
#: Value of the texels outside every tile, per map (never sampled).
FILL = {"base_color": (128, 128, 128), "metallic_roughness": (255, 200, 0), "normal": (128, 128, 255)}


@dataclass(frozen=True)
class Tile:
    """One tile: its top-left texel (``x`` column, ``y`` row, row 0 at the top)
    and its edge ``size``, texels."""

    x: int
    y: int
    size: int


@dataclass(frozen=True)
class AtlasLayout:
    """``width`` x ``height`` texels and the tile of each key."""

    width: int
    height: int
    tiles: dict

    def uv_transform(self, key) -> tuple[np.ndarray, np.ndarray]:
        """(scale (2,), offset (2,)) float64 that move a tile's own UV (0..1, glTF
        convention: v down from the top row) into the atlas: ``offset + uv * scale``."""
        t = self.tiles[key]
        scale = np.array([t.size / self.width, t.size / self.height])
        offset = np.array([t.x / self.width, t.y / self.height])
        return scale, offset

    def to_atlas(self, key, uv: np.ndarray) -> np.ndarray:
        """(N, 2) tile UVs moved into the atlas (float64)."""
        scale, offset = self.uv_transform(key)
        return offset + np.asarray(uv, np.float64) * scale


def _is_pow2(n: int) -> bool:
    return n > 0 and (n & (n - 1)) == 0


def fit_sizes(sizes: dict, max_px: int = MAX_ATLAS) -> dict:
    """{key: tile edge} halved together until the tiles fit a ``max_px`` square
    atlas (each edge a power of two, at least 1; the ratios between tiles kept)."""
    for k, s in sizes.items():
        if not _is_pow2(int(s)):
            raise ValueError(f"tile {k!r}: edge {s} is not a power of two")
    out = {k: int(s) for k, s in sizes.items()}
    while out and (sum(s * s for s in out.values()) > max_px * max_px or max(out.values()) > max_px):
        if max(out.values()) == 1:
            raise ValueError(f"{len(out)} tiles do not fit a {max_px}-texel atlas")
        out = {k: max(1, s // 2) for k, s in out.items()}
    return out


def atlas_shape(sizes, max_px: int = MAX_ATLAS) -> tuple[int, int]:
    """(width, height): the smallest power-of-two atlas, square or twice as wide
    as high, holding power-of-two square tiles of ``sizes`` (area is enough for
    such tiles packed largest first)."""
    sizes = [int(s) for s in sizes]
    area = sum(s * s for s in sizes)
    h = max(sizes)
    while True:
        for w in (h, 2 * h):
            if w * h >= area:
                if w > max_px:
                    raise ValueError(f"tiles of {area} texels do not fit a {max_px}-texel atlas")
                return w, h
        h *= 2


def pack(sizes: dict, max_px: int = MAX_ATLAS) -> AtlasLayout:
    """Place power-of-two square tiles ({key: edge}) in one atlas (module
    docstring, "Layout rules"). Deterministic: largest first, then by key order
    as given; free squares are taken top row first, then left to right."""
    if not sizes:
        raise ValueError("no tiles to pack")
    fit = fit_sizes(sizes, max_px)
    if fit != {k: int(s) for k, s in sizes.items()}:
        raise ValueError("the tiles do not fit the atlas: bake them at fit_sizes(...)")
    width, height = atlas_shape(fit.values(), max_px)
    free = [(0, x, height) for x in range(0, width, height)]  # (y, x, edge) squares
    order = sorted(range(len(fit)), key=lambda i: -list(fit.values())[i])
    keys = list(fit)
    tiles = {}
    for i in order:
        key, size = keys[i], fit[keys[i]]
        free.sort()
        # the first free square of this size, else split the first larger one down to it
        j = next((j for j, f in enumerate(free) if f[2] == size), None)
        if j is None:
            j = next(j for j, f in enumerate(free) if f[2] > size)
            y, x, edge = free.pop(j)
            while edge > size:
                edge //= 2
                free += [(y, x + edge, edge), (y + edge, x, edge), (y + edge, x + edge, edge)]
        else:
            y, x, _ = free.pop(j)
        tiles[key] = Tile(x=x, y=y, size=size)
    return AtlasLayout(width=width, height=height, tiles={k: tiles[k] for k in keys})


def compose(layout: AtlasLayout, images: dict, fill) -> np.ndarray:
    """One atlas image: each ``images[key]`` ((size, size) or (size, size, C)
    uint8, row 0 at the top) pasted at its tile; ``fill`` elsewhere."""
    first = next(iter(images.values()))
    shape = (layout.height, layout.width) + tuple(np.shape(first)[2:])
    out = np.empty(shape, np.uint8)
    out[...] = np.asarray(fill, np.uint8)
    for key, img in images.items():
        t = layout.tiles[key]
        img = np.asarray(img, np.uint8)
        if img.shape[:2] != (t.size, t.size):
            raise ValueError(f"tile {key!r}: image {img.shape[:2]} for a {t.size}-texel tile")
        out[t.y:t.y + t.size, t.x:t.x + t.size] = img
    return out
