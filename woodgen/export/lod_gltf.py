"""Levels of detail in glTF: one ``.glb`` per level beside the asset.

Level 0 is the asset itself; level k (1 .. ``spec.lods - 1``) is
:func:`woodgen.export.gltf_format.lod_path` (``<stem>_lod<k>.glb``), written by
the same writer from the level's meshes (:func:`woodgen.mesh.lod.lods_for`), the
same textures (the simplifier keeps the original vertices and their UVs) and the
vertex colours of the kept vertices. Each level file is a complete asset (same
animation and materials; its ``asset.extras`` spec says ``lods = 1``: it holds one level).

One file per level rather than ``MSFT_lod``: the Khronos validator (2.0.0-dev.3.10)
does not check MSFT_lod (it reports ``UNSUPPORTED_EXTENSION``, an info), so the
levels inside such a file would go unvalidated, while each level file here gets
the validator's full check; an engine streams or picks the levels as separate
assets anyway.
"""

from __future__ import annotations

from pathlib import Path

from .gltf_format import lod_path


def level_look(look, seq):
    """``look`` for a level's meshes: the same textures, the vertex colours of the
    kept vertices (``meta['lod_source']``); None stays None."""
    if look is None:
        return None
    from ..appearance.stage import Look

    colours = {i: c[seq.meshes[i].meta["lod_source"]] for i, c in look.colours.items()}
    return Look(textured=look.textured, textures=look.textures, colours=colours)


def write_levels(write, meshes, spec, path, *, result, look=None, section=None, age=None,
                 **options) -> list[Path]:
    """Write levels 1 .. ``spec.lods - 1`` of the ``.glb`` at ``path`` with
    ``write`` (the glTF writer, called with a spec of one level so it does not
    recurse); the paths written, in level order. Nothing when ``spec.lods`` is 1."""
    if int(spec.lods) <= 1:
        return []
    from ..mesh.lod import default_ratios, lods_for

    levels = lods_for(meshes, default_ratios(int(spec.lods)))
    one = spec.replace(lods=1)
    out = []
    for k, seq in enumerate(levels[1:], 1):
        out += write(seq, one, lod_path(path, k), result=result, look=level_look(look, seq),
                     section=section, age=age, **options)
    return out
