"""woodgen: procedural aged-wood assets.

Pipeline, one module a stage::

    spec -> lattice -> simulation -> cracks -> mesh -> appearance -> export

Importing woodgen registers the woodgen USD schema plugin (before any stage is
opened), so ``WoodgenAgingAPI`` is known to pxr.
"""

__version__ = "0.4.0"

from .errors import SpecError, WoodgenError  # noqa: E402
from . import schema as _schema  # noqa: E402,F401  registers the USD schema plugin
from .spec import Spec, load_preset  # noqa: E402
from .species import Species, load_species, species_keys  # noqa: E402
from .simulation import simulate  # noqa: E402

__all__ = ["Spec", "SpecError", "Species", "WoodgenError", "load_preset", "load_species",
           "species_keys", "simulate", "__version__"]
