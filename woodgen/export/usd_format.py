"""The OpenUSD format's declaration (light: the writer, :mod:`woodgen.export.usd`,
loads pxr when first called) and the names of the files it writes next to a layer.

A ``.usda`` / ``.usdc`` / ``.usd`` output writes the layer, in the 'payload'
layout also ``<stem>.payload.usdc`` beside it, and its baked textures in
``<stem>_textures/`` (when the meshes carry a UV atlas, as the pipeline's always
do). A ``.usdz`` package holds all of these in its one file.
"""

from __future__ import annotations

from pathlib import Path

from .format import Format, OutputFile

#: The package extension: one zip holding the layers and textures.
PACKAGE = ".usdz"


def asset_stem(path) -> str:
    """The stem that names the asset's side files (``<stem>.payload.usdc``, ``<stem>_textures``)."""
    return Path(path).stem


def payload_path(path) -> Path:
    """The payload layer written next to ``path`` in the 'payload' layout."""
    p = Path(path)
    return p.with_name(asset_stem(p) + ".payload.usdc")


def textures_folder(stem: str) -> str:
    """The folder of an asset's textures, relative to its layer."""
    return f"{stem}_textures"


def files(path, spec) -> list[OutputFile]:
    """Every file the USD output at ``path`` writes under ``spec``, the layer first.

    Two layers of one stem in one folder (``a.usda`` and ``a.usdc``) write the
    same textures, and in the 'payload' layout the same payload layer (its
    prims and texture paths are named after the stem, case included), so they
    may share them.
    """
    path = Path(path)
    out = [OutputFile(path, "asset")]
    if path.suffix.lower() == PACKAGE:
        return out
    stem = asset_stem(path)
    if spec.layout == "payload":
        out.append(OutputFile(payload_path(path), "payload layer", shared=("usd payload", stem)))
    out.append(OutputFile(path.with_name(textures_folder(stem)), "textures folder", folder=True,
                          shared="usd textures"))
    return out


FORMAT = Format(
    key="usd", name="OpenUSD", extensions=(".usda", ".usdc", ".usd", PACKAGE),
    writer="woodgen.export.usd", validator="woodgen.tools.validate:validate_usd", files=files)
