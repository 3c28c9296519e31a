"""Registration of the woodgen USD schema plugin (``WoodgenAgingAPI``).

The plugin files (``schema.usda``, ``generatedSchema.usda``, ``plugInfo.json``)
live in the package ``woodgen.usd_schemas``. pxr builds its schema registry the
first time a schema is looked up, so the plugin must be known before any stage
is opened. ``import woodgen`` does that without importing pxr (which takes half
a second): when pxr is not loaded yet, the plugin folder is added to
``PXR_PLUGINPATH_NAME``, which pxr reads when it loads; when it is, the plugin
is registered with it now (:func:`register`). Child processes inherit the
variable, so woodgen's farm workers and Blender know the schema too. woodgen's
exporters and validator call :func:`register` again before they open a stage
(idempotent).

Attribute names and types of the schema are mirrored in :data:`ATTRIBUTES` so
the exporter can author every value explicitly (DCCs without the plugin still
read them as plain attributes).
"""

from __future__ import annotations

import os
import sys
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


def announce() -> None:
    """Make the plugin known to pxr: registered now if pxr is loaded, else through
    ``PXR_PLUGINPATH_NAME`` when it loads (see the module docstring)."""
    if "pxr" in sys.modules:
        register()
        return
    folder = str(plugin_dir())
    paths = [p for p in os.environ.get("PXR_PLUGINPATH_NAME", "").split(os.pathsep) if p]
    if folder not in paths:
        os.environ["PXR_PLUGINPATH_NAME"] = os.pathsep.join([folder, *paths])


# Announcing the plugin is the point of this module: `import woodgen` imports it.
announce()
