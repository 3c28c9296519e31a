"""The glTF format's declaration (light: the writer is :mod:`woodgen.export.gltf`).

woodgen writes binary glTF (``.glb``), textures embedded: one file. The tools
also read ``.gltf`` (JSON) files.
"""

from __future__ import annotations

from pathlib import Path

from .format import Format, OutputFile


def files(path, spec) -> list[OutputFile]:
    """The one file a ``.glb`` output writes."""
    return [OutputFile(Path(path), "asset")]


def topology(spec):
    """Morph targets need one topology for every Section; one node per Section takes either."""
    return "stable" if spec.gltf_mode == "morph" else None


FORMAT = Format(
    key="gltf", name="glTF", extensions=(".glb",), reads=(".gltf",),
    writer="woodgen.export.gltf", validator="woodgen.tools.validate:validate_gltf", files=files,
    topology=topology)
