"""The glTF format's declaration (light: the writer is :mod:`woodgen.export.gltf`).

woodgen writes binary glTF (``.glb``), textures embedded: one file, and with
``spec.lods = n > 1`` one more per level of detail beside it,
``<stem>_lod1.glb`` .. ``<stem>_lod<n-1>.glb`` (:mod:`woodgen.export.gltf`, "Levels of detail").
The tools also read ``.gltf`` (JSON) files.
"""

from __future__ import annotations

from pathlib import Path

from .format import Format, OutputFile


def lod_path(path, level: int) -> Path:
    """The file of level of detail ``level`` (>= 1) of the ``.glb`` at ``path``."""
    p = Path(path)
    return p.with_name(f"{p.stem}_lod{int(level)}{p.suffix}")


def files(path, spec) -> list[OutputFile]:
    """The ``.glb`` an output writes, then its levels of detail (``spec.lods``)."""
    return [OutputFile(Path(path), "asset")] + [
        OutputFile(lod_path(path, k), f"level of detail {k}") for k in range(1, int(spec.lods))]


def topology(spec):
    """Morph targets need one topology for every Section; one node per Section takes either."""
    return "stable" if spec.gltf_mode == "morph" else None


FORMAT = Format(
    key="gltf", name="glTF", extensions=(".glb",), reads=(".gltf",),
    writer="woodgen.export.gltf", validator="woodgen.tools.validate:validate_gltf", files=files,
    topology=topology)
