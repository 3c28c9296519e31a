"""The appearance stage: the look of a mesh sequence, as the exporters need it.

It drives the colour model (:mod:`.colour`) and the texture baker
(:mod:`.textures`) and sits above both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from . import colour, textures


@dataclass
class Look:
    """The appearance stage's output for one :class:`~woodgen.mesh.MeshSequence`:
    baked texture sets and vertex colours, computed once and shared by every
    exporter (a USD and a GLB of one run use the same last-Section set)."""

    textured: bool
    textures: dict = field(default_factory=dict)  # (mesh index, size) -> textures.TextureSet
    colours: dict = field(default_factory=dict)  # mesh index -> (V, 3) float32 linear sRGB

    def for_level(self, seq) -> "Look":
        """This look for a level of detail's meshes (:func:`woodgen.mesh.lod.lods_for`):
        the same textures, the vertex colours of the kept vertices (``meta['lod_source']``)."""
        colours = {i: c[seq.meshes[i].meta["lod_source"]] for i, c in self.colours.items()}
        return Look(textured=self.textured, textures=self.textures, colours=colours)


@dataclass(frozen=True)
class LookRequest:
    """What one exporter needs of the look: the texture sets ((mesh index, size)
    pairs) and the meshes whose vertex colours it writes."""

    textures: frozenset = frozenset()
    colours: frozenset = frozenset()

    def __or__(self, other: "LookRequest") -> "LookRequest":
        return LookRequest(self.textures | other.textures, self.colours | other.colours)


def look(result, meshes, spec, request: LookRequest) -> Look:
    """The appearance stage: bake the requested texture sets (when the meshes
    carry what the baker needs) and vertex colours."""
    out = Look(textured=textures.can_bake(meshes, result))
    species = spec.resolved_species()
    times = colour.section_times(result, meshes)
    for i in sorted(request.colours):
        out.colours[i] = colour.vertex_colours(meshes.meshes[i], species, times)
    if request.textures and out.textured:
        out.textures.update(textures.bake_sets(result, meshes, spec, request.textures))
    return out
