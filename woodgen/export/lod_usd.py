"""Levels of detail in OpenUSD: a ``lod`` variant set on the asset root.

With ``spec.lods = n > 1`` the geometry scope holds one mesh per level,
``geo/log`` (level 0, the full mesh) and ``geo/log_lod1`` .. ``geo/log_lod<n-1>``
(:func:`woodgen.mesh.lod.lods_for`), each authored by the writer's own code (the
same primvars, GeomSubsets, material binding, and every ``age`` variant and time
sample), so each level is a complete mesh at every time code and age. The
variant set ``lod`` on the model root (variants ``lod0`` .. ``lod<n-1>``, selected
``lod0``) deactivates every mesh but its own level's (``active = false``), so a
DCC, a renderer and the validators see exactly one mesh. The two variant sets are
independent: ``age`` authors the meshes' values, ``lod`` only their activation.

In the 'payload' layout the meshes live in the payload layer and the ``lod``
variant set in the entry layer (its overs apply to the payload's prims, variant
opinions being stronger than payload ones), so the level can be switched with
the payload unloaded. The levels share the material and the textures (the
simplifier keeps the original vertices and their UVs).
"""

from __future__ import annotations

#: Name of the level-of-detail variant set and of its variants.
LOD_VARIANT_SET = "lod"


def variant(level: int) -> str:
    return f"lod{int(level)}"


def mesh_name(level: int) -> str:
    """The mesh prim of a level under ``geo``: ``log``, ``log_lod1``, ..."""
    return "log" if level == 0 else f"log_lod{int(level)}"


def author_levels(usd, geo, root, path, result, meshes, spec, static, look, atlas_keys=(),
                  uv_grid=None) -> None:
    """Author levels 1 .. ``spec.lods - 1`` beside ``geo``'s level-0 mesh and the
    ``lod`` variant set on ``root`` (the entry layer's model root). ``usd`` is the
    writer module (:mod:`woodgen.export.usd`), whose authoring functions build each
    level's mesh as they build level 0's (passed in, not imported: the writer
    imports this module); ``atlas_keys`` and ``uv_grid``: the Section atlas's tiles
    and grid, as for level 0. Nothing when ``spec.lods`` is 1."""
    if int(spec.lods) <= 1:
        return
    from ..mesh.lod import default_ratios, lods_for
    from .lod_gltf import level_look

    levels = lods_for(meshes, default_ratios(int(spec.lods)))
    geo_path = geo.mesh_path.GetParentPath()
    for k, seq in enumerate(levels[1:], 1):
        holdings = usd._holdings(seq, spec, static)
        layout, prepared = usd._prepared(seq, spec, level_look(look, seq), holdings[1], uv_grid)
        mesh_path = _author_mesh(usd, geo.stage, geo_path.AppendChild(mesh_name(k)), layout, geo.material)
        level_geo = geo._replace(mesh_path=mesh_path, layout=layout, prepared=prepared)
        usd._author_variants(level_geo, root, path, result, seq, spec, static, holdings, look.textured,
                             atlas_keys)
    _author_variant_set(root, geo_path, len(levels))


def _author_mesh(usd, stage, mesh_path, layout, material):
    from pxr import UsdGeom, UsdShade

    mesh = UsdGeom.Mesh.Define(stage, mesh_path)
    usd._author_mesh_static(mesh, layout)
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)
    return mesh_path


def _author_variant_set(root, geo_path, n: int) -> None:
    stage = root.GetStage()
    vset = root.GetVariantSets().AddVariantSet(LOD_VARIANT_SET)
    for k in range(n):
        vset.AddVariant(variant(k))
    for k in range(n):
        vset.SetVariantSelection(variant(k))
        with vset.GetVariantEditContext():
            for j in range(n):
                if j != k:
                    stage.OverridePrim(geo_path.AppendChild(mesh_name(j))).SetActive(False)
    vset.SetVariantSelection(variant(0))
