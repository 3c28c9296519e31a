"""A small GLB reader independent of woodgen's writer, for the glTF tests: the
chunks checked, accessors read as glTF defines them (strides, normalized
integers, KHR_mesh_quantization), meshopt and Draco decoded, WebP images."""

from __future__ import annotations

import io
import json
import struct

import numpy as np
from PIL import Image

_NP = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_N = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


class Glb:
    def __init__(self, path):
        data = open(path, "rb").read()
        magic, version, total = struct.unpack_from("<4sII", data, 0)
        assert magic == b"glTF" and version == 2 and total == len(data)
        jlen, jtype = struct.unpack_from("<I4s", data, 12)
        assert jtype == b"JSON" and jlen % 4 == 0
        self.doc = json.loads(data[20:20 + jlen])
        blen, btype = struct.unpack_from("<I4s", data, 20 + jlen)
        assert btype == b"BIN\0" and blen % 4 == 0
        self.bin = data[28 + jlen:28 + jlen + blen]
        assert 28 + jlen + blen == len(data)
        self.size = len(data)

    def view_bytes(self, i) -> bytes:
        """A bufferView's bytes, meshopt-decoded when compressed."""
        v = self.doc["bufferViews"][i]
        ext = v.get("extensions", {}).get("EXT_meshopt_compression")
        if ext is None:
            assert v["buffer"] == 0
            return self.bin[v.get("byteOffset", 0):v.get("byteOffset", 0) + v["byteLength"]]
        import meshoptimizer

        raw = self.bin[ext["byteOffset"]:ext["byteOffset"] + ext["byteLength"]]
        if ext["mode"] == "ATTRIBUTES":
            assert raw[0] == 0xA0  # vertex codec version 0, the only one the extension allows
            out = np.asarray(meshoptimizer.decode_vertex_buffer(ext["count"], ext["byteStride"], raw))
            return out.tobytes()
        assert ext["mode"] == "TRIANGLES" and raw[0] == 0xE1
        # decoded as 32-bit (the bitstream does not depend on the index size; the
        # binding returns 16-bit results viewed as 32-bit)
        idx = np.asarray(meshoptimizer.decode_index_buffer(ext["count"], 4, raw))
        return idx.astype(np.uint16 if ext["byteStride"] == 2 else np.uint32).tobytes()

    def acc(self, i, normalize=True):
        """An accessor's values; normalized integers as glTF reads them (KHR_mesh_quantization)."""
        a = self.doc["accessors"][i]
        n = _N[a["type"]]
        raw = self.view_bytes(a["bufferView"])
        dt = np.dtype(_NP[a["componentType"]])
        stride = self.doc["bufferViews"][a["bufferView"]].get("byteStride", dt.itemsize * n)
        assert stride % 4 == 0 or "target" not in self.doc["bufferViews"][a["bufferView"]] \
            or self.doc["bufferViews"][a["bufferView"]]["target"] != 34962
        width = stride // dt.itemsize  # elements padded to 4 bytes (VEC3 of bytes or shorts)
        arr = np.frombuffer(raw, dt, a["count"] * width, a.get("byteOffset", 0)).reshape(a["count"], width)[:, :n]
        if a.get("normalized") and normalize:
            arr = np.maximum(arr.astype(np.float64) / np.iinfo(dt).max, -1.0)
        return arr if n > 1 else arr.reshape(-1)

    def primitive(self, prim) -> dict:
        """{attribute: array, 'indices': (T, 3)} of a primitive, decoded."""
        ext = prim.get("extensions", {}).get("KHR_draco_mesh_compression")
        if ext is None:
            out = {k: self.acc(v) for k, v in prim["attributes"].items()}
            out["indices"] = self.acc(prim["indices"]).reshape(-1, 3)
            return out
        import DracoPy

        mesh = DracoPy.decode(self.view_bytes(ext["bufferView"]))
        by_id = {a["unique_id"]: np.asarray(a["data"]) for a in mesh.attributes}
        out = {k: by_id[uid].reshape(len(by_id[uid]), -1) for k, uid in ext["attributes"].items()}
        out["indices"] = np.asarray(mesh.faces).reshape(-1, 3)
        n = len(out["POSITION"])
        for k, v in prim["attributes"].items():  # the accessors describe the decoded mesh
            assert self.doc["accessors"][v]["count"] == n
            if k in ext["attributes"]:
                assert "bufferView" not in self.doc["accessors"][v]
            else:  # beside the bitstream, in the decoded vertex order (TANGENT)
                out[k] = self.acc(v)
        assert self.doc["accessors"][prim["indices"]]["count"] == out["indices"].size
        return out

    def texture_image(self, texture_index) -> np.ndarray:
        """A texture's image (EXT_texture_webp, no PNG fallback), decoded (H, W, C) uint8."""
        tex = self.doc["textures"][texture_index]
        assert "source" not in tex  # no PNG fallback
        img = self.doc["images"][tex["extensions"]["EXT_texture_webp"]["source"]]
        assert img["mimeType"] == "image/webp"
        raw = self.view_bytes(img["bufferView"])
        assert raw[:4] == b"RIFF" and raw[8:12] == b"WEBP"
        return np.asarray(Image.open(io.BytesIO(raw)))

    def image(self, name) -> np.ndarray:
        """The one material's map ``name`` (base_color, metallic_roughness, normal), RGB."""
        m = self.doc["materials"][0]
        ref = {"base_color": m["pbrMetallicRoughness"]["baseColorTexture"],
               "metallic_roughness": m["pbrMetallicRoughness"]["metallicRoughnessTexture"],
               "normal": m["normalTexture"]}[name]
        return np.asarray(Image.fromarray(self.texture_image(ref["index"])).convert("RGB"))
