"""woodgen: procedural aged-wood assets.

Pipeline, one module a stage::

    spec -> lattice -> simulation -> cracks -> mesh -> appearance -> export

``import woodgen`` is light: it loads the spec and species modules only; the
simulation, mesh builder and exporters (numba, scipy, pyamg, pxr) load on first
use of :func:`simulate`, :func:`generate`, :func:`build_meshes`, ... Importing
woodgen makes the woodgen USD schema plugin known to pxr (:mod:`woodgen.schema`),
so ``WoodgenAgingAPI`` is registered whenever a stage is opened.
"""

from ._version import __version__
from .errors import SpecError, WoodgenError
from . import schema as _schema  # noqa: F401  makes the USD schema plugin known to pxr
from .spec import Spec, load_preset
from .species import Species, load_species, species_keys

#: Public names loaded on first use: name -> module.
_LAZY = {
    "simulate": "woodgen.simulation",
    "build_lattice": "woodgen.lattice",
    "build_meshes": "woodgen.mesh",
    "generate": "woodgen.pipeline",
    "run_batch": "woodgen.batch",
}

__all__ = ["Spec", "SpecError", "Species", "WoodgenError", "load_preset", "load_species",
           "species_keys", *_LAZY, "__version__"]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'woodgen' has no attribute '{name}'")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
