"""Binary glTF 2.0 (.glb) export for game engines and web viewers.

What is written
---------------
Metres, +Y up (glTF's fixed frame; the spec's ``up_axis``/``meters_per_unit``
apply to USD only), one PBR metallic-roughness material ``weathered_wood`` for
the whole asset, and per vertex: POSITION, NORMAL (unit), TEXCOORD_0 and, when
textured, TANGENT (plain and meshopt buffers; Draco leaves it to the client's
MikkTSpace, see "Compression"); without textures COLOR_0 (linear RGBA, normalized unsigned
short by default, alpha 1) from :func:`woodgen.appearance.colour.vertex_colours`,
the one shared colour model (the USD exporter uses the same). Triangles are
indexed (uint16 below 65,535 vertices, else uint32). ``asset.extras`` holds
``species``, ``seed``, ``ages`` (years of each written Section), ``sections``
(their indices), ``mode``, ``seconds_per_section``, ``topology``,
``compression``, ``generator_version`` and ``spec`` (the resolved spec,
``Spec.to_dict()``). Each Section's node carries ``extras.section`` and
``extras.age_years``.

Textures
--------
One material, three images (base colour sRGB, metallic-roughness with roughness
in G and metallic 0 in B, an OpenGL tangent-space normal map): an atlas of
every written Section's baked set (:mod:`woodgen.export.atlas`, the USD exporter's layout: power-of-two
tiles aligned to their size, at most :data:`MAX_ATLAS` texels a side; the tile of each Section
is in the material's ``extras.atlas.tiles``, ``[column, row, edge]``). Each
Section node's TEXCOORD_0 is moved into its tile, so the Sections share the
material (one draw state for the whole animation; KHR_texture_transform would
need a material per Section, since the transform sits on the material's
texture references). Images are lossy WebP (``EXT_texture_webp``, required; no
PNG fallback: a PNG atlas of the default asset alone is over the 10 MB budget,
and every loader that reads the compressed geometry reads WebP). Why WebP and
not KTX2: :mod:`woodgen.export.gltf_codecs`. Static assets and the morph layout
carry one set, their own Section's / the last Section's.

Compression
-----------
``compression`` (``spec.gltf_compression``, ``--gltf-compression``):

``'draco'`` (default): ``KHR_draco_mesh_compression``, required. Each
    primitive's positions (14 bits over one cube round the whole file, so points
    that do not move decode the same at every Section), normals (10 bits),
    texture coordinates (14 bits) and the other attributes (generic, float) in
    one Draco bitstream. TANGENT sits beside it as a plain accessor in the
    decoded vertex order, normalized bytes (``KHR_mesh_quantization``,
    required): as a Draco generic attribute DracoPy stores it as unquantised
    floats, 80 % of the bitstream, and without it the validator warns
    (MESH_PRIMITIVE_GENERATED_TANGENT_SPACE); the accessors describe the decoded mesh (Draco
    renumbers the vertices; the morph base keeps its order, its targets stay
    plain floats). The default because Blender 5.0's importer, three.js,
    Babylon.js, Godot 4, glTFast and Unreal read it; Blender refuses
    EXT_meshopt_compression.
``'meshopt'``: ``EXT_meshopt_compression``, required: every vertex and index
    view re-encoded by meshoptimizer's codecs (lossless on what it is given; a
    fallback buffer with no data keeps the views' uncompressed layout), with
    POSITION as normalized shorts in metres (1/32767 m; float32 for a log
    reaching 1 m from its centre), NORMAL and TANGENT as normalized bytes and
    TEXCOORD_0 as normalized shorts (``KHR_mesh_quantization``). Decodes faster than Draco
    (three.js, Babylon.js, glTFast, gltfpack's tools); not Blender. Needs the
    ``meshopt`` extra (``pip install "woodgen[meshopt]"``).
``'none'``: plain buffers (indices and UVs written once and shared between
    Section nodes where equal, as in the stable topology).

Timing: Section k plays from ``k * seconds_per_section`` s, by default
``spec.frames_per_section / 24`` (the USD exporter's time code
``k * frames_per_section`` at 24 time codes a second: one timing for both
formats; 12 frames, half a second, a Section by default). The Section index is
the key, so a subsampled file (``max_sections``) keeps every written Section
at its own time and holds it until the next written one.

Modes
-----
``section=N`` or ``age=YEARS`` (nearest Section, the earlier one on a tie):
    one static asset: 1 node, 1 mesh, no animation. Suits every engine.

Default, ``mode="nodes"`` (scale switch): an animated asset through the ages.
    A root node ``woodgen_log`` with one child node per Section, each with its
    own mesh (that Section's POSITION, NORMAL and TEXCOORD_0 in its atlas tile;
    with plain or meshopt buffers the indices are written once and shared when
    identical, as in the stable topology). One
    animation ``ageing`` switches the children with STEP-interpolated ``scale``
    channels: Section k's node has scale 1 from k * seconds_per_section until
    the next written Section and 0 otherwise (the nodes' static scales show Section 0,
    so a viewer that ignores animation shows the green log). Positions and
    colours are exactly the mesh builder's and the colour model's at every
    Section, and it works with varying or stable topology. It uses only core
    node-transform animation, so it plays wherever glTF node animation is
    imported: three.js, Babylon.js, Godot 4 (AnimationPlayer), Unity
    (glTFast/UnityGLTF animation clips), Unreal (Interchange importer, as a
    level sequence) and Blender (per-object scale keyframes, constant
    interpolation); the draw cost is one visible mesh at a time. This is the
    mode to use when the greying must show. Cost: one full vertex set per
    Section (uncompressed: 48 bytes a vertex a Section with tangents).
    ``node_visibility=True`` adds the optional KHR_node_visibility flag on each
    Section node, switched by KHR_animation_pointer channels with the same keys,
    for viewers that implement those extensions (they hide nodes by flag instead
    of collapsing them); everything else keeps using the scale switch. They are
    listed in ``extensionsUsed`` only, never required; the validator does not
    fully check them and says so as infos.

``mode="morph"`` (morph targets): one node, one mesh whose base is the first
    written Section; one morph target per later Section holding POSITION,
    NORMAL and COLOR_0 deltas; the ``weights`` animation is one-hot (target k-1
    has weight 1 from Section k's time on), STEP by default (``interpolation="LINEAR"``
    blends smoothly between neighbouring Sections). Needs the stable topology
    (every Section the same vertices and faces). Positions are base + delta, equal
    to the mesh builder's up to float32 rounding (< 1e-6 m for logs under 10 m).
    Suits pipelines built on blend shapes (Unity, Unreal, Godot and Blender
    import the targets as blend shapes / shape keys, named by
    ``extras.targetNames``). Only one weight is non-zero at any time, so
    renderers that apply only the 8 strongest targets (older three.js: 4 when
    normals are morphed too) still show the right Section, but every target
    costs memory, and some engines cap the number of blend shapes: keep
    ``max_sections`` modest. Morphed COLOR_0 is optional in glTF (clients MAY
    support it): three.js applies it, but importers that carry only position
    and normal blend shapes (Blender's shape keys, most engine importers) show
    the base (Section 0) colour throughout. Cost: 40 bytes a vertex a Section
    (float32 deltas); compressed files (Draco, meshopt) store position deltas as
    normalized shorts (1/32767 m) and normal deltas as normalized bytes where
    they fit in [-1, 1] (``KHR_mesh_quantization``), and Draco keeps the base's
    vertex order (sequential coding) for them.

Shader attributes
-----------------
``shader_attributes=True`` adds application-specific float attributes
``_LABEL`` (0 side, 1 end grain, 2 crack, 3 bark, 4 knot), ``_KNOT`` (1 on a knot's
faces, :data:`KNOT_ATTRIBUTE`), ``_RADIUS_NORM``, ``_RING_PHASE``,
``_HEARTWOOD`` and ``_CRACK_SECTION`` (opening Section, -1 off cracks), so an
end-grain shader can draw rings: three.js, Babylon.js and Blender keep them
(Blender as generic mesh attributes); most engine importers drop them. In the
morph layout they come from the base Section (they do not change in the stable
topology).

Size limits
-----------
Animated files grow with Sections x vertices. ``max_sections`` (default
:data:`MAX_SECTIONS`) caps the Sections written: when the sequence has more, an
evenly spaced subset that always keeps the first and last Section is written
(``asset.extras.sections`` lists which). Pass ``max_sections=None`` for all.
``colour_bits=8`` halves the colour attribute (normalized unsigned byte; 8-bit
linear colour bands visibly in dark tones, so 16 is the default).

Levels of detail
----------------
With ``spec.lods`` = n > 1, level k (1 .. n - 1) is written beside the file as
:func:`woodgen.export.gltf_format.lod_path` (``<stem>_lod<k>.glb``) by this
writer, from the level's meshes (:func:`woodgen.mesh.lod.lods_for`), the same
textures (every level keeps original vertices and their UVs) and the
vertex colours of the kept vertices (:meth:`woodgen.appearance.stage.Look.for_level`).
Each level file is a complete asset (same animation and material; its
``asset.extras`` spec says ``lods = 1``). The files of one call share the
encoded WebP atlases (``image_cache``): each atlas is encoded once and every level
file holds the bytes its own encode would give. One file per level rather than
``MSFT_lod``: the Khronos validator does not check MSFT_lod (it reports
UNSUPPORTED_EXTENSION, an info), so the levels inside such a file would go
unvalidated; an engine streams or picks the levels as separate assets anyway.

Validation: every layout and compression passes the Khronos glTF-Validator
(2.0.0-dev.3.10) with zero errors and zero warnings. Its infos: it cannot decode
Draco or meshopt (UNSUPPORTED_EXTENSION), so it checks their JSON and not the
decoded data, and sees the Draco bitstreams' views as unused (UNUSED_OBJECT);
the tests decode both and compare.

The file is written by hand with numpy (header, JSON chunk, BIN chunk) so the
same input gives byte-identical output; it goes through
:func:`woodgen.io.atomic_write`.
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import WoodgenError
from ..io import atomic_write
from ..mesh.sequence import pick_section
from . import atlas as section_atlas, texturing
from .gltf_format import lod_path

#: Largest edge of the GLB's atlas, texels (mobile GPUs' common limit; the
#: USD atlas goes to :data:`woodgen.export.atlas.MAX_SIZE`).
MAX_ATLAS = 4096
#: Value of the atlas texels outside every tile, per map (never sampled).
ATLAS_FILL = {"base_color": (128, 128, 128), "metallic_roughness": (255, 200, 0), "normal": (128, 128, 255)}
#: Default cap on the Sections an animated file holds (see "Size limits").
MAX_SECTIONS = 64
MODES = ("nodes", "morph")
#: Optional per-vertex attributes for engine-side wood shaders -> SectionMesh field.
SHADER_ATTRIBUTES = {"_LABEL": "vertex_label", "_RADIUS_NORM": "radius_norm",
                     "_RING_PHASE": "ring_phase", "_HEARTWOOD": "heartwood",
                     "_CRACK_SECTION": "crack_section"}
#: The per-vertex knot attribute written with the shader attributes: 1.0 on the
#: vertices of the faces labelled KNOT (:mod:`woodgen.mesh.knot_faces`; their
#: vertices keep the side's label, UVs and attributes), 0.0 elsewhere.
KNOT_ATTRIBUTE = "_KNOT"


def knot_vertices(m) -> np.ndarray:
    """(V,) bool: the vertex belongs to a face labelled KNOT."""
    from ..mesh.labels import KNOT

    out = np.zeros(len(m.vertices), bool)
    out[np.asarray(m.faces)[np.asarray(m.face_label) == KNOT].ravel()] = True
    return out


#: GLB lengths are uint32; many loaders (ArrayBuffer, Unity) also stop at 2 GiB.
GLB_MAX_BYTES = 2**31 - 1
INTERPOLATIONS = ("STEP", "LINEAR")
#: Geometry compression of a GLB (module docstring, "Compression").
from ..spec import GLTF_COMPRESSIONS as COMPRESSIONS  # noqa: E402 - one list, the spec checks it

# glTF enums
_BYTE, _UBYTE, _SHORT, _USHORT, _UINT, _FLOAT = 5120, 5121, 5122, 5123, 5125, 5126
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TRIANGLES = 4
_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
_DTYPE = {_UBYTE: "<u1", _USHORT: "<u2", _UINT: "<u4", _FLOAT: "<f4", _SHORT: "<i2", _BYTE: "<i1"}


class _Buffer:
    """The GLB binary chunk: one bufferView per accessor, 4-byte aligned,
    identical data written once (dedupe by content: shared indices/UVs in the
    stable topology, shared animation inputs)."""

    def __init__(self):
        self.parts: list[bytes] = []
        self.size = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []
        self._seen: dict = {}
        self._geometry: list = []  # (view, target, element bytes, count) of every view, in order

    def add(self, data: np.ndarray, type_: str, component: int, *, normalized: bool = False,
            target: int | None = None, minmax: bool = False) -> int:
        """Append an accessor for ``data`` (count, n) or (count,); return its index.
        Vertex elements that are not a multiple of 4 bytes (VEC3 of bytes or shorts)
        are padded to one, with the view's ``byteStride`` saying so (glTF aligns
        every vertex element to 4 bytes)."""
        arr = np.ascontiguousarray(data, dtype=_DTYPE[component])
        n = _COMPONENTS[type_]
        arr = arr.reshape(-1, n) if n > 1 else arr.reshape(-1)
        stride = arr.itemsize * n
        padded = arr
        if target == _ARRAY_BUFFER and stride % 4:
            width = -(-stride // 4) * 4 // arr.itemsize
            padded = np.zeros((arr.shape[0], width), arr.dtype)
            padded[:, :n] = arr
            stride = width * arr.itemsize
        raw = padded.tobytes()
        key = (hashlib.sha256(raw).digest(), type_, component, normalized, target, minmax)
        if key in self._seen:
            return self._seen[key]
        view = self._view(raw, target, stride=stride, count=int(arr.shape[0]))
        if padded is not arr:
            self.views[view]["byteStride"] = stride
        acc = {"bufferView": view, "componentType": component,
               "count": int(arr.shape[0]), "type": type_}
        if normalized:
            acc["normalized"] = True
        if minmax:
            acc.update(_minmax(arr, component))
        self.accessors.append(acc)
        self._seen[key] = len(self.accessors) - 1
        return self._seen[key]

    def add_bare(self, count: int, type_: str, component: int, *, normalized: bool = False,
                 bounds: np.ndarray | None = None) -> int:
        """An accessor with no bufferView (its data comes from a Draco primitive);
        ``bounds``: the decoded values whose min/max it declares."""
        acc = {"componentType": component, "count": int(count), "type": type_}
        if normalized:
            acc["normalized"] = True
        if bounds is not None:
            acc.update(_minmax(np.ascontiguousarray(bounds, _DTYPE[component]), component))
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def add_image(self, data: bytes) -> int:
        """Append an image's bytes as a bufferView (no accessor); return its index."""
        key = (hashlib.sha256(data).digest(), "image")
        if key not in self._seen:
            self._seen[key] = self._view(data, None)
        return self._seen[key]

    def add_raw(self, data: bytes) -> int:
        """Append opaque bytes (a Draco bitstream) as a bufferView; return its index."""
        return self._view(data, None)

    def _view(self, raw: bytes, target, stride: int = 0, count: int = 0) -> int:
        """Append ``raw`` 4-byte aligned as a new bufferView; return its index."""
        pad = (-self.size) % 4
        if pad:
            self.parts.append(b"\0" * pad)
            self.size += pad
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.parts.append(raw)
        self.size += len(raw)
        self._geometry.append((len(self.views) - 1, target, stride, count))
        return len(self.views) - 1

    def blob(self) -> bytes:
        out = b"".join(self.parts)
        return out + b"\0" * ((-len(out)) % 4)

    def meshopt(self) -> tuple[bytes, list]:
        """Re-encode every vertex and index view with EXT_meshopt_compression:
        (the GLB's BIN chunk, the buffers list). The compressed bytes go to buffer
        0 (the BIN chunk); the views keep their uncompressed layout in buffer 1,
        a fallback buffer with no data (``extensionsRequired``: a loader must
        decode). Images and animation data stay as they are in buffer 0."""
        from . import gltf_codecs

        blob = self.blob()
        parts, size, fallback = [], 0, 0
        for vi, target, stride, count in self._geometry:
            view = self.views[vi]
            raw = blob[view["byteOffset"]:view["byteOffset"] + view["byteLength"]]
            ext = None
            if target == _ARRAY_BUFFER and stride % 4 == 0:
                ext = {"mode": "ATTRIBUTES", "byteStride": stride, "count": count}
                data = gltf_codecs.meshopt_vertices(raw, stride)
                view["byteStride"] = stride
            elif target == _ELEMENT_ARRAY_BUFFER and count % 3 == 0:
                ext = {"mode": "TRIANGLES", "byteStride": stride, "count": count}
                idx = np.frombuffer(raw, _DTYPE[_USHORT if stride == 2 else _UINT])
                data = gltf_codecs.meshopt_indices(idx, int(idx.max()) + 1 if len(idx) else 0)
            else:
                data = raw
            pad = (-size) % 4
            parts.append(b"\0" * pad)
            size += pad
            if ext is None:
                view["byteOffset"] = size
            else:
                fallback += (-fallback) % 4
                ext.update(buffer=0, byteOffset=size, byteLength=len(data))
                view.update(buffer=1, byteOffset=fallback)
                view["extensions"] = {"EXT_meshopt_compression": ext}
                fallback += view["byteLength"]
            parts.append(data)
            size += len(data)
        out = b"".join(parts)
        out += b"\0" * ((-len(out)) % 4)
        buffers = [{"byteLength": len(out)},
                   {"byteLength": fallback, "extensions": {"EXT_meshopt_compression": {"fallback": True}}}]
        return out, buffers


def _minmax(arr: np.ndarray, component: int) -> dict:
    a2 = arr.reshape(arr.shape[0], -1)
    conv = float if component == _FLOAT else int
    return {"min": [conv(v) for v in a2.min(axis=0)], "max": [conv(v) for v in a2.max(axis=0)]}


def subsample(n: int, max_sections: int | None) -> list[int]:
    """Evenly spaced indices 0..n-1, at most ``max_sections``, first and last kept."""
    if max_sections is None or n <= max_sections:
        return list(range(n))
    if max_sections < 2:
        raise WoodgenError(f"max_sections must be at least 2 for an animated file, got {max_sections}")
    idx = np.unique(np.round(np.linspace(0, n - 1, max_sections)).astype(int))
    return [int(i) for i in idx]


def _unit_normals(normals: np.ndarray, section: int) -> np.ndarray:
    """float32 unit normals (the validator rejects non-unit NORMAL data).

    A zero normal (a closed, zero-width crack face in the stable topology) gets
    +Y: the face has no area, so its shading is never seen.
    """
    n = np.asarray(normals, dtype=np.float64)
    length = np.linalg.norm(n, axis=1)
    if not np.all(np.isfinite(length)):
        raise WoodgenError(f"Section {section}: the mesh has non-finite normals")
    bad = length < 1e-12
    n = n / np.where(bad, 1.0, length)[:, None]
    n[bad] = (0.0, 1.0, 0.0)
    return n.astype(np.float32)


def _check_mesh(m) -> None:
    v = np.asarray(m.vertices)
    f = np.asarray(m.faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise WoodgenError(f"Section {m.section}: mesh has no vertices")
    if not np.all(np.isfinite(v)):
        raise WoodgenError(f"Section {m.section}: the mesh has non-finite vertex positions")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise WoodgenError(f"Section {m.section}: mesh has no triangles")
    if f.min() < 0 or f.max() >= len(v):
        raise WoodgenError(f"Section {m.section}: a face index is out of range")


#: Largest position or morph delta (metres) a normalized short holds; its step
#: is 1/32767 of it (30.5 um).
_DELTA_RANGE = 1.0


class _Writer:
    """Builds the primitives into one :class:`_Buffer`: plain accessors
    (``compression`` 'none' and 'meshopt', whose views the buffer re-encodes
    at the end) or Draco-compressed primitives ('draco')."""

    def __init__(self, colour_bits: int, shader_attributes: bool = False, compression: str = "none",
                 box=None):
        if colour_bits not in (8, 16):
            raise WoodgenError(f"colour_bits must be 8 or 16, got {colour_bits}")
        if compression not in COMPRESSIONS:
            raise WoodgenError(f"glTF compression must be one of {', '.join(COMPRESSIONS)}, "
                               f"got '{compression}'")
        self.colour_bits = colour_bits
        self.shader_attributes = bool(shader_attributes)
        self.compression = compression
        self.box = box  # (origin (3,), extent): Draco's quantisation cube, one per file
        self.buf = _Buffer()
        self.decoded = None  # the last compressed primitive's attributes as a loader reads them
        self.quantised = False  # KHR_mesh_quantization used (compressed files)

    def indices(self, m) -> int:
        faces = np.asarray(m.faces).reshape(-1)
        return self.buf.add(faces, "SCALAR", _index_type(len(m.vertices)), target=_ELEMENT_ARRAY_BUFFER)

    def colour(self, rgb: np.ndarray) -> int:
        rgba = np.concatenate([np.clip(rgb, 0.0, 1.0), np.ones((len(rgb), 1))], axis=1)
        if self.colour_bits == 16:
            q = np.round(rgba * 65535.0).astype(np.uint16)
            return self.buf.add(q, "VEC4", _USHORT, normalized=True, target=_ARRAY_BUFFER)
        q = np.round(rgba * 255.0).astype(np.uint8)
        return self.buf.add(q, "VEC4", _UBYTE, normalized=True, target=_ARRAY_BUFFER)

    @staticmethod
    def uv(m, tile=None) -> np.ndarray:
        """TEXCOORD_0: v flipped (glTF's images start at the top row, as woodgen's
        do), then moved into the Section's atlas tile (``tile``: (scale, offset))."""
        uv = np.asarray(m.uv, np.float64).copy()
        uv[:, 1] = 1.0 - uv[:, 1]
        if tile is not None:
            scale, offset = tile
            uv = offset + uv * scale
        return uv.astype(np.float32)

    def _extras(self, m, rgb, tangents: bool, colour_float: bool) -> dict:
        """{name: (N, k) array} of the attributes beyond POSITION, NORMAL and TEXCOORD_0."""
        out = {}
        if tangents:
            from ..appearance.textures import vertex_tangents

            out["TANGENT"] = np.asarray(vertex_tangents(m, flip_v=True), np.float32)
        if rgb is not None and colour_float:
            out["COLOR_0"] = _rgba(rgb)
        if self.shader_attributes:
            for name, field in SHADER_ATTRIBUTES.items():
                out[name] = np.asarray(getattr(m, field), np.float32).reshape(-1, 1)
            out[KNOT_ATTRIBUTE] = knot_vertices(m).astype(np.float32).reshape(-1, 1)
        return out

    def primitive(self, m, rgb=None, *, tangents: bool = False, material: int = 0, tile=None,
                  preserve_order: bool = False, colour_float: bool = False) -> dict:
        """One triangle primitive of Section mesh ``m``: POSITION, NORMAL,
        TEXCOORD_0 (in its atlas tile), TANGENT when textured, COLOR_0 when ``rgb``
        is given (quantised, or float with ``colour_float``), the shader
        attributes when asked. ``preserve_order``: keep the vertex order (morph
        targets refer to it; Draco then codes sequentially)."""
        if self.compression == "draco":
            return self._draco_primitive(m, rgb, tangents, material, tile, preserve_order, colour_float)
        b = self.buf
        quantise = self.compression == "meshopt"
        positions = np.asarray(m.vertices, np.float32)
        if quantise and np.abs(m.vertices).max() < _DELTA_RANGE:
            # normalized shorts in metres, no node transform: 1/32767 m (0.03 mm,
            # as fine as Draco's 14 bits of a 1 m log); a log reaching 1 m from
            # its centre keeps float32
            qp = np.round(np.asarray(m.vertices, np.float64) * (32767.0 / _DELTA_RANGE)).astype(np.int16)
            attrs = {"POSITION": b.add(qp, "VEC3", _SHORT, normalized=True, target=_ARRAY_BUFFER,
                                       minmax=True)}
            positions = (qp.astype(np.float64) * (_DELTA_RANGE / 32767.0)).astype(np.float32)
        else:
            attrs = {"POSITION": b.add(positions, "VEC3", _FLOAT, target=_ARRAY_BUFFER, minmax=True)}
        normals = _unit_normals(m.normals, m.section)
        if quantise:  # normalized bytes, padded to 4: under half a degree
            qn = _snorm8(normals)
            attrs["NORMAL"] = b.add(qn, "VEC3", _BYTE, normalized=True, target=_ARRAY_BUFFER)
            # what a loader reads, for morph deltas against it
            self.decoded = {"POSITION": positions, "NORMAL": qn.astype(np.float32) / 127.0}
            if rgb is not None and colour_float:
                self.decoded["COLOR_0"] = _rgba(rgb)
        else:
            attrs["NORMAL"] = b.add(normals, "VEC3", _FLOAT, target=_ARRAY_BUFFER)
        uv = self.uv(m, tile)
        if quantise:  # 1/65535 of the atlas: 0.06 texel at 4096
            attrs["TEXCOORD_0"] = b.add(_unorm16(uv), "VEC2", _USHORT, normalized=True, target=_ARRAY_BUFFER)
            self.quantised = True
        else:
            attrs["TEXCOORD_0"] = b.add(uv, "VEC2", _FLOAT, target=_ARRAY_BUFFER)
        for name, arr in self._extras(m, rgb, tangents, colour_float).items():
            if name == "TANGENT" and quantise:
                attrs[name] = self.tangent(arr)
            else:
                attrs[name] = b.add(arr, _TYPE_OF[arr.shape[1]], _FLOAT, target=_ARRAY_BUFFER)
        if rgb is not None and not colour_float:
            attrs["COLOR_0"] = self.colour(rgb)
        return {"attributes": attrs, "indices": self.indices(m), "material": material, "mode": _TRIANGLES}

    def _draco_primitive(self, m, rgb, tangents, material, tile, preserve_order, colour_float) -> dict:
        from . import gltf_codecs

        # TANGENT outside the bitstream: DracoPy stores generic attributes as
        # unquantised floats, 80 % of the bitstream (15.0 against 3.1 bytes a
        # triangle). It goes beside it as a plain accessor in the decoded vertex
        # order (the extension allows attributes it does not hold), int8 under
        # KHR_mesh_quantization: 4 bytes a vertex.
        extra = self._extras(m, rgb, False, colour_float or rgb is not None)
        tangent = self._extras(m, None, True, False)["TANGENT"] if tangents else None
        origin, extent = self.box
        dm = gltf_codecs.draco_encode(np.asarray(m.vertices, np.float64), np.asarray(m.faces),
                                      _unit_normals(m.normals, m.section), self.uv(m, tile), extra,
                                      origin=origin, extent=extent, preserve_order=preserve_order)
        n = len(dm.attributes["POSITION"])
        self.decoded = dm.attributes
        if preserve_order and (n != len(m.vertices) or not np.array_equal(dm.faces, np.asarray(m.faces))):
            raise WoodgenError(f"Section {m.section}: Draco did not keep the vertex order")
        b = self.buf
        attrs = {"POSITION": b.add_bare(n, "VEC3", _FLOAT, bounds=dm.attributes["POSITION"]),
                 "NORMAL": b.add_bare(n, "VEC3", _FLOAT),
                 "TEXCOORD_0": b.add_bare(n, "VEC2", _FLOAT)}
        for name, arr in extra.items():
            attrs[name] = b.add_bare(n, _TYPE_OF[arr.shape[1]], _FLOAT)
        indices = b.add_bare(dm.faces.size, "SCALAR", _index_type(n))
        view = b.add_raw(dm.data)
        ext = {"bufferView": view, "attributes": {k: int(dm.ids[k]) for k in attrs}}
        if tangent is not None:
            attrs["TANGENT"] = self.tangent(tangent[_decoded_to_source(m, dm, self.uv(m, tile))])
        return {"attributes": attrs, "indices": indices, "material": material, "mode": _TRIANGLES,
                "extensions": {"KHR_draco_mesh_compression": ext}}

    def tangent(self, t: np.ndarray) -> int:
        """TANGENT as normalized signed bytes (KHR_mesh_quantization): xyz to 1/127
        (under half a degree), w exactly +-1."""
        self.quantised = True
        q = np.clip(np.round(np.asarray(t, np.float64) * 127.0), -127, 127).astype(np.int8)
        return self.buf.add(q, "VEC4", _BYTE, normalized=True, target=_ARRAY_BUFFER)


def _snorm8(v: np.ndarray) -> np.ndarray:
    """Components in [-1, 1] as normalized signed bytes (1/127)."""
    return np.clip(np.round(np.asarray(v, np.float64) * 127.0), -127, 127).astype(np.int8)


def _unorm16(x: np.ndarray) -> np.ndarray:
    return np.round(np.clip(np.asarray(x, np.float64), 0.0, 1.0) * 65535.0).astype(np.uint16)


def _decoded_to_source(m, dm, uv) -> np.ndarray:
    """For each vertex of a decoded Draco mesh, the source vertex it came from:
    the nearest in position, normal and UV (Draco renumbers vertices and merges
    those whose every attribute is equal; seams repeat a position with another
    UV or normal, which the weights keep apart: quantisation moves a point by
    under 0.1 mm, a UV by under 1e-4, a normal by under 0.01)."""
    from scipy.spatial import cKDTree

    def key(p, n, t):
        return np.hstack([np.asarray(p, np.float64), 0.01 * np.asarray(n, np.float64),
                          0.1 * np.asarray(t, np.float64)])

    src = key(m.vertices, _unit_normals(m.normals, m.section), uv)
    dec = key(dm.attributes["POSITION"], dm.attributes["NORMAL"], dm.attributes["TEXCOORD_0"])
    return cKDTree(src).query(dec)[1]


_TYPE_OF = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}


def _index_type(vertex_count: int) -> int:
    # 65535 is the primitive-restart value of uint16, so it may not be used as an index.
    return _USHORT if vertex_count < 65535 else _UINT


def _node_extras(m) -> dict:
    out = {"section": int(m.section), "age_years": float(m.time)}
    att = m.meta.get("bark_attached")
    if att is not None and len(att) == len(m.face_label):  # share of the bark's triangles still on the log
        # (stable topology: the rest are sunk); levels of detail carry their source's meta, not theirs
        from ..mesh.labels import BARK

        bark = np.asarray(m.face_label) == BARK
        out["bark_attached"] = round(float(np.asarray(att, bool)[bark].mean()) if bark.any() else 0.0, 6)
    return out


class _Layout(NamedTuple):
    """One layout's part of the document: glTF nodes, meshes, animations, the
    scene's root nodes, extensionsUsed and the ``asset.extras`` mode name."""
    nodes: list
    meshes: list
    animations: list
    scene_nodes: list
    ext_used: list
    mode: str


def build_gltf(result, meshes, spec, section=None, age=None, *, mode: str = "nodes",
               max_sections: int | None = MAX_SECTIONS, seconds_per_section: float | None = None,
               interpolation: str = "STEP", colour_bits: int = 16,
               node_visibility: bool = False, shader_attributes: bool = False,
               look=None, compression: str | None = None,
               image_cache: dict | None = None) -> tuple[dict, bytes]:
    """The glTF JSON document and binary buffer (see the module docstring).

    Parameters are those of :func:`write`; ``image_cache``: a dict that keeps the
    encoded WebP atlases of the texture sets, so the files of the levels of
    detail of one run, which share the look's texture sets, encode them once.
    Returns ``(gltf_json, bin_bytes)``.
    """
    seconds_per_section = _checked_arguments(meshes, spec, mode, interpolation, seconds_per_section)
    compression = spec.gltf_compression if compression is None else compression
    static = section is not None or age is not None
    picked, chosen = _chosen_sections(meshes, section, age, max_sections)
    request = look_request(result, meshes, spec, section, age, mode=mode, max_sections=max_sections)
    if look is None:
        from ..appearance.stage import look as appearance_look

        look = appearance_look(result, meshes, spec, request)
    colours = _vertex_colours(look, picked, chosen)

    w = _Writer(colour_bits, shader_attributes, compression, _quantisation_box(chosen))
    materials, tex_doc, layout_atlas = _material(w.buf, look, request, meshes, image_cache)
    # the atlas tile of each written Section: its own set (nodes layout), else the one set
    tiles = {}
    if layout_atlas is not None:
        only = next(iter(layout_atlas.tiles))
        tiles = {j: layout_atlas.uv_transform(m.section if m.section in layout_atlas.tiles else only,
                                                 v_up=False)
                 for j, m in enumerate(chosen)}
    if static:
        layout = _static_layout(w, chosen[0], colours[0], look.textured, tiles.get(0))
    elif mode == "nodes":
        layout = _nodes_layout(w, chosen, colours, tiles, look.textured, seconds_per_section,
                               node_visibility)
    else:
        layout = _morph_layout(w, chosen, colours, look.textured, seconds_per_section, interpolation,
                               tiles.get(0))
    return _document(w, layout, materials, tex_doc, meshes, spec, chosen, seconds_per_section)


def _quantisation_box(chosen) -> tuple[np.ndarray, float]:
    """(origin, extent): one cube around every written Section, so Draco
    quantises a point that does not move to the same value at every Section."""
    lo = np.min([np.asarray(m.vertices).min(axis=0) for m in chosen], axis=0)
    hi = np.max([np.asarray(m.vertices).max(axis=0) for m in chosen], axis=0)
    extent = float(np.max(hi - lo)) * (1.0 + 1e-6) + 1e-9
    return lo.astype(np.float64), extent


def _checked_arguments(meshes, spec, mode, interpolation, seconds_per_section) -> float:
    """Check :func:`build_gltf`'s arguments; return the seconds a Section (the
    spec's default when None)."""
    if not meshes.meshes:
        raise WoodgenError("the mesh sequence is empty: nothing to export")
    if mode not in MODES:
        raise WoodgenError(f"glTF mode must be one of {', '.join(MODES)}, got '{mode}'")
    if interpolation not in INTERPOLATIONS:
        raise WoodgenError(f"interpolation must be STEP or LINEAR, got '{interpolation}'")
    if seconds_per_section is None:
        seconds_per_section = default_seconds_per_section(spec)
    if isinstance(seconds_per_section, bool) or not (
            isinstance(seconds_per_section, (int, float)) and math.isfinite(seconds_per_section)
            and seconds_per_section > 0):
        raise WoodgenError(f"seconds_per_section must be a positive number, got {seconds_per_section!r}")
    return seconds_per_section


def _chosen_sections(meshes, section, age, max_sections) -> tuple[list, list]:
    """(indices into ``meshes.meshes``, their checked SectionMeshes) of the
    Sections the file holds."""
    picked = _picked(meshes, section, age, max_sections)
    chosen = [meshes.meshes[i] for i in picked]
    for m in chosen:
        _check_mesh(m)
    return picked, chosen


def _vertex_colours(look, picked, chosen) -> list:
    """Each chosen Section's checked vertex colours, or all None when textured."""
    textured = look.textured
    # vertex colour only without textures: glTF multiplies COLOR_0 into the base colour
    colours = [None] * len(chosen) if textured else [look.colours[i] for i in picked]
    for m, c in zip(chosen, [] if textured else colours):
        if not np.all(np.isfinite(c)):
            raise WoodgenError(f"Section {m.section}: non-finite vertex colours (check the mesh's "
                               f"radius_norm, ring_phase, heartwood and crack_section)")
    return colours


def _material(buf: _Buffer, look, request, meshes, image_cache=None):
    """(materials, the images/textures/samplers lists, the atlas layout or None):
    one material, the vertex-colour one or the textured one whose three images
    hold every baked set in its atlas tile (:mod:`woodgen.export.atlas`)."""
    tex_doc = {"images": [], "textures": [], "samplers": []}
    if not look.textured:
        return [{"name": "weathered_wood",
                 "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                          "metallicFactor": 0.0, "roughnessFactor": 0.8}}], tex_doc, None
    # tiles keyed by Section (SectionMesh.section)
    sets = {int(meshes.meshes[i].section): look.textures[(i, size)] for i, size in sorted(request.textures)}
    layout = section_atlas.pack({k: ts.size for k, ts in sets.items()}, max_size=MAX_ATLAS)
    return [_textured_material(buf, tex_doc, layout, sets, image_cache)], tex_doc, layout


def _static_layout(w: _Writer, m, rgb, textured: bool, tile) -> _Layout:
    """One node, one mesh of Section ``m``, no animation."""
    prim = w.primitive(m, rgb, tangents=textured, tile=tile)
    gmeshes = [{"name": f"log_section_{m.section}", "primitives": [prim]}]
    nodes = [{"name": "woodgen_log", "mesh": 0, "extras": _node_extras(m)}]
    return _Layout(nodes, gmeshes, [], [0], [], "static")


def _nodes_layout(w: _Writer, chosen, colours, tiles, textured: bool, seconds_per_section,
                  node_visibility: bool) -> _Layout:
    """A root node with one child node and mesh per Section, switched by scale
    (and optionally KHR_node_visibility)."""
    nodes, gmeshes, animations, ext_used = [], [], [], []
    kids = []
    for j, (m, rgb) in enumerate(zip(chosen, colours)):
        prim = w.primitive(m, rgb, tangents=textured, tile=tiles.get(j))
        gmeshes.append({"name": f"log_section_{m.section}", "primitives": [prim]})
        node = {"name": f"section_{m.section}", "mesh": j, "extras": _node_extras(m)}
        if j > 0:
            node["scale"] = [0.0, 0.0, 0.0]
        if node_visibility:
            node["extensions"] = {"KHR_node_visibility": {"visible": j == 0}}
        kids.append(len(nodes) + 1)
        nodes.append(node)
    nodes.insert(0, {"name": "woodgen_log", "children": kids})
    nodes_anim = _scale_switch(w.buf, _key_times(chosen, seconds_per_section), node_visibility)
    if node_visibility:
        # Optional: viewers that know them hide nodes by flag; all others use the scale.
        ext_used = ["KHR_animation_pointer", "KHR_node_visibility"]
    if nodes_anim is not None:
        animations.append(nodes_anim)
    return _Layout(nodes, gmeshes, animations, [0], ext_used, "nodes")


def _morph_layout(w: _Writer, chosen, colours, textured: bool, seconds_per_section,
                  interpolation: str, tile) -> _Layout:
    """One node, one mesh based on the first Section with a morph target per
    later Section and a one-hot weights animation (stable topology only)."""
    nv, faces0 = len(chosen[0].vertices), np.asarray(chosen[0].faces)
    for m in chosen[1:]:
        if len(m.vertices) != nv or not np.array_equal(np.asarray(m.faces), faces0):
            raise WoodgenError("glTF morph mode needs the stable topology (the same vertices "
                               "and faces at every Section): mesh with topology='stable' "
                               "or use mode='nodes'")
    base = _with_seen_normals(chosen)
    chosen = [base] + list(chosen[1:])
    # Morph mode: COLOR_0 as float so base + delta is the exact colour
    # (quantised bases and deltas would not add up to the quantised colour).
    prim = w.primitive(base, None if textured else colours[0], tangents=textured, tile=tile,
                       preserve_order=True, colour_float=True)
    targets, quantised = _morph_targets(w.buf, chosen, colours, textured, w.decoded,
                                        quantise=w.compression != "none")
    w.quantised |= quantised
    gmesh = {"name": "log", "primitives": [prim]}
    if targets:
        prim["targets"] = targets
        gmesh["weights"] = [0.0] * len(targets)
        gmesh["extras"] = {"targetNames": [f"section_{m.section}" for m in chosen[1:]]}
    nodes = [{"name": "woodgen_log", "mesh": 0,
              "extras": {"sections": [int(m.section) for m in chosen],
                         "ages_years": [float(m.time) for m in chosen]}}]
    animations = []
    if targets:
        animations.append(_weights_anim(w.buf, _key_times(chosen, seconds_per_section),
                                        interpolation))
    return _Layout(nodes, [gmesh], animations, [0], [], "morph")




def _with_seen_normals(chosen):
    """The morph base with the normals of its zero-area faces' vertices (a crack
    not open yet: no normal, its shading never seen) taken from the first
    Section where they have one, so the targets' normal deltas stay small (and
    fit normalized bytes) instead of swinging from the +Y placeholder."""
    import dataclasses

    base = chosen[0]
    n = np.asarray(base.normals, np.float64).copy()
    missing = np.linalg.norm(n, axis=1) < 1e-12
    for m in chosen[1:]:
        if not missing.any():
            break
        nm = np.asarray(m.normals, np.float64)
        found = missing & (np.linalg.norm(nm, axis=1) >= 1e-12)
        n[found] = nm[found]
        missing &= ~found
    if np.array_equal(n, np.asarray(base.normals, np.float64)):
        return base
    return dataclasses.replace(base, normals=n.astype(np.asarray(base.normals).dtype))


def _morph_targets(buf: _Buffer, chosen, colours, textured: bool, decoded=None,
                   quantise: bool = False) -> list:
    """POSITION, NORMAL (and without textures COLOR_0) deltas of each later
    Section against the first (``decoded``: the base as a Draco decoder gives
    it, so base + delta is each Section's position to float32 rounding).
    ``quantise`` (compressed files, KHR_mesh_quantization): position deltas as
    normalized shorts (1/32767 m, 0.03 mm, as fine as Draco's positions) and
    normal deltas as normalized bytes (when every position delta is under 1 m
    and every normal delta component within [-1, 1]; floats otherwise).
    Returns (targets, whether any was quantised)."""
    base = chosen[0]
    if not textured:
        c0 = _rgba(colours[0]) if decoded is None else decoded["COLOR_0"]
    p0 = np.asarray(base.vertices, np.float32) if decoded is None else decoded["POSITION"]
    n0 = _unit_normals(base.normals, base.section) if decoded is None else decoded["NORMAL"]
    targets, quantised = [], False
    for m, rgb in zip(chosen[1:], colours[1:]):
        # Delta against the float32 base, computed in float64: base32 + delta32
        # is then the float32 nearest the builder's position (to rounding).
        dp = (np.asarray(m.vertices, np.float64) - p0.astype(np.float64)).astype(np.float32)
        dn = (_unit_normals(m.normals, m.section).astype(np.float64) - n0).astype(np.float32)
        if quantise and np.abs(dp).max() < _DELTA_RANGE:
            quantised = True
            qp = np.round(dp.astype(np.float64) * (32767.0 / _DELTA_RANGE)).astype(np.int16)
            target = {"POSITION": buf.add(qp, "VEC3", _SHORT, normalized=True, target=_ARRAY_BUFFER,
                                          minmax=True)}
            if np.abs(dn).max() <= 1.0:
                qn = np.round(dn.astype(np.float64) * 127.0).astype(np.int8)
                target["NORMAL"] = buf.add(qn, "VEC3", _BYTE, normalized=True, target=_ARRAY_BUFFER)
            else:  # a normal turning by more than 90 degrees: its delta leaves [-1, 1]
                target["NORMAL"] = buf.add(dn, "VEC3", _FLOAT, target=_ARRAY_BUFFER)
        else:
            target = {
                "POSITION": buf.add(dp, "VEC3", _FLOAT, target=_ARRAY_BUFFER, minmax=True),
                "NORMAL": buf.add(dn, "VEC3", _FLOAT, target=_ARRAY_BUFFER),
            }
        if not textured:
            dc = (_rgba(rgb) - c0).astype(np.float32)
            target["COLOR_0"] = buf.add(dc, "VEC4", _FLOAT, target=_ARRAY_BUFFER)
        targets.append(target)
    return targets, quantised


def _document(w: _Writer, layout: _Layout, materials, tex_doc, meshes, spec, chosen,
              seconds_per_section) -> tuple[dict, bytes]:
    """The glTF JSON document (asset and its extras, scene, the layout, the
    materials and textures, the buffer's accessors and views) and the BIN chunk."""
    from .._version import __version__

    buf = w.buf
    extras = {
        "generator_version": __version__,
        "species": spec.species,
        "seed": int(spec.seed),
        "mode": layout.mode,
        "sections": [int(m.section) for m in chosen],
        "ages": [float(m.time) for m in chosen],
        "seconds_per_section": float(seconds_per_section) if layout.mode != "static" else None,
        "topology": str(meshes.topology),
        "compression": w.compression,
        "spec": spec.to_dict(),
    }
    doc = {
        "asset": {"version": "2.0", "generator": f"woodgen {__version__}", "extras": extras},
        "scene": 0,
        "scenes": [{"name": "woodgen", "nodes": layout.scene_nodes}],
        "nodes": layout.nodes,
        "meshes": layout.meshes,
        "materials": materials,
    }
    for key in ("images", "textures", "samplers"):
        if tex_doc[key]:
            doc[key] = tex_doc[key]
    if layout.animations:
        doc["animations"] = layout.animations
    # Required, not only used: no uncompressed fallback is written (its size is
    # what the compression saves), so a loader without them cannot show the asset.
    required = (["EXT_texture_webp"] if tex_doc["images"] else []) + {
        "draco": ["KHR_draco_mesh_compression"], "meshopt": ["EXT_meshopt_compression"],
        "none": []}[w.compression] + (["KHR_mesh_quantization"] if w.quantised else [])
    if layout.ext_used or required:
        doc["extensionsUsed"] = sorted(set(layout.ext_used) | set(required))
    if required:
        doc["extensionsRequired"] = sorted(required)
    if w.compression == "meshopt":
        blob, buffers = buf.meshopt()
    else:
        blob = buf.blob()
        buffers = [{"byteLength": len(blob)}]
    doc["accessors"] = buf.accessors
    doc["bufferViews"] = buf.views
    doc["buffers"] = buffers
    return doc, blob


def _textured_material(buf: _Buffer, tex_doc: dict, layout, sets: dict, image_cache=None) -> dict:
    """The one metallic-roughness material: base colour (sRGB), metallic-roughness
    (G roughness, B metallic 0) and normal map, each one WebP atlas
    (EXT_texture_webp) of every set in ``sets`` ({tile key: TextureSet}).
    ``image_cache`` (a dict, or None): the encoded atlases, keyed by the sets
    (their identity: the caller holds them for the cache's life), taken from it
    when there and put in it otherwise."""
    from concurrent.futures import ThreadPoolExecutor

    from . import gltf_codecs

    # linear mipmapped filtering, clamped (the atlas keeps a gutter round each tile)
    tex_doc["samplers"].append({"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071})
    names = ("base_color", "metallic_roughness", "normal")
    key = (tuple(sorted((k, id(ts)) for k, ts in sets.items())), tuple(sorted(layout.tiles.items())))
    data = None if image_cache is None else image_cache.get(key)
    if data is None:
        maps = {k: texturing.gltf_maps(ts) for k, ts in sets.items()}
        atlases = {name: section_atlas.compose(layout, {k: m[name] for k, m in maps.items()},
                                               ATLAS_FILL[name]) for name in names}
        with ThreadPoolExecutor(len(names)) as pool:  # libwebp releases the GIL
            data = dict(zip(names, pool.map(
                lambda n: gltf_codecs.webp_bytes(atlases[n], gltf_codecs.WEBP_QUALITY[n]), names)))
        if image_cache is not None:
            image_cache[key] = data
    index = {}
    for name in names:
        view = buf.add_image(data[name])
        tex_doc["images"].append({"bufferView": view, "mimeType": "image/webp", "name": f"atlas_{name}"})
        tex_doc["textures"].append({"sampler": 0, "extensions": {
            "EXT_texture_webp": {"source": len(tex_doc["images"]) - 1}}})
        index[name] = len(tex_doc["textures"]) - 1
    return {
        "name": "weathered_wood",
        "pbrMetallicRoughness": {"baseColorTexture": {"index": index["base_color"]},
                                 "metallicRoughnessTexture": {"index": index["metallic_roughness"]},
                                 # metallic 0 by the factor: lossy WebP leaves a few
                                 # levels in B where the map holds 0
                                 "metallicFactor": 0.0, "roughnessFactor": 1.0},
        "normalTexture": {"index": index["normal"]},
        # each Section's tile: [column, row (from the top), edge], texels
        "extras": {"atlas": {"width": layout.width, "height": layout.height,
                             "tiles": {str(k): list(t) for k, t in layout.tiles.items()}}},
    }


def _rgba(rgb: np.ndarray) -> np.ndarray:
    rgb = np.clip(np.asarray(rgb, np.float32), 0.0, 1.0)
    return np.concatenate([rgb, np.ones((len(rgb), 1), np.float32)], axis=1)


def default_seconds_per_section(spec) -> float:
    """Playback seconds a Section: ``spec.frames_per_section`` frames at 24 fps."""
    from ..spec import FRAMES_PER_SECOND

    return float(spec.frames_per_section) / FRAMES_PER_SECOND


def _key_times(chosen, dt: float) -> list[float]:
    """Animation time of each written Section: its Section index times ``dt``."""
    return [float(np.float32(int(m.section) * dt)) for m in chosen]


def _scale_switch(buf: _Buffer, times: list, visibility: bool = False) -> dict | None:
    """STEP scale animation: child node j+1 (written Section j) has scale 1
    during [times[j], times[j+1]).

    Each node's sampler holds only the keys where its scale changes (at most 3),
    so the animation grows linearly with the Section count. STEP holds the first
    key's value before it and the last key's after it. ``visibility`` adds, with
    the same keys, KHR_animation_pointer channels driving each node's
    KHR_node_visibility ``visible`` flag (unsigned byte 0/1 outputs, STEP).
    """
    n = len(times)
    if n < 2:
        return None
    samplers, channels, vis_samplers, vis_channels = [], [], [], []
    for j in range(n):
        keys, vals = [], []
        if j > 0 and times[j] > 0.0:
            keys.append(0.0)
            vals.append(0.0)
        keys.append(times[j])
        vals.append(1.0)
        if j < n - 1:
            keys.append(times[j + 1])
            vals.append(0.0)
        inp = buf.add(np.array(keys, np.float32), "SCALAR", _FLOAT, minmax=True)
        out = buf.add(np.repeat(np.array(vals, np.float32)[:, None], 3, axis=1), "VEC3", _FLOAT)
        samplers.append({"input": inp, "output": out, "interpolation": "STEP"})
        channels.append({"sampler": j, "target": {"node": j + 1, "path": "scale"}})
        if visibility:
            vout = buf.add(np.array(vals, np.uint8), "SCALAR", _UBYTE)
            vis_samplers.append({"input": inp, "output": vout, "interpolation": "STEP"})
            pointer = f"/nodes/{j + 1}/extensions/KHR_node_visibility/visible"
            vis_channels.append({"sampler": n + j, "target": {
                "path": "pointer", "extensions": {"KHR_animation_pointer": {"pointer": pointer}}}})
    return {"name": "ageing", "samplers": samplers + vis_samplers, "channels": channels + vis_channels}


def _weights_anim(buf: _Buffer, times: list, interpolation: str) -> dict:
    """One-hot morph weights: at key j (times[j]) target j-1 has weight 1, others 0."""
    n = len(times)
    keys = np.array(times, dtype=np.float32)
    w = np.zeros((n, n - 1), np.float32)
    for j in range(1, n):
        w[j, j - 1] = 1.0
    inp = buf.add(keys, "SCALAR", _FLOAT, minmax=True)
    out = buf.add(w.reshape(-1), "SCALAR", _FLOAT)
    return {"name": "ageing",
            "samplers": [{"input": inp, "output": out, "interpolation": interpolation}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}


def glb_bytes(doc: dict, blob: bytes) -> bytes:
    """Assemble a GLB: 12-byte header, JSON chunk (space-padded), BIN chunk (zero-padded)."""
    js = json.dumps(doc, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode("ascii")
    js += b" " * ((-len(js)) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    if total > GLB_MAX_BYTES:
        raise WoodgenError(f"the GLB would be {total / 1e9:.2f} GB, over glTF's "
                           f"{GLB_MAX_BYTES / 1e9:.1f} GB limit: write fewer Sections "
                           f"(max_sections) or a coarser mesh")
    return b"".join([
        struct.pack("<4sII", b"glTF", 2, total),
        struct.pack("<I4s", len(js), b"JSON"), js,
        struct.pack("<I4s", len(blob), b"BIN\0"), blob,
    ])


def _picked(meshes, section, age, max_sections) -> list:
    """Indices into ``meshes.meshes`` of the Sections a file holds."""
    if section is not None or age is not None:
        return [pick_section(meshes, section, age)]
    return subsample(len(meshes.meshes), max_sections)


def look_request(result, meshes, spec, section=None, age=None, *, mode: str | None = None,
                 max_sections: int | None = MAX_SECTIONS):
    """What this file needs of the appearance stage (module docstring,
    "Textures"): with textures, one set (static and morph layouts) or one per
    written Section (nodes layout); without, the vertex colours (COLOR_0).
    ``mode``: the animated layout, by default the spec's ``gltf_mode``."""
    from ..appearance.stage import LookRequest
    from ..appearance.textures import can_bake

    mode = spec.gltf_mode if mode is None else mode
    picked = _picked(meshes, section, age, max_sections)
    if not can_bake(meshes, result):
        return LookRequest(colours=frozenset(picked))
    full = int(spec.texture_size)
    if section is not None or age is not None:
        plan = {picked[0]: full}
    elif mode == "morph":
        plan = {picked[-1]: full}
    else:
        plan = texturing.texture_plan(len(meshes.meshes), picked, spec, static=False,
                                      fraction=texturing.GLB_ANIMATION_FRACTION)
    # baked at the sizes their atlas tiles have (no resampling at export)
    # (the last Section keeps its size longest: earlier ones are halved first)
    fitted = section_atlas.fit_sizes(plan, keep=(max(plan),), max_size=MAX_ATLAS)
    return LookRequest(textures=frozenset(fitted.items()))


def write(meshes, spec, path, *, result, look=None, section=None, age=None,
          mode: str | None = None, max_sections: int | None = MAX_SECTIONS,
          seconds_per_section: float | None = None, interpolation: str = "STEP",
          colour_bits: int = 16, node_visibility: bool = False,
          shader_attributes: bool = False, compression: str | None = None,
          image_cache: dict | None = None) -> list[Path]:
    """Write a binary glTF 2.0 file of the log (see the module docstring).

    The arguments up to ``age`` are every format's (:mod:`woodgen.export`); the
    keyword options after them are glTF's own, with defaults for the pipeline.

    Parameters
    ----------
    meshes : MeshSequence
        The mesh builder's output; ``mode="morph"`` needs the stable topology.
    spec : Spec
        Species (colour), seed and the resolved spec for ``asset.extras``.
    path : str or Path
        Output ``.glb`` path, written atomically.
    result : SimulationResult
        Supplies the Sections' times (years) for crack exposure (``states[k].time``).
    look : :class:`~woodgen.appearance.Look`, optional
        The appearance stage's output holding at least :func:`look_request`'s
        sets and colours (the pipeline passes it; computed here when None).
    section : int, optional
        Write one static asset of this Section (its ``SectionMesh.section``).
    age : float, optional
        Write one static asset of the Section nearest this age, years.
    mode : {'nodes', 'morph'}, optional
        Animated layout when neither ``section`` nor ``age`` is given; by
        default the spec's ``gltf_mode``.
    max_sections : int or None
        Cap on the Sections of an animated file (evenly spaced, first and last
        kept); None writes all.
    seconds_per_section : float, optional
        Animation seconds per Section (Section k starts at k times this); by
        default ``spec.frames_per_section / 24``, the USD asset's timing.
    interpolation : {'STEP', 'LINEAR'}
        Morph-weight interpolation (mode 'morph' only; scale switching is always STEP).
    colour_bits : {16, 8}
        COLOR_0 precision in the static and 'nodes' layouts (morph mode uses float).
    node_visibility : bool
        Mode 'nodes': also write the optional KHR_node_visibility flags, switched by
        KHR_animation_pointer channels alongside the scale switch.
    shader_attributes : bool
        Also write the per-vertex float attributes of :data:`SHADER_ATTRIBUTES`
        (surface label 0 side / 1 end grain / 2 crack, normalised radius, ring
        phase, heartwood, crack opening Section or -1) and ``_KNOT``
        (:data:`KNOT_ATTRIBUTE`) for custom shaders.
    compression : {'draco', 'meshopt', 'none'}, optional
        Geometry compression (module docstring, "Compression"); by default the
        spec's ``gltf_compression``.
    image_cache : dict, optional
        Encoded WebP atlases kept between calls (:func:`build_gltf`); the levels of
        detail written here share one, so each atlas is encoded once per run and
        every level file holds the same image bytes.

    Returns ``[path]``, then the levels of detail (``spec.lods`` > 1, module
    docstring, "Levels of detail"). Raises :class:`WoodgenError` for bad parameters or an
    unwritable path.
    """
    mode = spec.gltf_mode if mode is None else mode
    if image_cache is None and int(spec.lods) > 1:
        image_cache = {}
    doc, blob = build_gltf(result, meshes, spec, section, age, mode=mode, max_sections=max_sections,
                           seconds_per_section=seconds_per_section, interpolation=interpolation,
                           colour_bits=colour_bits, node_visibility=node_visibility,
                           shader_attributes=shader_attributes, look=look, compression=compression,
                           image_cache=image_cache)
    data = glb_bytes(doc, blob)
    with atomic_write(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
    written = [Path(path)]
    if int(spec.lods) > 1:  # levels of detail: <stem>_lod<k>.glb beside it (module docstring)
        from ..mesh.lod import default_ratios, lods_for

        one = spec.replace(lods=1)
        for k, seq in enumerate(lods_for(meshes, default_ratios(int(spec.lods)))[1:], 1):
            written += write(seq, one, lod_path(path, k), result=result,
                             look=None if look is None else look.for_level(seq), section=section, age=age,
                             mode=mode, max_sections=max_sections, seconds_per_section=seconds_per_section,
                             interpolation=interpolation, colour_bits=colour_bits,
                             node_visibility=node_visibility, shader_attributes=shader_attributes,
                             compression=compression, image_cache=image_cache)
    return written
