"""Textures for the exporters: which Sections get which resolution, the PNG
files, and the USD shading network / glTF material that use them (the sets
themselves are baked by the appearance stage, :func:`woodgen.appearance.look`).

Resolution policy (:func:`texture_plan`) and layout
----------------------------------------------------
* A **static** asset (``--age``, ``--section``, each ``years_*`` age variant)
  carries the textures of its own Section at ``spec.texture_size``.
* The **animated** asset carries one texture set per Section (the growth rings,
  checks and weathering of that age). USD: as UDIM tiles, Section k in tile
  ``1001 + k`` (ten a row): its ``st`` is the atlas moved into that tile, and
  the three UsdUVTexture nodes read ``<map>.<UDIM>.png``, so no asset path is
  time-sampled (Blender, like other DCCs, reads texture paths once; it does
  read ``st`` at every frame and resolves UDIM tiles). glTF: every Section's
  set a tile of one atlas (:mod:`.gltf_atlas`) of the one material. The last Section (also every attribute's default-time value)
  is baked at ``spec.texture_size``, the others at :data:`ANIMATION_FRACTION`
  of it (at least :data:`ANIMATION_MIN`), fine enough for the growth rings.

File names, next to the layer (inside the package for ``.usdz``; embedded in
the ``.glb``): ``<stem>_textures/<map>.<tile>.png`` (animated) and
``<stem>_textures/s<Section>_<size>_<map>.png`` (static assets and age variants).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .usd_format import textures_folder

#: Animated assets: resolution of the Sections before the last, as a fraction
#: of ``spec.texture_size`` (USD; the GLB, which embeds them, uses
#: :data:`GLB_ANIMATION_FRACTION` to stay light for engines).
ANIMATION_FRACTION = 0.5
GLB_ANIMATION_FRACTION = 0.25
ANIMATION_MIN = 256


def texture_plan(n_meshes: int, used, spec, static: bool, fraction: float = ANIMATION_FRACTION) -> dict:
    """{mesh index: texture size} for the Sections a file holds (``fraction``: of
    the Sections before the last in an animated file)."""
    full = int(spec.texture_size)
    if static:
        return {int(i): full for i in used}
    small = max(ANIMATION_MIN, int(full * fraction))
    small = min(small, full)
    return {int(i): (full if int(i) == n_meshes - 1 else small) for i in used}


def udim_tile(section: int) -> int:
    """The UDIM tile of a Section in the animated asset: 1001 + k, ten a row."""
    k = int(section)
    return 1001 + k % 10 + 10 * (k // 10)


def udim_offset(section: int) -> np.ndarray:
    """The UV offset (u, v) that moves the atlas into the Section's UDIM tile."""
    k = int(section)
    return np.array([k % 10, k // 10], np.float32)


def udim_names(stem: str) -> dict:
    """{map: relative path with the <UDIM> token} of the animated asset's textures."""
    from ..appearance.textures import MAPS

    return {name: f"{textures_folder(stem)}/{name}.<UDIM>.png" for name in MAPS}


def udim_files(stem: str, section: int) -> dict:
    return {name: rel.replace("<UDIM>", str(udim_tile(section))) for name, rel in udim_names(stem).items()}


def texture_names(stem: str, section: int, size: int) -> dict:
    """{map: relative path} of one texture set (POSIX separators, as USD wants)."""
    from ..appearance.textures import MAPS

    return {name: f"{textures_folder(stem)}/s{int(section):03d}_{int(size)}_{name}.png" for name in MAPS}


def texture_files(stem: str, sets: dict, udim=(), static=()) -> dict:
    """{relative path: PNG bytes} of the sets (encoded side by side). ``sets``
    maps (mesh index, size) to a TextureSet; the keys in ``udim`` are named as
    the animated asset's tiles (:func:`udim_files`), those in ``static`` as
    static sets (:func:`texture_names`); a key may be both."""
    from concurrent.futures import ThreadPoolExecutor

    from ..appearance.textures import worker_threads

    jobs = []
    for key, ts in sorted(sets.items()):
        rels = {}
        if key in udim:
            rels.update({("u", k): v for k, v in udim_files(stem, ts.section).items()})
        if key in static:
            rels.update({("s", k): v for k, v in texture_names(stem, ts.section, key[1]).items()})
        jobs += [(ts, name[1], rel) for name, rel in rels.items()]
    with ThreadPoolExecutor(worker_threads(len(jobs))) as pool:  # zlib releases the GIL
        data = list(pool.map(lambda job: job[0].png_bytes(job[1]), jobs))
    return {rel: d for (_, _, rel), d in zip(jobs, data)}


def texture_digest(files: dict) -> str:
    """Hex SHA-256 of a texture set's files ({relative path: bytes}): over the
    sorted paths, each followed by a NUL and the SHA-256 of its bytes. The USD
    layer records it (assetInfo ``woodgen:textures``) so that ``woodgen
    validate`` can tell textures of another run from the layer's own."""
    import hashlib

    h = hashlib.sha256()
    for rel in sorted(files):
        h.update(rel.encode() + b"\0" + hashlib.sha256(files[rel]).digest())
    return h.hexdigest()


def write_texture_sets(folder: Path, stem: str, sets: dict, udim=(), static=(), files=None) -> list:
    """Write the sets as PNGs under ``folder`` (temporary names, then renamed);
    returns the paths written. ``files``: the sets already encoded
    (:func:`texture_files`, which takes the other arguments), else encoded here."""
    if files is None:
        files = texture_files(stem, sets, udim, static)
    out = []
    for rel, data in files.items():
        path = Path(folder) / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        tmp.write_bytes(data)
        os.replace(tmp, path)
        out.append(path)
    return out


# --------------------------------------------------------------------------
# USD


#: The UsdUVTexture node of each map.
_NODES = {"base_color": "baseColorTexture", "roughness": "roughnessTexture", "normal": "normalTexture"}


def author_usd_network(stage, material, surf) -> None:
    """UsdPrimvarReader_float2 for ``st`` and three UsdUVTexture nodes feeding the
    UsdPreviewSurface ``surf``: base colour (sRGB) -> diffuseColor, roughness
    (raw, red channel) -> roughness, normal map (raw, scale 2 bias -1) -> normal.
    The files are authored per variant by :func:`set_usd_files`."""
    from pxr import Sdf, UsdShade

    mpath = material.GetPath()
    st = UsdShade.Shader.Define(stage, mpath.AppendChild("stReader"))
    st.CreateIdAttr("UsdPrimvarReader_float2")
    st.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
    st_out = st.CreateOutput("result", Sdf.ValueTypeNames.Float2)
    wiring = (("base_color", "sRGB", "rgb", Sdf.ValueTypeNames.Float3, "diffuseColor", Sdf.ValueTypeNames.Color3f),
              ("roughness", "raw", "r", Sdf.ValueTypeNames.Float, "roughness", Sdf.ValueTypeNames.Float),
              ("normal", "raw", "rgb", Sdf.ValueTypeNames.Float3, "normal", Sdf.ValueTypeNames.Normal3f))
    for name, cs, out_name, out_type, target, target_type in wiring:
        tex = UsdShade.Shader.Define(stage, mpath.AppendChild(_NODES[name]))
        tex.CreateIdAttr("UsdUVTexture")
        tex.CreateInput("file", Sdf.ValueTypeNames.Asset)
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(st_out)
        tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(cs)
        tex.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set("clamp")
        tex.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set("clamp")
        if name == "normal":
            tex.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set((2.0, 2.0, 2.0, 1.0))
            tex.CreateInput("bias", Sdf.ValueTypeNames.Float4).Set((-1.0, -1.0, -1.0, 0.0))
        out = tex.CreateOutput(out_name, out_type)
        inp = surf.GetInput(target) or surf.CreateInput(target, target_type)
        inp.ConnectToSource(out)


def set_usd_files(stage, material_path, names: dict) -> None:
    """Author the three ``inputs:file`` values (relative asset paths, {map: path})
    on the material's texture nodes in the current edit target."""
    from pxr import Sdf

    for name, rel in names.items():
        prim = stage.OverridePrim(material_path.AppendChild(_NODES[name]))
        attr = prim.GetAttribute("inputs:file") or prim.CreateAttribute("inputs:file", Sdf.ValueTypeNames.Asset)
        attr.Set(Sdf.AssetPath("./" + rel))


# --------------------------------------------------------------------------
# glTF


def gltf_maps(ts) -> dict:
    """A set's images in glTF's layout, (H, W, 3) uint8 each: base colour (sRGB),
    metallic-roughness (roughness in G, metallic 0 in B, R unused = 255), normal
    (OpenGL, as glTF). The GLB packs them into its atlas (:mod:`.gltf_atlas`)."""
    r = ts.roughness
    mr = np.stack([np.full_like(r, 255), r, np.zeros_like(r)], axis=-1)
    return {"base_color": ts.base_color, "metallic_roughness": mr, "normal": ts.normal}
