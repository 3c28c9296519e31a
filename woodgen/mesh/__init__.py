"""The mesh stage: each Section's state as a closed 3D log, cracks cut with manifold3d.

Modules: :mod:`.builder` (the log solid, crack volumes, the boolean, the stable builder),
:mod:`.endcaps` (end-face retriangulation), :mod:`.uvatlas` (the UV atlas),
:mod:`._kernels` (numba kernels).
"""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {
    "build_meshes": ".builder", "build_section_mesh": ".builder",
    "MeshSequence": ".builder", "SectionMesh": ".builder",
    "SIDE": ".builder", "END": ".builder", "CRACK": ".builder",
})
