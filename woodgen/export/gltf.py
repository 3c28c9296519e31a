"""Binary glTF 2.0 (.glb) export for game engines and web viewers.

What is written
---------------
Metres, +Y up (glTF's fixed frame; the spec's ``up_axis``/``meters_per_unit``
apply to USD only), one PBR metallic-roughness material ``weathered_wood``
(metallic 0, roughness 0.8, baseColorFactor white so the vertex colour is the
colour), and per vertex: POSITION (float32), NORMAL (float32, unit), TEXCOORD_0
(float32) and COLOR_0 (linear RGBA, normalized unsigned short by default, alpha
1) from :func:`woodgen.appearance.colour.vertex_colours`, the one shared colour model
(the USD exporter uses the same). Triangles are indexed (uint16 below 65,535
vertices, else uint32). ``asset.extras`` holds ``species``, ``seed``, ``ages``
(years of each written Section), ``sections`` (their indices), ``mode``,
``seconds_per_section``, ``generator_version`` and ``spec`` (the resolved spec,
``Spec.to_dict()``). Each Section's node carries ``extras.section`` and
``extras.age_years``.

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
    own mesh (POSITION, NORMAL, COLOR_0 of that Section; indices and TEXCOORD_0
    are written once and shared when identical, as in the stable topology). One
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
    Section (32 bytes a vertex a Section with 16-bit colour).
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
    (float32 deltas).

Shader attributes
-----------------
``shader_attributes=True`` adds application-specific float attributes
``_LABEL`` (0 side, 1 end grain, 2 crack), ``_RADIUS_NORM``, ``_RING_PHASE``,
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

Validation: every layout passes the Khronos glTF-Validator with zero errors and
zero warnings (its infos: TEXCOORD_0 is "unused" because the material has no
texture; it is there for engine-side wood shaders).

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
from . import texturing

#: Default cap on the Sections an animated file holds (see "Size limits").
MAX_SECTIONS = 64
MODES = ("nodes", "morph")
#: Optional per-vertex attributes for engine-side wood shaders -> SectionMesh field.
SHADER_ATTRIBUTES = {"_LABEL": "vertex_label", "_RADIUS_NORM": "radius_norm",
                     "_RING_PHASE": "ring_phase", "_HEARTWOOD": "heartwood",
                     "_CRACK_SECTION": "crack_section"}
#: GLB lengths are uint32; many loaders (ArrayBuffer, Unity) also stop at 2 GiB.
GLB_MAX_BYTES = 2**31 - 1
INTERPOLATIONS = ("STEP", "LINEAR")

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

    def add(self, data: np.ndarray, type_: str, component: int, *, normalized: bool = False,
            target: int | None = None, minmax: bool = False) -> int:
        """Append an accessor for ``data`` (count, n) or (count,); return its index."""
        arr = np.ascontiguousarray(data, dtype=_DTYPE[component])
        n = _COMPONENTS[type_]
        arr = arr.reshape(-1, n) if n > 1 else arr.reshape(-1)
        raw = arr.tobytes()
        key = (hashlib.sha256(raw).digest(), type_, component, normalized, target, minmax)
        if key in self._seen:
            return self._seen[key]
        view = self._view(raw, target)
        acc = {"bufferView": view, "componentType": component,
               "count": int(arr.shape[0]), "type": type_}
        if normalized:
            acc["normalized"] = True
        if minmax:
            a2 = arr.reshape(arr.shape[0], -1)
            conv = float if component == _FLOAT else int
            acc["min"] = [conv(v) for v in a2.min(axis=0)]
            acc["max"] = [conv(v) for v in a2.max(axis=0)]
        self.accessors.append(acc)
        self._seen[key] = len(self.accessors) - 1
        return self._seen[key]

    def add_image(self, data: bytes) -> int:
        """Append an image's bytes as a bufferView (no accessor); return its index."""
        key = (hashlib.sha256(data).digest(), "image")
        if key not in self._seen:
            self._seen[key] = self._view(data, None)
        return self._seen[key]

    def _view(self, raw: bytes, target) -> int:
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
        return len(self.views) - 1

    def blob(self) -> bytes:
        out = b"".join(self.parts)
        return out + b"\0" * ((-len(out)) % 4)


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


class _Writer:
    def __init__(self, colour_bits: int, shader_attributes: bool = False):
        if colour_bits not in (8, 16):
            raise WoodgenError(f"colour_bits must be 8 or 16, got {colour_bits}")
        self.colour_bits = colour_bits
        self.shader_attributes = bool(shader_attributes)
        self.buf = _Buffer()

    def indices(self, m) -> int:
        faces = np.asarray(m.faces).reshape(-1)
        # 65535 is the primitive-restart value of uint16, so it may not be used as an index.
        comp = _USHORT if len(m.vertices) < 65535 else _UINT
        return self.buf.add(faces, "SCALAR", comp, target=_ELEMENT_ARRAY_BUFFER)

    def colour(self, rgb: np.ndarray) -> int:
        rgba = np.concatenate([np.clip(rgb, 0.0, 1.0), np.ones((len(rgb), 1))], axis=1)
        if self.colour_bits == 16:
            q = np.round(rgba * 65535.0).astype(np.uint16)
            return self.buf.add(q, "VEC4", _USHORT, normalized=True, target=_ARRAY_BUFFER)
        q = np.round(rgba * 255.0).astype(np.uint8)
        return self.buf.add(q, "VEC4", _UBYTE, normalized=True, target=_ARRAY_BUFFER)

    def attributes(self, m, rgb=None, tangents: bool = False) -> dict:
        """POSITION, NORMAL, TEXCOORD_0 (v flipped: glTF's images start at the top
        row, as woodgen's do), TANGENT when textured, and (when ``rgb`` is given)
        quantised COLOR_0."""
        b = self.buf
        uv = np.asarray(m.uv, np.float64).copy()
        uv[:, 1] = 1.0 - uv[:, 1]
        out = {
            "POSITION": b.add(np.asarray(m.vertices, np.float32), "VEC3", _FLOAT,
                              target=_ARRAY_BUFFER, minmax=True),
            "NORMAL": b.add(_unit_normals(m.normals, m.section), "VEC3", _FLOAT, target=_ARRAY_BUFFER),
            "TEXCOORD_0": b.add(uv.astype(np.float32), "VEC2", _FLOAT, target=_ARRAY_BUFFER),
        }
        if tangents:
            from ..appearance.textures import vertex_tangents

            out["TANGENT"] = b.add(vertex_tangents(m, flip_v=True), "VEC4", _FLOAT, target=_ARRAY_BUFFER)
        if rgb is not None:
            out["COLOR_0"] = self.colour(rgb)
        if self.shader_attributes:
            # Application-specific attributes (glTF: names start with "_"), float so
            # every element is 4-byte aligned; shared between Sections when equal.
            for name, field in SHADER_ATTRIBUTES.items():
                out[name] = b.add(np.asarray(getattr(m, field), np.float32), "SCALAR", _FLOAT,
                                  target=_ARRAY_BUFFER)
        return out


def _node_extras(m) -> dict:
    return {"section": int(m.section), "age_years": float(m.time)}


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
               look=None) -> tuple[dict, bytes]:
    """The glTF JSON document and binary buffer (see the module docstring).

    Parameters are those of :func:`write`. Returns ``(gltf_json, bin_bytes)``.
    """
    seconds_per_section = _checked_arguments(meshes, spec, mode, interpolation, seconds_per_section)
    static = section is not None or age is not None
    picked, chosen = _chosen_sections(meshes, section, age, max_sections)
    request = look_request(result, meshes, spec, section, age, mode=mode, max_sections=max_sections)
    if look is None:
        from ..appearance.stage import look as appearance_look

        look = appearance_look(result, meshes, spec, request)
    colours = _vertex_colours(look, picked, chosen)

    w = _Writer(colour_bits, shader_attributes)
    materials, tex_doc, mat_of = _materials(w.buf, look, request, meshes, chosen,
                                            per_section=not static and mode == "nodes")
    if static:
        layout = _static_layout(w, chosen[0], colours[0], look.textured)
    elif mode == "nodes":
        layout = _nodes_layout(w, chosen, colours, mat_of, look.textured, seconds_per_section,
                               node_visibility)
    else:
        layout = _morph_layout(w, chosen, colours, look.textured, seconds_per_section, interpolation)
    return _document(w.buf, layout, materials, tex_doc, meshes, spec, chosen, seconds_per_section)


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


def _materials(buf: _Buffer, look, request, meshes, chosen, *, per_section: bool):
    """(materials, the images/textures/samplers lists, {index into chosen:
    material index}): the vertex-colour material, or one textured material per
    baked set (``per_section``: the nodes layout, one set per written Section)."""
    materials = [{
        "name": "weathered_wood",
        "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                 "metallicFactor": 0.0, "roughnessFactor": 0.8},
    }]
    tex_doc = {"images": [], "textures": [], "samplers": []}
    mat_of = {}  # index into chosen -> material index
    if look.textured:
        # the textures of each written Section (module docstring, "Textures"):
        # static and morph layouts one set, the nodes layout one per Section node
        sets = {k: look.textures[k] for k in sorted(request.textures)}
        materials = [_textured_material(buf, tex_doc, ts, meshes.meshes[i].section)
                     for (i, _), ts in sorted(sets.items())]
        if per_section:  # one set per written Section, in order
            mat_of = {j: j for j in range(len(chosen))}
    return materials, tex_doc, mat_of


def _static_layout(w: _Writer, m, rgb, textured: bool) -> _Layout:
    """One node, one mesh of Section ``m``, no animation."""
    prim = {"attributes": w.attributes(m, rgb, tangents=textured), "indices": w.indices(m),
            "material": 0, "mode": _TRIANGLES}
    gmeshes = [{"name": f"log_section_{m.section}", "primitives": [prim]}]
    nodes = [{"name": "woodgen_log", "mesh": 0, "extras": _node_extras(m)}]
    return _Layout(nodes, gmeshes, [], [0], [], "static")


def _nodes_layout(w: _Writer, chosen, colours, mat_of, textured: bool, seconds_per_section,
                  node_visibility: bool) -> _Layout:
    """A root node with one child node and mesh per Section, switched by scale
    (and optionally KHR_node_visibility)."""
    nodes, gmeshes, animations, ext_used = [], [], [], []
    kids = []
    for j, (m, rgb) in enumerate(zip(chosen, colours)):
        prim = {"attributes": w.attributes(m, rgb, tangents=textured), "indices": w.indices(m),
                "material": mat_of.get(j, 0), "mode": _TRIANGLES}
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
                  interpolation: str) -> _Layout:
    """One node, one mesh based on the first Section with a morph target per
    later Section and a one-hot weights animation (stable topology only)."""
    nv, faces0 = len(chosen[0].vertices), np.asarray(chosen[0].faces)
    for m in chosen[1:]:
        if len(m.vertices) != nv or not np.array_equal(np.asarray(m.faces), faces0):
            raise WoodgenError("glTF morph mode needs the stable topology (the same vertices "
                               "and faces at every Section): mesh with topology='stable' "
                               "or use mode='nodes'")
    base = chosen[0]
    attrs = w.attributes(base, tangents=textured)
    # Morph mode: COLOR_0 as float so base + delta is the exact colour
    # (quantised bases and deltas would not add up to the quantised colour).
    if not textured:
        attrs["COLOR_0"] = w.buf.add(_rgba(colours[0]), "VEC4", _FLOAT, target=_ARRAY_BUFFER)
    targets = _morph_targets(w.buf, chosen, colours, textured)
    prim = {"attributes": attrs, "indices": w.indices(base), "material": 0, "mode": _TRIANGLES}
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


def _morph_targets(buf: _Buffer, chosen, colours, textured: bool) -> list:
    """POSITION, NORMAL (and without textures COLOR_0) deltas of each later
    Section against the first."""
    base = chosen[0]
    if not textured:
        c0 = _rgba(colours[0])
    p0 = np.asarray(base.vertices, np.float32)
    n0 = _unit_normals(base.normals, base.section)
    targets = []
    for m, rgb in zip(chosen[1:], colours[1:]):
        # Delta against the float32 base, computed in float64: base32 + delta32
        # is then the float32 nearest the builder's position (to rounding).
        dp = (np.asarray(m.vertices, np.float64) - p0.astype(np.float64)).astype(np.float32)
        dn = (_unit_normals(m.normals, m.section).astype(np.float64) - n0).astype(np.float32)
        target = {
            "POSITION": buf.add(dp, "VEC3", _FLOAT, target=_ARRAY_BUFFER, minmax=True),
            "NORMAL": buf.add(dn, "VEC3", _FLOAT, target=_ARRAY_BUFFER),
        }
        if not textured:
            dc = (_rgba(rgb) - c0).astype(np.float32)
            target["COLOR_0"] = buf.add(dc, "VEC4", _FLOAT, target=_ARRAY_BUFFER)
        targets.append(target)
    return targets


def _document(buf: _Buffer, layout: _Layout, materials, tex_doc, meshes, spec, chosen,
              seconds_per_section) -> tuple[dict, bytes]:
    """The glTF JSON document (asset and its extras, scene, the layout, the
    materials and textures, the buffer's accessors and views) and the BIN chunk."""
    from .._version import __version__

    extras = {
        "generator_version": __version__,
        "species": spec.species,
        "seed": int(spec.seed),
        "mode": layout.mode,
        "sections": [int(m.section) for m in chosen],
        "ages": [float(m.time) for m in chosen],
        "seconds_per_section": float(seconds_per_section) if layout.mode != "static" else None,
        "topology": str(meshes.topology),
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
    if layout.ext_used:
        doc["extensionsUsed"] = layout.ext_used
    blob = buf.blob()
    doc["accessors"] = buf.accessors
    doc["bufferViews"] = buf.views
    doc["buffers"] = [{"byteLength": len(blob)}]
    return doc, blob


def _textured_material(buf: _Buffer, tex_doc: dict, ts, section: int) -> dict:
    """A metallic-roughness material of one baked texture set: base colour
    (sRGB), metallic-roughness (G roughness, B metallic 0) and normal map."""
    if not tex_doc["samplers"]:
        # linear mipmapped filtering, clamped (the atlas has padded islands)
        tex_doc["samplers"].append({"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071})
    index = {}
    for name, data in texturing.gltf_images(ts).items():
        view = buf.add_image(data)
        tex_doc["images"].append({"bufferView": view, "mimeType": "image/png",
                                  "name": f"section_{section}_{name}"})
        tex_doc["textures"].append({"sampler": 0, "source": len(tex_doc["images"]) - 1})
        index[name] = len(tex_doc["textures"]) - 1
    return {
        "name": f"weathered_wood_section_{section}",
        "pbrMetallicRoughness": {"baseColorTexture": {"index": index["base_color"]},
                                 "metallicRoughnessTexture": {"index": index["metallic_roughness"]},
                                 "metallicFactor": 1.0, "roughnessFactor": 1.0},
        "normalTexture": {"index": index["normal"]},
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
    return LookRequest(textures=frozenset(plan.items()))


def write(meshes, spec, path, *, result, look=None, section=None, age=None,
          mode: str | None = None, max_sections: int | None = MAX_SECTIONS,
          seconds_per_section: float | None = None, interpolation: str = "STEP",
          colour_bits: int = 16, node_visibility: bool = False,
          shader_attributes: bool = False) -> list[Path]:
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
        phase, heartwood, crack opening Section or -1) for custom shaders.

    Returns ``[path]``, then the levels of detail (``spec.lods`` > 1,
    :mod:`woodgen.export.lod_gltf`). Raises :class:`WoodgenError` for bad parameters or an
    unwritable path.
    """
    mode = spec.gltf_mode if mode is None else mode
    doc, blob = build_gltf(result, meshes, spec, section, age, mode=mode, max_sections=max_sections,
                           seconds_per_section=seconds_per_section, interpolation=interpolation,
                           colour_bits=colour_bits, node_visibility=node_visibility,
                           shader_attributes=shader_attributes, look=look)
    data = glb_bytes(doc, blob)
    with atomic_write(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
    # levels of detail (spec.lods > 1): <stem>_lod<k>.glb beside it
    from .lod_gltf import write_levels

    return [Path(path)] + write_levels(write, meshes, spec, path, result=result, look=look, section=section,
                                       age=age, mode=mode, max_sections=max_sections,
                                       seconds_per_section=seconds_per_section, interpolation=interpolation,
                                       colour_bits=colour_bits, node_visibility=node_visibility,
                                       shader_attributes=shader_attributes)
