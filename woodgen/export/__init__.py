"""Exporters, one module a format, behind one table keyed by file extension.

Every format module has the same two entries, collected in an :class:`Exporter`:

* ``write(meshes, spec, path, *, result, look=None, section=None, age=None)
  -> list[Path]``: write the file, returning every path written (the output
  first, then side files: a USD payload layer, texture PNGs);
* ``look_request(result, meshes, spec, section=None, age=None)``: what the file
  needs of the appearance stage (:class:`~woodgen.appearance.colour.LookRequest`), so
  the pipeline bakes every texture set once for all outputs and passes the
  :class:`~woodgen.appearance.colour.Look` to ``write``;

plus the mesh topology the format needs (``topology(spec)``: None for the
spec's). The table imports the format modules (and so pxr) when first asked.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import WoodgenError

#: The file extensions woodgen writes, and the format module of each.
EXTENSIONS = {".usda": "usd", ".usdc": "usd", ".usd": "usd", ".usdz": "usd", ".glb": "gltf"}


@dataclass(frozen=True)
class Exporter:
    """One format's entries (see the module docstring)."""

    name: str
    write: Callable
    look_request: Callable
    topology: Callable  # spec -> 'stable' | 'varying' | None (the spec's)


def table() -> dict:
    """{extension: Exporter}."""
    from . import gltf, usd

    formats = {
        "usd": Exporter("OpenUSD", usd.write, usd.look_request, lambda spec: None),
        # glTF morph targets need one topology for every Section; the
        # node-per-Section layout takes either.
        "gltf": Exporter("glTF", gltf.write,
                         lambda result, meshes, spec, section=None, age=None: gltf.look_request(
                             result, meshes, spec, section, age, mode=spec.gltf_mode),
                         lambda spec: "stable" if spec.gltf_mode == "morph" else None),
    }
    return {ext: formats[mod] for ext, mod in EXTENSIONS.items()}


def check_extension(path) -> str:
    """The lower-case extension of an output path; :class:`WoodgenError` for one
    woodgen does not write (no format module is imported)."""
    ext = Path(path).suffix.lower()
    if ext not in EXTENSIONS:
        raise WoodgenError(f"unknown output extension '{ext or path}' "
                           f"(known: {', '.join(sorted(EXTENSIONS))})")
    return ext


def exporter_for(path) -> Exporter:
    """The :class:`Exporter` of an output path. Raises :class:`WoodgenError` for an
    unknown extension."""
    return table()[check_extension(path)]
