"""Registration of the woodgen USD schema plugin (``WoodgenAgingAPI``).

The plugin files (``schema.usda``, ``generatedSchema.usda``, ``plugInfo.json``)
live in the package ``woodgen.usd_schemas``. pxr builds its schema registry the
first time a schema is looked up, so the plugin must be registered before any
stage is opened: ``import woodgen`` calls :func:`register` (pxr is imported
lazily here, so a missing pxr does not break ``import woodgen``).

Attribute names and types of the schema are mirrored in :data:`ATTRIBUTES` so
the exporter can author every value explicitly (DCCs without the plugin still
read them as plain attributes).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

#: Schema identifier, as written in a prim's ``apiSchemas`` list.
API_NAME = "WoodgenAgingAPI"
#: attribute name -> (Sdf value type name, variability 'uniform' or 'varying')
ATTRIBUTES = {
    "woodgen:species": ("String", "uniform"),
    "woodgen:seed": ("Int64", "uniform"),
    "woodgen:ageYears": ("Double", "varying"),
    "woodgen:moistureContent": ("Double", "varying"),
    "woodgen:crackCount": ("Int", "varying"),
    "woodgen:maxCrackWidth": ("Double", "varying"),
    "woodgen:generatorVersion": ("String", "uniform"),
    "woodgen:config": ("String", "uniform"),
}

_registered: list = []


def plugin_dir() -> Path:
    """Folder holding the installed ``plugInfo.json`` of the woodgen schema; in a
    source checkout imported without installing (``python -c "import woodgen"`` at
    the repository's top), the repository's ``usd_schemas/`` folder, which the
    install maps to ``woodgen.usd_schemas``."""
    try:
        return Path(str(resources.files("woodgen.usd_schemas")))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parent.parent / "usd_schemas"


def register() -> bool:
    """Register the schema plugin with pxr (idempotent).

    Returns
    -------
    bool
        True when ``WoodgenAgingAPI`` is known to the schema registry afterwards,
        False when pxr is not importable.
    """
    if _registered:
        return _registered[0]
    try:
        from pxr import Plug, Usd
    except ImportError:  # pxr is a dependency, but keep `import woodgen` working without it
        _registered.append(False)
        return False
    Plug.Registry().RegisterPlugins([str(plugin_dir())])
    ok = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(API_NAME) is not None
    _registered.append(ok)
    return ok


def is_registered() -> bool:
    """True when pxr's schema registry knows ``WoodgenAgingAPI``."""
    from pxr import Usd

    return Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(API_NAME) is not None


# Registering on import is the point of this module: `import woodgen` imports it.
register()
