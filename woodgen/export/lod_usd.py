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


def author_variant_set(root, geo_path, n: int) -> None:
    """The ``lod`` variant set on ``root`` for ``n`` levels under ``geo_path``
    (each variant deactivates every other level's mesh), selected ``lod0``.
    The levels' meshes are authored by the USD writer (:mod:`woodgen.export.usd`,
    ``_author_levels``) with its own code for level 0."""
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
