"""Section atlas: every Section's texture set as one tile of one ordinary image
per map, for an animated asset whose ``st`` moves into the Section's tile at
each Section (USD today; the glTF writer may use it too).

Why an atlas and not UDIM tiles: a ``<UDIM>`` asset path is not one file, and
pxr's UsdValidation (``NormalMapTextureValidator``), ``usdchecker`` and the
Omniverse Asset Validator reject it; an atlas is one plain PNG per map that
every reader opens, and a reader that evaluates ``st`` at each frame (Blender,
usdview, Omniverse) shows each Section's own pixels, as it did with UDIM tiles.

Layout (:func:`pack`)
---------------------
Tiles are squares whose edges are powers of two. They are placed in
descending size (then ascending key) along a Z-order (Morton) curve, each at a
pixel offset that is a multiple of its own edge. So:

* the atlas is filled without holes up to the last tile (area-optimal for
  power-of-two squares), and its width and height are powers of two, at most
  :data:`MAX_SIZE`;
* **mipmaps do not bleed between tiles**: a box-filtered mip level ``m`` averages
  aligned ``2**m`` x ``2**m`` blocks, and a tile of edge ``s`` at a multiple of
  ``s`` is a union of whole blocks for every ``m <= log2(s)``; at those levels
  the tile's mip pixels are exactly the per-Section set's own mip pixels (at
  coarser levels the tile is under one texel). No gutter pixels are needed
  between tiles, and none of the atlas is wasted on them. Within a tile the
  UV atlas keeps its islands ``pad`` away from the tile's edges
  (:mod:`woodgen.mesh.uvatlas`), so bilinear filtering at an island's border
  reads the Section's own dilated pixels, not the neighbour tile.

Coordinates: a tile is ``(x, y, size)`` in pixels, ``x`` from the left and
``y`` from the top row (numpy / PNG row order). :meth:`AtlasLayout.uv_transform`
gives the scale and offset that map a Section's ``[0, 1]^2`` texture
coordinates into its tile, for ``v`` up (USD's ``st``, the mesh builder's
``uv``) or ``v`` down (glTF's ``TEXCOORD``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Largest atlas edge, pixels (what GPUs and DCCs load without trouble).
MAX_SIZE = 8192


@dataclass(frozen=True)
class AtlasLayout:
    """Where each tile lies in the atlas.

    Attributes
    ----------
    width, height : int
        Atlas size in pixels (powers of two).
    tiles : dict
        key -> (x, y, size): the tile's top-left pixel (x from the left, y from
        the top) and its edge in pixels.
    """

    width: int
    height: int
    tiles: dict

    def uv_transform(self, key, v_up: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(scale (2,), offset (2,)) float64 such that ``uv * scale + offset`` puts
        a tile's ``[0, 1]^2`` coordinates into the atlas's ``[0, 1]^2``.

        ``v_up``: ``v = 0`` is the image's bottom row (USD ``st``, the mesh
        builder's ``uv``); False for ``v = 0`` at the top row (glTF).
        """
        x, y, s = self.tiles[key]
        scale = np.array([s / self.width, s / self.height])
        v0 = (self.height - y - s) / self.height if v_up else y / self.height
        return scale, np.array([x / self.width, v0])

    def to_atlas(self, key, uv: np.ndarray, v_up: bool = True) -> np.ndarray:
        """``uv`` (N, 2) of tile ``key`` in atlas coordinates, float32 (exact,
        so distinct values stay distinct, when ``uv`` is :meth:`quantize`'d)."""
        scale, offset = self.uv_transform(key, v_up)
        return (np.asarray(uv, np.float64) * scale + offset).astype(np.float32)

    def uv_bits(self) -> int:
        """Fraction bits of a tile coordinate that every tile's transform keeps
        exactly in float32: 24 (the float32 significand) less log2 of the
        largest ratio of atlas edge to tile edge."""
        ratio = max(self.width, self.height) // min(s for _, _, s in self.tiles.values())
        return 24 - int(ratio).bit_length() + 1

    def quantize(self, uv: np.ndarray) -> np.ndarray:
        """``uv`` rounded to multiples of ``2**-uv_bits()`` (float32): then
        :meth:`to_atlas` is exact for every tile, and values that differ in
        ``uv`` differ in the atlas too (float32 rounding would merge some). The
        rounding is below 1e-5 of a tile for any layout :func:`pack` makes of
        tiles down to 64 px in 8192."""
        q = float(2 ** self.uv_bits())
        return (np.round(np.asarray(uv, np.float64) * q) / q).astype(np.float32)


def _is_pow2(n: int) -> bool:
    return n > 0 and n & (n - 1) == 0


def _size_for(sizes) -> tuple[int, int]:
    """(width, height) of the smallest power-of-two atlas (width = height or
    2 x height) that holds the squares ``sizes``."""
    area = sum(s * s for s in sizes)
    h = max(sizes)
    while True:
        for w in (h, 2 * h):
            if w * h >= area:
                return w, h
        h *= 2


def fits(sizes, max_size: int = MAX_SIZE) -> bool:
    """Whether power-of-two squares of edges ``sizes`` pack into one atlas of
    edges at most ``max_size``."""
    w, h = _size_for(list(sizes))
    return w <= max_size and h <= max_size


def _deinterleave(i: int) -> tuple[int, int]:
    """(column, row) of Z-order index i."""
    x = y = 0
    bit = 0
    while i:
        x |= (i & 1) << bit
        y |= ((i >> 1) & 1) << bit
        i >>= 2
        bit += 1
    return x, y


def pack(sizes: dict, max_size: int = MAX_SIZE) -> AtlasLayout:
    """Pack square tiles {key: edge in pixels (a power of two)} into one atlas
    (module docstring: descending size, then ascending key, along a Z-order curve).

    Raises
    ------
    ValueError
        An edge that is not a power of two, no tiles, or tiles that do not fit
        in ``max_size`` (use :func:`fit_sizes` first).
    """
    if not sizes:
        raise ValueError("an atlas needs at least one tile")
    for key, s in sizes.items():
        if not _is_pow2(int(s)):
            raise ValueError(f"tile {key!r}: edge {s} is not a power of two")
    order = sorted(sizes, key=lambda k: (-int(sizes[k]), k))
    w, h = _size_for([int(sizes[k]) for k in order])
    if w > max_size or h > max_size:
        raise ValueError(f"tiles need a {w} x {h} atlas, more than {max_size}")
    tiles = {}
    used = 0  # area placed so far, a multiple of the current tile's area (descending powers of two)
    for k in order:
        s = int(sizes[k])
        square = used // (h * h)  # the h x h squares sit side by side (w is h or 2h)
        cx, cy = _deinterleave((used % (h * h)) // (s * s))
        tiles[k] = (square * h + cx * s, cy * s, s)
        used += s * s
    return AtlasLayout(width=w, height=h, tiles=tiles)


def fit_sizes(sizes: dict, keep=(), max_size: int = MAX_SIZE, min_size: int = 64,
              ratio: int = 4) -> dict:
    """Shrink tiles until they pack into a ``max_size`` atlas. The ``keep`` tiles
    (the last Section: the asset's default look) shrink last: the largest other
    tiles are halved (down to ``min_size``) while they are more than 1/``ratio``
    of the largest ``keep`` tile's edge, else the ``keep`` tiles are. Returns
    {key: edge}; unchanged when they already fit."""
    out = {k: int(s) for k, s in sizes.items()}
    while not fits(out.values(), max_size):
        kept = [k for k in out if k in keep and out[k] > min_size]
        others = [k for k in out if k not in keep and out[k] > min_size]
        top_kept = max((out[k] for k in kept), default=0)
        top_other = max((out[k] for k in others), default=0)
        if not kept and not others:
            raise ValueError(f"{len(out)} tiles of {min_size} px do not fit a {max_size} px atlas")
        pool = others if others and top_other * ratio > top_kept else kept or others
        big = max(out[k] for k in pool)
        for k in pool:
            if out[k] == big:
                out[k] //= 2
    return out


def compose(layout: AtlasLayout, images: dict, fill=0) -> np.ndarray:
    """The atlas image: each ``images[key]`` ((size, size) or (size, size, C)
    uint8, row 0 at the top) pasted at its tile, the rest ``fill`` (a scalar or
    one value per channel).

    Raises
    ------
    ValueError
        An image whose size is not its tile's, or keys that differ from the layout's.
    """
    if set(images) != set(layout.tiles):
        raise ValueError("the images' keys are not the layout's tiles")
    first = np.asarray(next(iter(images.values())))
    shape = (layout.height, layout.width) + first.shape[2:]
    out = np.empty(shape, dtype=first.dtype)
    # every pixel is written once: the tiles, then the cells (of the smallest
    # tile's edge, which every tile's edge and offset are multiples of) no tile covers
    g = min(s for _, _, s in layout.tiles.values())
    covered = np.zeros((layout.height // g, layout.width // g), bool)
    for key, (x, y, s) in layout.tiles.items():
        img = np.asarray(images[key])
        if img.shape[:2] != (s, s):
            raise ValueError(f"tile {key!r}: image {img.shape[:2]} for a {s} px tile")
        out[y:y + s, x:x + s] = img
        covered[y // g:(y + s) // g, x // g:(x + s) // g] = True
    for cy, cx in zip(*np.nonzero(~covered)):
        out[cy * g:(cy + 1) * g, cx * g:(cx + 1) * g] = fill
    return out


def tile_of(layout: AtlasLayout, atlas: np.ndarray, key) -> np.ndarray:
    """The pixels of one tile read back from an atlas image (a view)."""
    x, y, s = layout.tiles[key]
    return atlas[y:y + s, x:x + s]
