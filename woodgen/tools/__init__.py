"""Tools around the pipeline: lattice previews, Blender renders, file validation and the
Khronos glTF-Validator."""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {
    "validate_file": ".validate", "render_sheet": ".render",
})
