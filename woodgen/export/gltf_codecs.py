"""Encoders for the GLB's compressed images and geometry, all in-process
(``pip install .`` only: no node, no command-line tools).

* **WebP images** (``EXT_texture_webp``) through Pillow's libwebp. Chosen over
  KTX2/Basis Universal (``KHR_texture_basisu``): no KTX encoder installs from
  PyPI here (no ``toktx`` binary; the ``pyktx`` binding does not build), and
  Blender 5.0's importer, three.js, Babylon.js, Godot 4 and glTFast read WebP.
  WebP is a transmission format (the GPU gets RGBA8 after decoding), not a GPU
  block format: it cuts the file, not the video memory.
* **Draco geometry** (``KHR_draco_mesh_compression``) through DracoPy
  (Google's Draco library): positions, normals, texture coordinates, tangents and
  colours quantised (:data:`DRACO_BITS`), connectivity by Edgebreaker (the
  vertex order changes; the glTF accessors describe the decoded mesh, as the
  extension asks) or, for morph targets that must keep the vertex order, the
  sequential coder.
* **meshopt buffers** (``EXT_meshopt_compression``) through the meshoptimizer
  binding: its vertex codec (version 0, the only one the extension allows) on
  every vertex attribute view and its index codec (TRIANGLES mode) on the
  indices. Lossless on the bytes it is given.

Every encoder is deterministic: the same arrays give the same bytes.
"""

from __future__ import annotations

import io

import numpy as np

from ..errors import WoodgenError

#: WebP quality (lossy) of each map. Normal maps a little higher: their errors
#: show as shading, not as colour.
WEBP_QUALITY = {"base_color": 88, "metallic_roughness": 85, "normal": 92}
#: libwebp effort (0 fast .. 6 smallest).
WEBP_METHOD = 4
#: Draco quantisation bits per attribute (positions over the whole file's
#: bounding cube: 14 bits of a 1 m log is 0.06 mm).
DRACO_BITS = {"POSITION": 14, "NORMAL": 10, "TEXCOORD_0": 14}
#: Draco effort (0 fast .. 10 smallest): 7, as Draco's own glTF tools default.
DRACO_LEVEL = 7


def webp_bytes(img: np.ndarray, quality: int) -> bytes:
    """Lossy WebP of an (H, W, 3) uint8 image (no metadata, no alpha)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(img, np.uint8), "RGB").save(
        buf, "WEBP", quality=int(quality), method=WEBP_METHOD, exact=False)
    return buf.getvalue()


def webp_decode(data: bytes) -> np.ndarray:
    """(H, W, 3) uint8 pixels of a WebP image."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def _draco():
    try:
        import DracoPy
    except ImportError:  # a broken install: DracoPy is a dependency
        raise WoodgenError("glTF Draco compression needs DracoPy (pip install DracoPy), "
                           "or use --gltf-compression none") from None
    return DracoPy


class DracoMesh:
    """One Draco-encoded primitive: ``data`` (the bitstream), ``ids`` ({glTF
    attribute: Draco unique id}) and the decoded mesh the accessors describe:
    ``faces`` (T, 3) and ``attributes`` ({glTF attribute: (N, k) float32})."""

    def __init__(self, data: bytes, ids: dict, faces: np.ndarray, attributes: dict):
        self.data, self.ids, self.faces, self.attributes = data, ids, faces, attributes


#: Draco attribute types (draco::GeometryAttribute::Type) of the glTF semantics.
_DRACO_TYPE = {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 3}


def draco_encode(positions, faces, normals, uv, extra: dict, *, origin, extent: float,
                 preserve_order: bool = False) -> DracoMesh:
    """Draco-encode one triangle primitive.

    Parameters
    ----------
    positions : (N, 3) float, metres; faces : (T, 3) int; normals : (N, 3)
    unit vectors; uv : (N, 2) float (glTF convention) or None.
    extra : {glTF attribute name: (N, k) float32} stored as Draco generic
        attributes (TANGENT, COLOR_0, application attributes), unquantised.
    origin : (3,) and extent : the quantisation cube of the positions (the same
        for every Section of a file, so points that do not move decode the same).
    preserve_order : keep the vertex and face order (morph targets refer to it).

    Returns a :class:`DracoMesh`, decoded again here so the accessors describe
    exactly what a loader gets.
    """
    DracoPy = _draco()
    names = list(extra)
    generic = {i: np.ascontiguousarray(extra[n], np.float32) for i, n in enumerate(names)}
    kwargs = dict(quantization_bits=DRACO_BITS["POSITION"], compression_level=DRACO_LEVEL,
                  quantization_range=float(extent),
                  quantization_origin=np.asarray(origin, np.float32),
                  preserve_order=bool(preserve_order),
                  normals=np.ascontiguousarray(normals, np.float64),
                  normal_quantization_bits=DRACO_BITS["NORMAL"],
                  generic_attributes=generic or None)
    if uv is not None:
        kwargs.update(tex_coord=np.ascontiguousarray(uv, np.float64),
                      tex_coord_quantization_bits=DRACO_BITS["TEXCOORD_0"])
    data = bytes(DracoPy.encode(np.ascontiguousarray(positions, np.float64),
                                np.ascontiguousarray(faces, np.uint32), **kwargs))
    mesh = DracoPy.decode(data)
    ids, attributes = {}, {}
    for att in mesh.attributes:
        t, uid = int(att["attribute_type"]), int(att["unique_id"])
        if t == 4:  # generic: our own ids 0..k-1, in the order of ``extra``
            name = names[uid]
        else:
            name = next(n for n, code in _DRACO_TYPE.items() if code == t)
        ids[name] = uid
        attributes[name] = np.asarray(att["data"], np.float32).reshape(len(att["data"]), -1)
    expected = {"POSITION", "NORMAL", *names} | ({"TEXCOORD_0"} if uv is not None else set())
    if set(ids) != expected:
        raise WoodgenError(f"Draco round trip lost attributes: {sorted(expected - set(ids))}")
    return DracoMesh(data, ids, np.asarray(mesh.faces, np.int64).reshape(-1, 3), attributes)


def check_codec(compression: str) -> None:
    """Load the library a GLB's ``compression`` needs ('draco': DracoPy,
    'meshopt': meshoptimizer); :class:`WoodgenError` in one line when it is missing."""
    if compression == "draco":
        _draco()
    elif compression == "meshopt":
        _meshopt()


def _meshopt():
    try:
        import meshoptimizer
    except ImportError:
        raise WoodgenError("glTF meshopt compression needs meshoptimizer (pip install "
                           "meshoptimizer), or use --gltf-compression draco|none") from None
    return meshoptimizer


def meshopt_vertices(raw: bytes, stride: int) -> bytes:
    """meshopt vertex codec (bitstream version 0) of ``raw``, elements of ``stride`` bytes."""
    m = _meshopt()
    if stride % 4 or not 4 <= stride <= 256 or len(raw) % stride:
        raise WoodgenError(f"meshopt: vertex stride {stride} must be 4..256, a multiple of 4")
    m.encode_vertex_version(0)
    arr = np.frombuffer(raw, np.uint8).reshape(-1, stride)
    return bytes(m.encode_vertex_buffer(arr, len(arr), stride))


def meshopt_indices(indices: np.ndarray, vertex_count: int) -> bytes:
    """meshopt index codec (TRIANGLES mode, version 1) of a triangle list."""
    m = _meshopt()
    m.encode_index_version(1)
    idx = np.ascontiguousarray(indices, np.uint32).reshape(-1)
    return bytes(m.encode_index_buffer(idx, len(idx), int(vertex_count)))


def meshopt_decode_vertices(data: bytes, count: int, stride: int) -> bytes:
    m = _meshopt()
    return np.ascontiguousarray(m.decode_vertex_buffer(count, stride, data)).tobytes()


def meshopt_decode_indices(data: bytes, count: int) -> np.ndarray:
    """uint32 indices of a meshopt index bitstream (which does not depend on the
    index size; the binding's 16-bit output comes back viewed as 32-bit, so
    decode as 32-bit)."""
    m = _meshopt()
    return np.asarray(m.decode_index_buffer(count, 4, data)).reshape(-1)
