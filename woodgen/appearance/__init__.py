"""The appearance stage: the age colour model and the texture baker.

Modules: :mod:`.colour` (the colour model, :func:`look`), :mod:`.textures` (the baker),
and their numba kernels (:mod:`._colour_kernels`, :mod:`._texture_kernels`).
"""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {
    "look": ".colour", "Look": ".colour", "LookRequest": ".colour",
    "vertex_colours": ".colour",
})
