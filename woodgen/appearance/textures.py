"""Baked textures of one log mesh: base colour (sRGB), roughness and a
tangent-space normal map (linear), in the mesh's UV atlas (:mod:`woodgen.mesh.uvatlas`).

Every texel is evaluated from the model, not painted:

* **what wood is there**: the mesh's faces are rasterised into the atlas with
  their attributes (surface label, the normal's vertical component, continuous
  ring position, heartwood, depth into a crack, the Section its crack opened);
  on the end faces the *lattice's* triangles, at this Section's node positions,
  are rasterised too, so the growth rings are as fine as the lattice resolves
  them (a ring position per node, interpolated linearly: the earlywood/latewood
  bands come from its fractional part per texel);
* **its colour and roughness with age**: the colour model
  (:mod:`woodgen.appearance.colour`, the same kernels as ``displayColor``), plus
  the baker's effects (:mod:`._texture_kernels`, parameters in
  :data:`woodgen.appearance.params.MODEL`): seeded fibre streaks along the
  grain, blotches on the side, stains on end grain, a cavity term in cracks
  (darker with depth), darkened edges along checks and the arrises, and the
  side's weathering checks (:func:`weather_checks`);
* **relief**: a height field (earlywood eroded below latewood, fibre grooves
  along the side, fibres in crack walls, check edges and arrises rounded to
  :func:`edge_radius`, the weathering checks' grooves), turned into a normal map
  by finite differences in metres, with the OpenGL convention (+Y = +v, what
  glTF and UsdPreviewSurface expect).

Texels outside every island are filled from the nearest texel inside (so
filtering and mipmaps do not bleed background into the surface). The image's
first row is the top of the texture (v = 1), as PNG files are read by USD and,
with v flipped in the texture coordinates, by glTF. Deterministic: the noise is
seeded by ``spec.seed``.

Many Sections at once (:func:`bake_sets`): the noise is computed once a size,
and Sections with the same faces and UVs (the stable topology) rasterise once a
size and share their edge segments (:class:`Shared`); every set has the same bits
as a bake of its Section alone (tested).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from . import colour as ap
from ..mesh.labels import BARK, CRACK, END, KNOT, SIDE
from .params import A_DEPTH, A_HW, A_LABEL, A_OPEN, A_RING, A_RN, A_S, A_UP, A_X, MODEL

#: Maps of a texture set, and their file suffixes.
MAPS = ("base_color", "roughness", "normal")
#: Deflate level of the PNG files, given to ISA-L's zlib-compatible encoder
#: (``isal.isal_zlib``, levels 0-3). With the Up filter on every row, ISA-L's
#: level 1 encodes the default Section atlas (three 8192 x 4096 maps) in 0.8 s
#: of CPU against 2.5 s for zlib's level 1, and 5 % smaller (34.2 MB against
#: 36.1 MB); zlib's level 1 was as small as Pillow's adaptive filters at level 2
#: in a third of the time.
PNG_LEVEL = 1
#: Steps of the table of 8-bit sRGB of linear values 0..1 (:func:`srgb8_table`).
SRGB_STEPS = 65536


@dataclass
class TextureSet:
    """One Section's maps, (size, size) images, row 0 at the top."""

    size: int
    base_color: np.ndarray  # (H, W, 3) uint8, sRGB
    roughness: np.ndarray  # (H, W) uint8, linear
    normal: np.ndarray  # (H, W, 3) uint8, linear, OpenGL convention
    section: int = -1  # the Section it was baked for
    # PNG files already encoded, by map: a set two outputs share (the USD's and
    # the GLB's last Section) is encoded once
    _png: dict = field(default_factory=dict, repr=False, compare=False)

    def png_bytes(self, name: str) -> bytes:
        """The PNG file of map ``name`` (:func:`png_bytes`), encoded once."""
        data = self._png.get(name)
        if data is None:
            data = self._png[name] = png_bytes(getattr(self, name))
        return data


def png_bytes(arr: np.ndarray) -> bytes:
    """PNG of a uint8 image (H, W) grey or (H, W, 3) RGB: 8 bits a channel, every
    row with the Up filter (PNG spec 9.2: the difference from the row above), one
    zlib stream by ISA-L (:data:`PNG_LEVEL`; it releases the GIL, so maps encode
    side by side in threads)."""
    import struct
    import zlib

    from isal import isal_zlib

    a = np.ascontiguousarray(arr, np.uint8)
    h, w = a.shape[:2]
    channels = 1 if a.ndim == 2 else a.shape[2]
    if channels not in (1, 3):
        raise ValueError(f"png_bytes: 1 or 3 channels, not {channels}")
    rows = a.reshape(h, w * channels)
    raw = np.empty((h, w * channels + 1), np.uint8)
    raw[:, 0] = 2  # filter type Up
    raw[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=raw[1:, 1:])  # modulo 256

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0 if channels == 1 else 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", isal_zlib.compress(raw, PNG_LEVEL)) + chunk(b"IEND", b""))


# --------------------------------------------------------------------------
# rasterisation


def rasterise(uv_tri: np.ndarray, attr: np.ndarray, size: int, out=None, cover=None, window=None):
    """Rasterise triangles given in atlas UV (T, 3, 2) with attributes (T, 3, C)
    into (size, size, C) float32 images (row 0 = v 1); returns (out, cover).
    ``window = (row0, col0, rows, cols)`` rasterises only that part of the image
    (the returned arrays are the window)."""
    from ._texture_kernels import raster
    C = attr.shape[2]
    r0, c0, h, w = window if window is not None else (0, 0, size, size)
    if out is None:
        out = np.zeros((h, w, C), np.float32)
    if cover is None:
        cover = np.zeros((h, w), np.uint8)
    raster(_pixels(uv_tri, size, r0, c0), np.ascontiguousarray(attr, dtype=float), out, cover)
    return out, cover


def _pixels(uv_tri: np.ndarray, size: int, r0: int = 0, c0: int = 0) -> np.ndarray:
    """Atlas UV (T, 3, 2) in pixel units of a size x size image (row 0 = v 1),
    less the window's corner (r0, c0)."""
    px = np.empty(uv_tri.shape, float)
    px[..., 0] = uv_tri[..., 0] * size - c0
    px[..., 1] = (1.0 - uv_tri[..., 1]) * size - r0
    return np.ascontiguousarray(px)


@dataclass
class Shared:
    """What the bakes of meshes with the same faces, face labels and UVs (the
    stable topology's Sections) share at one size: the raster's coverage
    (triangle and barycentric weights a texel, :func:`raster_index`) and the
    edge segments (:func:`_edge_segments`, when the labels and raw UVs agree
    too). Bakes that use it give the same bits as bakes without it."""

    raster: tuple | None = None  # (tri (H, W) int32, bary (H, W, 3), cover (H, W) uint8)
    segments: dict | None = None  # labels -> (S, 2, 2) atlas UV segments
    # labels -> (E, 2) vertex pairs of the faces' boundary (:func:`_boundary_edges`),
    # for meshes whose segments differ (cracks shut at some Sections)
    boundary: dict | None = None
    # (row, column) of every texel's nearest covered texel (:func:`nearest_covered`
    # of raster's coverage), or None
    nearest: tuple | None = None


def _face_order(mesh) -> np.ndarray:
    """The faces in raster order: crack walls last, so their texels win where a
    wall meets the side at the mouth."""
    return mesh.faces[np.argsort(mesh.face_label, kind="stable")]


def raster_index(mesh, size: int) -> tuple:
    """(tri, bary, cover) of the mesh's faces in raster order (:func:`_face_order`)
    at ``size``: what :func:`bake` interpolates every Section's attributes from."""
    from ._texture_kernels import raster_index as kernel

    tri = np.zeros((size, size), np.int32)
    bary = np.zeros((size, size, 3))
    cover = np.zeros((size, size), np.uint8)
    kernel(_pixels(np.asarray(mesh.uv, float)[_face_order(mesh)], size), tri, bary, cover)
    return tri, bary, cover


def _same_faces(a, b) -> bool:
    return a is b or (np.array_equal(a.faces, b.faces) and np.array_equal(a.face_label, b.face_label)
                      and np.array_equal(a.uv, b.uv))


def _same_edges(a, b) -> bool:
    """Whether :func:`_edge_segments` of a and b are the same (given :func:`_same_faces`)."""
    return a is b or (np.array_equal(a.vertex_label, b.vertex_label)
                      and np.array_equal(np.asarray(a.meta["uv_raw"])[:, 0], np.asarray(b.meta["uv_raw"])[:, 0])
                      and np.array_equal(a.meta.get("shut", False), b.meta.get("shut", False)))


# --------------------------------------------------------------------------
# the bake (kernels in woodgen.appearance._texture_kernels)


def _mesh_attributes(mesh, section_times) -> np.ndarray:
    """(V, 9) per-vertex attributes for the raster."""
    V = len(mesh.vertices)
    raw = np.asarray(mesh.meta["uv_raw"], float)
    # knots are side (or end-grain) wood to the kernels (woodgen.appearance.knots draws them)
    label = _surface_labels(mesh).astype(float)
    opened = np.where(mesh.crack_section >= 0,
                      np.asarray(section_times)[np.maximum(mesh.crack_section, 0)], 0.0)
    a = np.zeros((V, 9))
    a[:, A_LABEL] = label
    a[:, A_UP] = np.asarray(mesh.normals, float)[:, 1]
    a[:, A_RING] = np.asarray(mesh.meta["ring_pos"], float)
    a[:, A_RN] = mesh.radius_norm
    a[:, A_HW] = mesh.heartwood
    a[:, A_DEPTH] = np.where(mesh.vertex_label == CRACK, raw[:, 0], 0.0)
    a[:, A_OPEN] = opened
    a[:, A_S] = raw[:, 0]  # side: arc fraction; crack: m from the mouth
    a[:, A_X] = mesh.vertices[:, 0]
    sx = mesh.meta.get("stub_sx")
    if sx is not None:  # branch stubs take the knot's texture off the side (woodgen.mesh.stubs)
        on = np.isfinite(sx[:, 0])
        a[on, A_S] = sx[on, 0]
        a[on, A_X] = sx[on, 1]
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
    for win, sub, out, sel in _end_islands(atlas, p / diameter, attr, size, img):
        for ch, k in ((A_RING, 0), (A_RN, 1), (A_HW, 2)):  # masked copies, not gathers
            np.copyto(sub[..., ch], out[..., k], where=sel)


def _end_islands(atlas, p_norm, attr, size, img):
    """For each end face's atlas island: (window, its view of ``img``, ``attr``
    rasterised over the triangles ``p_norm`` (lattice triangles' positions over
    the diameter), the texels of the island that the mesh's end face covers)."""
    for side in (-1, 1):
        isl = atlas.island(("end", side))
        if isl is None:
            continue
        uv = isl.offset + (p_norm + 0.5 - isl.raw_min) * isl.scale
        win = _island_window(isl, size)
        out, cov = rasterise(uv, attr, size, window=win)
        sub = img[win[0]:win[0] + win[2], win[1]:win[1] + win[3]]
        yield win, sub, out, (cov > 0) & (sub[..., A_LABEL] > 0.5) & (sub[..., A_LABEL] < 1.5)


def _end_growth(mesh, lattice, positions, size, img, species, seed):
    """The growth field at every end-face texel (:func:`.end_grain.end_texels`),
    or None for a lattice without one: the lattice's triangles at this Section's
    node positions carry their green (Section-0) positions, which the field is
    evaluated at; the exact ring position replaces ``A_RING`` there."""
    field_ = getattr(lattice, "growth", None)
    if field_ is None:
        return None
    from .end_grain import EndTexels, end_texels

    texels = _end_green_xy(mesh, lattice, positions, size, img)
    if texels is None:
        return None
    rows, cols, xy = texels
    et = end_texels(field_, xy, rows, cols, species.group == "hardwood", seed,
                    float(species.heartwood_fraction))
    img[rows, cols, A_RING] = et.ring_pos
    img[rows, cols, A_HW] = et.heartwood
    return EndTexels(*et)


def _end_green_xy(mesh, lattice, positions, size: int, img):
    """(rows, cols, green xy) of the end-face texels, or None: the lattice's
    triangles at this Section's node positions carry their green positions."""
    atlas = mesh.meta["atlas"]
    diameter = 2.0 * float(lattice.outer_radius)
    tri = np.asarray(lattice.triangles, np.int64)
    p = np.asarray(positions, float)[tri]
    green = np.asarray(lattice.positions, float)[tri]
    rows, cols, xy = [], [], []
    for win, _, out, sel in _end_islands(atlas, p / diameter, green, size, img):
        rr, cc = np.nonzero(sel)
        rows.append(rr + win[0])
        cols.append(cc + win[1])
        xy.append(out[rr, cc].astype(float))
    if not rows:
        return None
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(xy)


def _island_window(isl, size: int, pad: int = 2) -> tuple:
    """(row0, col0, rows, cols) of the texels an atlas island covers, padded."""
    c0 = max(int(np.floor(isl.offset[0] * size)) - pad, 0)
    c1 = min(int(np.ceil((isl.offset[0] + isl.size[0]) * size)) + pad, size)
    r0 = max(int(np.floor((1.0 - isl.offset[1] - isl.size[1]) * size)) - pad, 0)
    r1 = min(int(np.ceil((1.0 - isl.offset[1]) * size)) + pad, size)
    return r0, c0, max(r1 - r0, 0), max(c1 - c0, 0)


def _texel_metres(mesh, size: int, label_img: np.ndarray) -> np.ndarray:
    """Size of a texel on the surface, m (each label at its own density,
    :func:`woodgen.mesh.uvatlas.density`)."""
    from ..mesh.uvatlas import density

    side = 1.0 / (mesh.meta["atlas"].texel_per_metre * size)
    return side / density(np.rint(label_img))


def _surface_labels(mesh) -> np.ndarray:
    """(V,) the label each vertex is shaded as: a knot's corners on the side and
    the branch stubs' (woodgen.mesh.stubs) SIDE, a knot's on an end face END
    (``meta['island_label']``, woodgen.mesh.knot_faces)."""
    from ..mesh.uvatlas import STUB_ISLAND

    lab = np.asarray(mesh.meta.get("island_label", mesh.vertex_label))
    return np.where(np.isin(lab, (KNOT, STUB_ISLAND)), SIDE, lab).astype(np.asarray(mesh.vertex_label).dtype)


def _face_surfaces(mesh) -> np.ndarray:
    """(F,) each face's label for the edges of the surfaces: a knot on an end
    face END, a branch stub's faces -1 (closed shells with no edge)."""
    from ..mesh.knot_faces import end_knot_faces
    from ..mesh.stubs import stub_faces

    fl = np.asarray(mesh.face_label).astype(np.int64)
    if "island_label" in mesh.meta:
        fl[end_knot_faces(mesh)] = END
        fl[stub_faces(mesh)] = -1
    return fl


def _boundary_edges(mesh, labels) -> np.ndarray:
    """(E, 2) vertex pairs of the edges that exactly one face labelled ``labels``
    has, in the faces' order: a function of the faces and face labels only."""
    f = np.asarray(mesh.faces)[np.isin(_face_surfaces(mesh), labels)]
    if len(f) == 0:
        return np.zeros((0, 2), np.int64)
    if (KNOT in labels and SIDE in labels) or END in labels:
        # a knot's corners are copies of the side's or the end face's
        # (woodgen.mesh.knot_faces): the oval's outline is no edge of the surface
        f = _knot_twins(mesh)[f]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]).astype(np.int64)
    # an undirected edge as one integer (smaller vertex * V + larger): a 1-D
    # unique, not np.unique(axis=0)'s record sort; the same counts
    key = e.min(axis=1) * np.int64(len(mesh.vertices)) + e.max(axis=1)
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    return e[cnt[inv.reshape(-1)] == 1]


def _knot_twins(mesh) -> np.ndarray:
    """(V,) each vertex's index, a KNOT vertex's replaced by its SIDE (or END)
    copy (the same topological vertex and raw UV), where there is one."""
    lab = np.asarray(mesh.vertex_label)
    out = np.arange(len(lab))
    knot = np.flatnonzero(lab == KNOT)
    weld = mesh.meta.get("weld")
    if len(knot) == 0 or weld is None:
        return out
    weld = np.asarray(weld)
    side = np.flatnonzero(np.isin(lab, (SIDE, END)))
    raw = np.round(np.asarray(mesh.meta["uv_raw"], float) * 1e7).astype(np.int64)
    key = lambda i: weld[i].astype(np.int64) * 1_000_003 + raw[i, 0] * 7 + raw[i, 1]  # noqa: E731
    ks, order = key(side), None
    order = np.argsort(ks, kind="stable")
    ks = ks[order]
    q = key(knot)
    j = np.clip(np.searchsorted(ks, q), 0, max(len(ks) - 1, 0))
    hit = (len(ks) > 0) & (ks[j] == q) if len(ks) else np.zeros(len(q), bool)
    out[knot[hit]] = side[order[j[hit]]]
    return out


def _edge_segments(mesh, labels, boundary=None) -> np.ndarray:
    """(S, 2, 2) atlas UV segments of the boundary of the faces labelled
    ``labels`` (edges that one of those faces has and no other): the arrises and
    the checks' mouths, less the side's seam (where u wraps from 1 to 0) and
    the mouths of cracks not open at the mesh's Section (stable topology).
    ``boundary``: :func:`_boundary_edges` of the mesh's faces, when known."""
    e = _boundary_edges(mesh, labels) if boundary is None else boundary
    if len(e) == 0:
        return np.zeros((0, 2, 2))
    raw_u = np.asarray(mesh.meta["uv_raw"], float)[:, 0]
    lab = np.asarray(mesh.vertex_label)
    on_seam = lambda i: np.isin(lab[i], (SIDE, KNOT)) & ((raw_u[i] < 1e-9) | (raw_u[i] > 1.0 - 1e-9))  # noqa: E731
    e = e[~(on_seam(e[:, 0]) & on_seam(e[:, 1]))]
    # the stable topology carries every crack from the start: where a crack is
    # not open at this Section (meta 'shut': its walls and mouth meet) no edge
    shut = _shut(mesh)
    if shut is not None:
        e = e[~(shut[e[:, 0]] & shut[e[:, 1]])]
    return np.asarray(mesh.uv, float)[e]


def _shut(mesh):
    """(V,) bool of the points of cracks not open at the mesh's Section (stable
    topology), or None when there are none."""
    shut = mesh.meta.get("shut")
    return None if shut is None or not np.any(shut) else np.asarray(shut, bool)


def _edges(mesh, img, size: int, reach_m: float, segments: dict | None = None,
           boundary: dict | None = None) -> np.ndarray:
    """Distance, m, from each side and end-grain texel to the nearest edge of its
    face (a check's mouth, or the arris where the side meets an end face), up to
    ``reach_m``; inf elsewhere and farther. ``segments``: {labels:
    :func:`_edge_segments`}, computed when None (from ``boundary``, {labels:
    :func:`_boundary_edges`}, when given)."""
    return _label_distances(mesh, img, size, reach_m, lambda labels: (
        segments[labels] if segments is not None
        else _edge_segments(mesh, labels, None if boundary is None else boundary[labels])))


def _label_distances(mesh, img, size: int, reach_m: float, segments_of) -> np.ndarray:
    """Distance, m, from each texel labelled one of :data:`EDGE_LABELS`' groups to
    the nearest of ``segments_of(labels)`` ((S, 2, 2) atlas UV segments), up to
    ``reach_m``, at that label's texel size (:func:`woodgen.mesh.uvatlas.density`);
    inf elsewhere and farther."""
    from ._texture_kernels import segment_distance
    from ..mesh.uvatlas import density

    side_m = 1.0 / (mesh.meta["atlas"].texel_per_metre * size)
    lab = np.rint(img[..., A_LABEL])
    d = np.full(img.shape[:2], np.inf)
    for labels in EDGE_LABELS:
        uv = segments_of(labels)
        if len(uv) == 0:
            continue
        texel_m = side_m / float(density(labels[0]))
        px = np.empty_like(uv)
        px[..., 0] = uv[..., 0] * size
        px[..., 1] = (1.0 - uv[..., 1]) * size
        dist = np.full(img.shape[:2], np.inf)
        segment_distance(np.ascontiguousarray(px), reach_m / texel_m, dist)
        np.copyto(d, dist * texel_m, where=np.isin(lab, labels))
    return d


def _arris_segments(mesh, labels) -> np.ndarray:
    """(S, 2, 2) atlas UV segments of the arrises among the boundary edges of the
    faces labelled ``labels``: both ends on the side and an end face and on no
    crack (meta 'weld' groups)."""
    e = _boundary_edges(mesh, labels)
    if len(e) == 0:
        return np.zeros((0, 2, 2))
    lab = np.asarray(mesh.vertex_label)
    grp = np.asarray(mesh.meta["weld"], np.int64)
    n = int(grp.max()) + 1
    has = {k: np.bincount(grp[lab == k], minlength=n) > 0 for k in (SIDE, END, CRACK)}
    ok = has[SIDE] & has[END] & ~has[CRACK]
    e = e[ok[grp[e[:, 0]]] & ok[grp[e[:, 1]]]]
    return np.asarray(mesh.uv, float)[e]


def _arris_share(mesh, img, cover, size: int, radius: float, edge: np.ndarray, height: np.ndarray) -> None:
    """The normal map's share of the arris' rounding where the mesh rounds it
    (woodgen.mesh.arris, ``meta['arris']['radius']`` b): at texels nearer to an
    arris than to a check's mouth the kernel's quarter circle of ``radius``
    (:func:`edge_radius`) is replaced by one of ``radius - b`` (none once the mesh's
    radius is the larger), so the two do not add up. In place on ``height``."""
    b = float((mesh.meta.get("arris") or {}).get("radius", 0.0))
    if b <= 0.0 or radius <= 0.0:
        return
    d = _label_distances(mesh, img, size, radius, lambda labels: _arris_segments(mesh, labels))
    sel = (cover != 0) & (d < radius) & (d <= edge * (1.0 + 1e-9))

    def quarter(r, e):
        q = np.maximum(r - e, 0.0)
        return np.where(e < r, r - np.sqrt(np.maximum(r * r - q * q, 0.0)), 0.0)

    e = np.maximum(d[sel], 0.0)
    rest = max(radius - b, 0.0)
    height[sel] += quarter(radius, e) - quarter(rest, e)  # the kernel subtracted the first


def weather_checks(t: float) -> tuple:
    """(share of cells with a check, width at the middle m) of the side's
    weathering checks after t years (``MODEL.checks``)."""
    p = MODEL.checks
    t = max(float(t), 0.0)
    share = p.share * (1.0 - np.exp(-t / p.onset))
    return float(share), float(min(p.width_per_year * t, p.width_max))


def edge_band(t: float) -> float:
    """Width of the darkened band along check edges and arrises after t years
    outdoors, m (``MODEL.edges``)."""
    p = MODEL.edges
    return p.band + p.band_per_year * t


def edge_radius(t: float) -> float:
    """Rounding radius of check edges and arrises after t years outdoors, m
    (``MODEL.edges``)."""
    p = MODEL.edges
    return float(min(p.radius + p.radius_per_year * max(t, 0.0), p.radius_max))


@functools.lru_cache(maxsize=1)
def srgb8_table() -> np.ndarray:
    """8-bit sRGB of linear values 0..1 in :data:`SRGB_STEPS` steps, for the
    shading kernel: the transfer curve's steepest slope (12.92 x 255) moves less
    than 0.05 of a level a step, so the table rounds as the formula does but in
    rare ties; the power law is the costliest part of a texel otherwise."""
    srgb = ap.linear_to_srgb(np.linspace(0.0, 1.0, SRGB_STEPS + 1))
    table = np.rint(255.0 * srgb).clip(0, 255).astype(np.uint8)
    table.flags.writeable = False
    return table


def noise_fields(mesh, spec, size: int, pool=None, mask=None) -> np.ndarray:
    """The bake's noise at every texel, (size, size, 4) (``params.N_*``):
    a function of the atlas and the seed only, so Sections sharing an atlas share
    it. ``pool`` (a thread pool) computes bands of rows side by side. ``mask``
    (size, size): only where it is nonzero (0 elsewhere), for bakes whose faces
    cover no other texel (the shading pass reads the noise only there)."""
    from ._texture_kernels import noise_fields as kernel
    from ._texture_kernels import noise_fields_at

    out = np.empty((size, size, 4)) if mask is None else np.zeros((size, size, 4))
    m_per_unit = 1.0 / mesh.meta["atlas"].texel_per_metre
    bands = np.linspace(0, size, 9 if pool is not None else 2).astype(int)
    jobs = [(int(a), int(b)) for a, b in zip(bands[:-1], bands[1:])]
    if mask is None:
        run = (lambda job: kernel(MODEL, m_per_unit, np.int64(spec.seed), job[0], job[1], out))
    else:
        run = (lambda job: noise_fields_at(MODEL, m_per_unit, np.int64(spec.seed), job[0], job[1], mask, out))
    list(pool.map(run, jobs) if pool is not None else map(run, jobs))
    return out


#: The face labels whose boundaries :func:`_edges` measures from (side, end grain).
EDGE_LABELS = ((SIDE, KNOT), (END,))


def bake(mesh, result, spec, size: int | None = None, section_times=None, noise=None,
         shared: Shared | None = None) -> TextureSet:
    """Bake the texture set of one :class:`~woodgen.mesh.SectionMesh`.

    Parameters
    ----------
    mesh : SectionMesh (its ``uv`` is the atlas; ``meta`` has ``atlas``,
        ``uv_raw``, ``ring_pos``)
    result : SimulationResult (the lattice and the Section's node positions)
    spec : Spec (species, seed; ``texture_size`` when ``size`` is None)
    size : texture resolution, texels
    section_times : (S,) years of every Section (crack exposure); default from result
    noise : :func:`noise_fields` of this mesh's atlas at ``size`` (computed at the
        texels the mesh covers when None)
    shared : :class:`Shared` of meshes with this mesh's faces and UVs at ``size``
        (the same bits, less work; computed for this mesh alone when None)
    """
    size = int(size if size is not None else getattr(spec, "texture_size", 2048))
    species = spec.resolved_species()
    if section_times is None:
        section_times = ap.section_times(result)
    t = float(mesh.time)
    attr = _mesh_attributes(mesh, section_times)
    faces = _face_order(mesh)
    if shared is not None and shared.raster is not None:
        from ._texture_kernels import raster_gather

        tri, bary, cover = shared.raster
        cover = cover.copy()
        img = np.zeros((size, size, attr.shape[1]), np.float32)
        raster_gather(tri, bary, cover, np.ascontiguousarray(attr[faces]), img)
    else:
        img, cover = rasterise(np.asarray(mesh.uv, float)[faces], attr[faces], size)
    _end_rings(mesh, result.lattice, result.states[mesh.section].positions, size, img)
    grain = _end_growth(mesh, result.lattice, result.states[mesh.section].positions, size, img,
                        species, int(spec.seed))

    from ._texture_kernels import fill_from, fill_outside, shade
    if noise is None:  # at the covered texels only, the others are never read
        noise = noise_fields(mesh, spec, size, mask=cover)
    tex_m = _texel_metres(mesh, size, img[..., A_LABEL])
    band, radius = edge_band(t), edge_radius(t)
    edge = _edges(mesh, img, size, max(5.0 * band, radius), None if shared is None else shared.segments,
                  None if shared is None else shared.boundary)
    rgb8 = np.zeros((size, size, 3), np.uint8)
    rough8 = np.full((size, size), 255, np.uint8)
    height = np.zeros((size, size))
    # the wood kernels know the wood's labels: bark texels shade as side, then
    # woodgen.appearance.bark overwrites them
    bark_texels = np.rint(img[..., A_LABEL]) == BARK
    img[..., A_LABEL][bark_texels] = SIDE
    shade(img, cover, edge, tex_m, noise, ap.species_figures(species), MODEL, srgb8_table(), t,
          band, radius, *weather_checks(t), 1.0 / mesh.meta["atlas"].texel_per_metre, np.int64(spec.seed),
          rgb8, rough8, height)
    _arris_share(mesh, img, cover, size, radius, edge, height)
    if grain is not None:  # latewood bands, reaction wood, rays (woodgen.appearance.end_grain)
        from . import end_grain
        end_grain.apply(grain, species, tex_m, rgb8, rough8, height, MODEL.rings.falloff, srgb8_table(), t)
    if getattr(result.lattice, "knots", None) is not None and len(result.lattice.knots):
        from . import knots as knot_look  # the knots' ovals and end-face knots

        end_xy = (_end_green_xy(mesh, result.lattice, result.states[mesh.section].positions, size, img)
                  if (result.lattice.knot is not None and (result.lattice.knot >= 0).any()) else None)
        knot_look.apply(mesh, result.lattice, img, tex_m, rgb8, rough8, height, srgb8_table(), t,
                        float(species.erosion_rate), int(spec.seed), end_xy)
    if getattr(spec, "end_marks", "none") != "none":  # saw marks on the end faces
        from .sawmarks import end_mark_heights

        (rr, cc), dh = end_mark_heights(mesh, spec, size, img[..., A_LABEL], tex_m, t,
                                        float(species.erosion_rate), 2.0 * float(result.lattice.outer_radius))
        height[rr, cc] += dh
    img[..., A_LABEL][bark_texels] = BARK
    from .bark import apply as bark_apply  # the bark island and the wood where bark lies or lay

    bark_apply(mesh, spec, size, img, cover, rgb8, rough8, height, t, species, srgb8_table())
    # no background bleeds into mipmaps
    if shared is not None and shared.nearest is not None:
        fill_from(cover, *shared.nearest, rgb8, rough8, height, tex_m)
    else:
        fill_outside(cover, rgb8, rough8, height, tex_m)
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
    lab = _surface_labels(mesh)
    side, end = lab == SIDE, lab == END
    if "stub_sx" in mesh.meta:  # the branch stubs' frames are their own (woodgen.mesh.stubs)
        side &= ~np.isfinite(np.asarray(mesh.meta["stub_sx"])[:, 0])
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


# --------------------------------------------------------------------------
# many Sections


def can_bake(meshes, result) -> bool:
    """Whether the meshes carry what the baker needs (the mesh builder's atlas and
    raw UVs, and a lattice): hand-made meshes are exported without textures."""
    lattice = getattr(result, "lattice", None)
    return lattice is not None and all(
        m.meta and all(k in m.meta for k in ("atlas", "uv_raw", "ring_pos", "outline")) for m in meshes.meshes)


def bake_sets(result, meshes, spec, plan) -> dict:
    """{(mesh index, size): TextureSet} of the pairs in ``plan`` ({index: size} or
    (index, size) pairs); several sizes of one Section are baked once each."""
    from collections import Counter
    from concurrent.futures import ThreadPoolExecutor

    times = ap.section_times(result, meshes)
    pairs = plan.items() if isinstance(plan, dict) else plan
    keys = sorted({(int(i), int(size)) for i, size in pairs})
    if not keys:
        return {}

    def one(key):
        ts = bake(meshes.meshes[key[0]], result, spec, key[1], section_times=times, noise=noise.get(key[1]),
                  shared=shared.get((group[key[0]], key[1])))
        ts.section = int(meshes.meshes[key[0]].section)
        return ts

    from ._texture_kernels import nearest_covered

    bake(meshes.meshes[keys[0][0]], result, spec, 16, section_times=times)  # loads the kernels, once
    group, segments, boundary = _geometry_groups(meshes.meshes, {k[0] for k in keys})
    counts: dict = {}  # (group, size) -> bakes; those baked more than once rasterise once
    for i, size in keys:
        counts[group[i], size] = counts.get((group[i], size), 0) + 1
    twice = sorted(k for k, n in counts.items() if n > 1)
    # the kernels release the GIL: bake Sections side by side, the largest first
    # (each is independent, so the result does not depend on the number of threads)
    with ThreadPoolExecutor(worker_threads(len(keys))) as pool:
        indexes = dict(zip(twice, pool.map(lambda gs: raster_index(meshes.meshes[gs[0]], gs[1]), twice)))
        # the noise depends on the atlas and the size only: once a size baked more
        # than once when the Sections share one atlas (the mesh builder's default),
        # at the covered texels only where all those bakes share one raster; a size
        # baked once computes its own in its bake, at the texels it covers
        one_atlas = len({id(m.meta["atlas"]) for m in meshes.meshes}) == 1
        noise = {}
        per_size = Counter(size for _, size in keys)
        for s in sorted(size for size, n in per_size.items() if n > 1) if one_atlas else ():
            groups = {g for g, size in counts if size == s}
            only = indexes.get((next(iter(groups)), s)) if len(groups) == 1 else None
            noise[s] = noise_fields(meshes.meshes[0], spec, s, pool, None if only is None else only[2])
        nearest = dict(zip(twice, pool.map(lambda gs: nearest_covered(indexes[gs][2]), twice)))
        shared = {(g, size): Shared(raster=indexes.get((g, size)), segments=segments.get(g),
                                    boundary=boundary.get(g), nearest=nearest.get((g, size)))
                  for g, size in counts}
        order = sorted(keys, key=lambda k: (-k[1], k[0]))
        sets = dict(zip(order, pool.map(one, order)))
    return {k: sets[k] for k in keys}


def _geometry_groups(meshes, used) -> tuple[dict, dict, dict]:
    """({mesh index: group}, {group: edge segments}, {group: boundary edges}) of
    the meshes ``used``: a group is named by the first of the meshes with its
    faces, face labels and UVs (:func:`_same_faces`); its edge segments are
    shared when every member's labels and raw UVs agree too
    (:func:`_same_edges`), else its faces' boundary edges (:func:`_boundary_edges`)."""
    group: dict = {}
    heads: list = []
    for i in sorted(used):
        g = next((h for h in heads if _same_faces(meshes[h], meshes[i])), None)
        if g is None:
            heads.append(i)
            g = i
        group[i] = g
    segments, boundary = {}, {}
    for h in heads:
        if all(_same_edges(meshes[h], meshes[i]) for i, g in group.items() if g == h):
            segments[h] = {labels: _edge_segments(meshes[h], labels) for labels in EDGE_LABELS}
        elif sum(g == h for g in group.values()) > 1:
            boundary[h] = {labels: _boundary_edges(meshes[h], labels) for labels in EDGE_LABELS}
    return group, segments, boundary


def worker_threads(n: int) -> int:
    """Threads for n independent jobs (bakes, PNG encodings): at most the CPUs, and 4."""
    import os

    return max(1, min(n, os.cpu_count() or 1, 4))
