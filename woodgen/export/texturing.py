"""Textures for the exporters: which Sections get which resolution, the PNG
files, and the USD shading network / glTF material that use them (the sets
themselves are baked by the appearance stage, :func:`woodgen.appearance.look`).

Resolution policy (:func:`texture_plan`) and layout
----------------------------------------------------
* A **static** asset (``--age``, ``--section``, each ``years_*`` age variant)
  carries the textures of its own Section at ``spec.texture_size``.
* The **animated** asset carries one texture set per Section (the growth rings,
  checks and weathering of that age). USD: as the tiles of one **Section
  atlas** per map (:mod:`woodgen.export.atlas`: one ordinary PNG, power-of-two
  sides up to 8192 px, each Section a power-of-two tile aligned so mipmaps
  never mix two Sections); each Section's ``st`` is time-sampled into its tile
  and the three UsdUVTexture nodes read ``atlas_<map>.png``, so no asset path
  is time-sampled (Blender, like other DCCs, reads texture paths once; it does
  read ``st`` at every frame) and every validator opens the files (a
  ``<UDIM>`` path is rejected by pxr's UsdValidation and the Omniverse Asset
  Validator). glTF: every Section's set a tile of one atlas
  (:mod:`.atlas`) of the one material. The last Section (the
  stable topology's default-time value) is baked at ``spec.texture_size``,
  the others at :data:`ANIMATION_FRACTION` of it (at least
  :data:`ANIMATION_MIN`), fine enough for the growth rings; when the tiles do
  not fit one 8192 px atlas the earlier Sections' tiles are halved first
  (:func:`woodgen.export.atlas.fit_sizes`).

File names, next to the layer (inside the package for ``.usdz``; embedded in
the ``.glb``): ``<stem>_textures/atlas_<map>.png`` (animated) and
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


def texture_plan(n_meshes: int, used, spec, static: bool, fraction: float = ANIMATION_FRACTION,
                 atlas: bool = False) -> dict:
    """{mesh index: texture size} for the Sections a file holds (``fraction``: of
    the Sections before the last in an animated file; ``atlas``: shrunk so that
    the animated file's sets are the tiles of one Section atlas,
    :func:`woodgen.export.atlas.fit_sizes`, the last Section kept largest)."""
    full = int(spec.texture_size)
    if static:
        return {int(i): full for i in used}
    small = max(ANIMATION_MIN, int(full * fraction))
    small = min(small, full)
    plan = {int(i): (full if int(i) == n_meshes - 1 else small) for i in used}
    if atlas:
        from .atlas import fit_sizes

        plan = fit_sizes(plan, keep=(n_meshes - 1,))
    return plan


def atlas_layout(keys):
    """The Section atlas of the animated asset's sets ((mesh index, size) keys):
    a :class:`woodgen.export.atlas.AtlasLayout` whose tiles are keyed by mesh index."""
    from .atlas import pack

    return pack({int(i): int(size) for i, size in keys})


def atlas_names(stem: str) -> dict:
    """{map: relative path} of the animated asset's Section atlas images."""
    from ..appearance.textures import MAPS

    return {name: f"{textures_folder(stem)}/atlas_{name}.png" for name in MAPS}


#: Atlas pixels outside every tile (never sampled): black, rough, a flat normal.
_ATLAS_FILL = {"base_color": 0, "roughness": 255, "normal": (128, 128, 255)}


def atlas_images(sets: dict, keys) -> dict:
    """{map: atlas image (H, W[, 3]) uint8} of the sets at ``keys`` ((mesh index,
    size) into ``sets``), each pasted into its tile of :func:`atlas_layout`."""
    from ..appearance.textures import MAPS
    from .atlas import compose

    layout = atlas_layout(keys)
    by_mesh = {int(k[0]): sets[k] for k in keys}
    return {name: compose(layout, {i: getattr(ts, name) for i, ts in by_mesh.items()}, _ATLAS_FILL[name])
            for name in MAPS}


def texture_names(stem: str, section: int, size: int) -> dict:
    """{map: relative path} of one texture set (POSIX separators, as USD wants)."""
    from ..appearance.textures import MAPS

    return {name: f"{textures_folder(stem)}/s{int(section):03d}_{int(size)}_{name}.png" for name in MAPS}


def texture_files(stem: str, sets: dict, anim=(), static=()) -> dict:
    """{relative path: PNG bytes} of the sets (encoded side by side). ``sets``
    maps (mesh index, size) to a TextureSet; the keys in ``anim`` are composed
    into the animated asset's Section atlas (:func:`atlas_names`), those in
    ``static`` written as static sets (:func:`texture_names`); a key may be both."""
    from concurrent.futures import ThreadPoolExecutor

    from ..appearance.textures import png_bytes, worker_threads

    jobs = []  # (relative path, a function giving the image)
    if anim:
        atlas = atlas_images(sets, sorted(anim))
        jobs += [(rel, atlas[name]) for name, rel in atlas_names(stem).items()]
    for key, ts in sorted(sets.items()):
        if key in static:
            jobs += [(rel, getattr(ts, name)) for name, rel in texture_names(stem, ts.section, key[1]).items()]
    with ThreadPoolExecutor(worker_threads(len(jobs))) as pool:  # zlib releases the GIL
        data = list(pool.map(lambda job: png_bytes(job[1]), jobs))
    return {rel: d for (rel, _), d in zip(jobs, data)}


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


def write_texture_sets(folder: Path, stem: str, sets: dict, anim=(), static=(), files=None) -> list:
    """Write the sets as PNGs under ``folder`` (temporary names, then renamed);
    returns the paths written. ``files``: the sets already encoded
    (:func:`texture_files`, which takes the other arguments), else encoded here."""
    if files is None:
        files = texture_files(stem, sets, anim, static)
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
    (OpenGL, as glTF). The GLB packs them into its atlas (:mod:`.atlas`)."""
    r = ts.roughness
    mr = np.stack([np.full_like(r, 255), r, np.zeros_like(r)], axis=-1)
    return {"base_color": ts.base_color, "metallic_roughness": mr, "normal": ts.normal}
