"""woodgen: procedural aged-wood assets.

The pipeline, one subpackage a stage (:mod:`woodgen.pipeline` runs it)::

    spec -> simulation (lattice, the run, cracks) -> mesh -> appearance -> export

``spec`` and ``species`` validate the inputs once; ``simulation`` builds the
cross-section lattice, runs it over the Sections and finds the cracks; ``mesh`` turns
each Section into a closed 3D log; ``appearance`` bakes the age colour; ``export``
writes USD and glTF. ``farm`` runs many assets; ``tools`` holds previews, renders and
validation. Shared support: ``errors``, ``io`` (atomic writes), ``schema`` (the USD
schema plugin).

``import woodgen`` is light: it loads the spec and species modules only; the
simulation, mesh builder and exporters (numba, scipy, pyamg, pxr) load on first
use of :func:`simulate`, :func:`generate`, :func:`build_meshes`, ... Importing
woodgen makes the woodgen USD schema plugin known to pxr (:mod:`woodgen.schema`),
so ``WoodgenAgingAPI`` is registered whenever a stage is opened.
"""

from ._numba_cache import ensure_numba_cache as _ensure_numba_cache

_ensure_numba_cache()  # before anything imports numba

from ._version import __version__  # noqa: E402
from .errors import SpecError, WoodgenError  # noqa: E402
from . import schema as _schema  # noqa: F401,E402  makes the USD schema plugin known to pxr
from .spec import Spec, load_preset  # noqa: E402
from .species import Species, load_species, species_keys  # noqa: E402

#: Public names loaded on first use: name -> module.
_LAZY = {
    "simulate": "woodgen.simulation.run",
    "build_lattice": "woodgen.simulation.lattice",
    "build_meshes": "woodgen.mesh.builder",
    "generate": "woodgen.pipeline",
    "run_batch": "woodgen.farm.batch",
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
