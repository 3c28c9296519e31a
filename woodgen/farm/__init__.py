"""Farms: many assets from one farm file, on local processes or a Dask cluster."""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {
    "run_batch": ".batch", "load_farm": ".farmfile",
})
