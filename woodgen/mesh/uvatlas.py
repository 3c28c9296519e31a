"""The UV atlas of a log mesh: one non-overlapping island per surface, packed in
the unit square, each kind of surface at its own texel density.

Islands, each a rectangle in metres of real surface:

* **side**: the bark surface unrolled, perimeter x length (u along the outline
  from boundary node 0, v along the log);
* **end -X** and **end +X**: the end faces' planar projection, diameter x
  diameter, at :data:`END_DENSITY` times the side's texel density (growth rings
  of 2 mm need the texels);
* **crack walls**: one per (crack, wall side), depth along the crack x extent
  along the log, at :data:`CRACK_DENSITY` times the side's density;
* **bark** (``('bark',)``, when the log has bark, :mod:`.bark`): the bark's
  crowns at the side's parametrisation (around x along), its walls unfolded
  into the fissures, at the side's texel density;
* **stubs** (``('stub',)``, when the log has branch stubs, :mod:`.stubs`): each
  stub's wall unrolled and its end cap, in metres, at the side's density (the
  builder passes :data:`STUB_ISLAND` for their vertices, labelled KNOT; the
  mesh keeps it as ``meta['island_label']``).

Why those densities: at one density for all, the walls of a checked log's
cracks took 70 % of the islands' area (white oak 0.45 m x 1.5 m, 8 years: walls
0.44 of the atlas, side 0.12, ends 0.07), and the end faces got 1.1 mm texels,
too coarse for its 2-3 mm rings to survive the bake's band limit. The walls lie
in the cracks' shadow and show only near the mouth, so they are baked at half
the side's density; the end faces, the face a checked log is looked at by, at
2.4 times it: the oak's ends 0.60 mm a texel at 2048, the default hinoki's
0.34 mm (was 0.55), its side 1,231 texels a metre (was 1,012).

Packing is a bottom-left skyline packer over the islands sorted by height; the scale is the
largest that fits (found by bisection), with a gap of :data:`PADDING` of the
texture between islands so mipmaps and bilinear filtering do not bleed across.
The result is deterministic (sorted by size, then a stable key).

Each vertex's raw UV (the mesh builder's per-label parametrisation, in metres or
0..1, kept as ``meta['uv_raw']``) maps into its island by a scale and an
offset; :class:`Atlas` keeps those so the texture baker can go from a texel back
to the surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .labels import BARK, CRACK, END, KNOT, SIDE

#: Texel density of the end faces relative to the side.
END_DENSITY = 2.4
#: Texel density of the crack walls relative to the side.
CRACK_DENSITY = 0.5
#: Gap between islands and to the texture's border, as a fraction of the texture
#: (8 texels at 2048).
PADDING = 8.0 / 2048.0
#: Island code of the branch stubs' vertices (:mod:`.stubs`; their label is KNOT):
#: the builder passes it in place of the label where a vertex's island is not its label's.
STUB_ISLAND = 5



@dataclass
class Island:
    """One island: which surface, its rectangle in the atlas and the map from raw
    UV to atlas UV, ``atlas = offset + (raw - raw_min) * scale`` (per axis)."""

    key: tuple  # ('side',), ('end', -1 | 1), ('crack', id, side)
    raw_min: np.ndarray  # (2,)
    scale: np.ndarray  # (2,) atlas units per raw unit
    offset: np.ndarray  # (2,) atlas position of raw_min
    size: np.ndarray  # (2,) atlas extent

    def to_raw(self, atlas_uv: np.ndarray) -> np.ndarray:
        return self.raw_min + (np.asarray(atlas_uv, float) - self.offset) / self.scale


@dataclass
class Atlas:
    islands: list
    texel_per_metre: float  # side density, atlas units per metre (x texture size = texels/m)

    def island(self, key) -> Island | None:
        for isl in self.islands:
            if isl.key == key:
                return isl
        return None


def density(label) -> float | np.ndarray:
    """Texel density of faces labelled ``label`` relative to the side's (the end
    faces :data:`END_DENSITY`, crack walls :data:`CRACK_DENSITY`, else 1)."""
    lab = np.asarray(label)
    return np.where(lab == END, END_DENSITY, np.where(lab == CRACK, CRACK_DENSITY, 1.0))


def island_keys(label: np.ndarray, x: np.ndarray, crack_id: np.ndarray, wall_side: np.ndarray) -> list:
    """Island key of every vertex."""
    label = np.asarray(label)
    # knots lie in the side's island (woodgen.mesh.knot_faces)
    code = np.where(np.isin(label, (SIDE, KNOT)), 0, np.where(label == END, np.where(np.asarray(x) > 0, 2, 1),
                                                             np.where(label == BARK, 4,
                                                                      np.where(label == STUB_ISLAND, 5, 3))))
    side = np.where(np.asarray(wall_side) >= 0, 1, -1)
    rows = np.stack([code, np.where(code == 3, crack_id, 0), np.where(code == 3, side, 0)], axis=1)
    uniq, inv = np.unique(rows, axis=0, return_inverse=True)
    names = [("side",) if c == 0 else ("end", -1) if c == 1 else ("end", 1) if c == 2 else ("bark",) if c == 4
             else ("stub",) if c == 5 else ("crack", int(k), int(sd)) for c, k, sd in uniq.tolist()]
    return [names[i] for i in inv.reshape(-1)]


def _skyline(sizes: np.ndarray, scale: float, pad: float):
    """Bottom-left skyline packing of rectangles (n, 2) (sorted, tallest first) at
    ``scale`` in the unit square: each goes where its bottom is lowest (then
    leftmost). Positions (n, 2), or None if they do not fit."""
    sky = [(pad, 1.0 - pad, pad)]  # segments (x0, x1, height)
    pos = np.zeros_like(sizes)
    for i, (w, h) in enumerate(sizes * scale):
        best = None
        for k in range(len(sky)):
            x0 = sky[k][0]
            if x0 + w > 1.0 - pad + 1e-12:
                break
            # the rectangle spans segments k.. until x0 + w: its bottom is their max height
            y, j = 0.0, k
            while j < len(sky) and sky[j][0] < x0 + w - 1e-12:
                y = max(y, sky[j][2])
                j += 1
            if y + h > 1.0 - pad + 1e-12:
                continue
            if best is None or (y, x0) < (best[0], best[1]):
                best = (y, x0)
        if best is None:
            return None
        y, x0 = best
        pos[i] = (x0, y)
        top, x1 = y + h + pad, x0 + w + pad
        new = []
        for a, b, hh in sky:  # raise the skyline over [x0, x1)
            if b <= x0 or a >= x1:
                new.append((a, b, hh))
                continue
            if a < x0:
                new.append((a, x0, hh))
            if b > x1:
                new.append((x1, b, hh))
        new.append((x0, min(x1, 1.0 - pad), top))
        sky = sorted(s_ for s_ in new if s_[1] - s_[0] > 1e-15)
    return pos


def shared_atlas(meshes) -> None:
    """Give every mesh of a sequence one atlas (in place): each island's rectangle
    is the union of its extents over the Sections, so a raw surface point maps to
    the same texel in every Section and any Section's textures fit every
    Section's mesh (what a DCC that reads only the default texture shows)."""
    rows = []
    for m in meshes:
        rows.append((np.asarray(m.meta["uv_raw"], float), m.meta.get("island_label", m.vertex_label), m.vertices[:, 0],
                     m.meta["crack_id"], m.meta["wall_side"]))
    uv = np.concatenate([r[0] for r in rows])
    label = np.concatenate([r[1] for r in rows])
    x = np.concatenate([r[2] for r in rows])
    cid = np.concatenate([r[3] for r in rows])
    side = np.concatenate([r[4] for r in rows])
    last = meshes[-1]
    perim = float(last.meta.get("perimeter", 1.0))
    diameter = float(last.meta.get("diameter", 1.0))
    atlas_uv, atlas = build_atlas(uv, label, x, cid, side, perim, diameter)
    start = 0
    for m in meshes:
        n = len(m.vertices)
        m.uv = atlas_uv[start:start + n]
        m.meta["atlas"] = atlas
        start += n


def build_atlas(raw_uv: np.ndarray, label: np.ndarray, x: np.ndarray, crack_id: np.ndarray,
                wall_side: np.ndarray, perimeter: float, diameter: float):
    """(atlas UV (V, 2) float32, :class:`Atlas`) of a mesh's vertices.

    ``raw_uv`` is the builder's parametrisation: side (0..1 around, m along), ends
    (planar 0..1 over the green diameter), crack walls (m from the mouth, m along).
    """
    keys = island_keys(label, x, crack_id, wall_side)
    groups: dict = {}
    for i, k in enumerate(keys):
        groups.setdefault(k, []).append(i)
    order_key = lambda k: ((0, 0, 0) if k[0] == "side" else (0, 1, 0) if k[0] == "bark"  # noqa: E731
                           else (0, 2, 0) if k[0] == "stub"
                           else ((1, k[1], 0) if k[0] == "end" else (2, k[1], k[2])))
    names = sorted(groups, key=order_key)
    raw_min, metres, per_raw = [], [], []
    for k in names:
        uv = raw_uv[groups[k]]
        if k[0] == "side":
            lo, hi = np.array([0.0, uv[:, 1].min()]), np.array([1.0, uv[:, 1].max()])
            m_per_raw = np.array([perimeter, 1.0])
            dens = 1.0
        elif k[0] == "bark":
            lo, hi = uv.min(axis=0), uv.max(axis=0)
            m_per_raw = np.array([perimeter, 1.0])
            dens = 1.0
        elif k[0] == "stub":  # metres round and along the stubs (woodgen.mesh.stubs)
            lo, hi = uv.min(axis=0), uv.max(axis=0)
            m_per_raw = np.array([1.0, 1.0])
            dens = 1.0
        elif k[0] == "end":
            lo, hi = uv.min(axis=0), uv.max(axis=0)
            m_per_raw = np.array([diameter, diameter])
            dens = END_DENSITY
        else:
            lo, hi = uv.min(axis=0), uv.max(axis=0)
            m_per_raw = np.array([1.0, 1.0])
            dens = CRACK_DENSITY
        ext = np.maximum((hi - lo) * m_per_raw * dens, 1e-6)  # metres x density
        raw_min.append(lo)
        metres.append(ext)
        per_raw.append(m_per_raw * dens)
    metres = np.array(metres)
    order = sorted(range(len(names)), key=lambda i: (-metres[i, 1], -metres[i, 0], order_key(names[i])))
    sizes = metres[order]
    lo_s, hi_s = 0.0, 1.0 / max(metres.max(), 1e-9)
    best = None
    for _ in range(40):
        mid = 0.5 * (lo_s + hi_s)
        pos = _skyline(sizes, mid, PADDING)
        if pos is None:
            hi_s = mid
        else:
            lo_s, best = mid, pos
    if best is None:  # pragma: no cover - a single island always fits at a small scale
        best = _skyline(sizes, lo_s, PADDING)
    scale = lo_s
    islands = [None] * len(names)
    for slot, i in enumerate(order):
        islands[i] = Island(key=names[i], raw_min=raw_min[i], scale=per_raw[i] * scale,
                            offset=best[slot], size=sizes[slot] * scale)
    atlas_uv = np.zeros((len(raw_uv), 2))
    for isl in islands:
        idx = groups[isl.key]
        atlas_uv[idx] = isl.offset + (raw_uv[idx] - isl.raw_min) * isl.scale
    return atlas_uv.astype(np.float32), Atlas(islands=islands, texel_per_metre=scale)
