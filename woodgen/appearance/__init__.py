"""The appearance stage: the age colour model and the texture baker.

Modules, from the bottom up: :mod:`.params` (the model's parameters), the numba
kernels (:mod:`._colour_kernels`, :mod:`._texture_kernels`), :mod:`.colour` (the
colour model), :mod:`.textures` (the baker) and :mod:`.stage` (:func:`look`,
which drives both). Each imports only modules below it.
"""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {
    "look": ".stage", "Look": ".stage", "LookRequest": ".stage",
    "vertex_colours": ".colour",
})
