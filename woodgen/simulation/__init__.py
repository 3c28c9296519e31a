"""The cross-section simulation: lattice, moisture, softening springs, equilibrium, the
run over the Sections, and the cracks it leaves.

    build_lattice / lattice_for -> simulate (Simulation.run) -> classify (cracks)

Modules: :mod:`.lattice` (the ring-resolved lattice), :mod:`.graph` (its triangles and
spring facets), :mod:`.moisture` (drying), :mod:`.softening` (the cohesive law),
:mod:`.equilibrium` (the solver), :mod:`.options` (a run's calibration and numerics),
:mod:`.run` (the Sections), :mod:`.cracks`,
:mod:`.states` (what a run records); the ``_*_kernels`` modules are their numba kernels.
"""

from .._lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {
    "build_lattice": ".lattice", "lattice_for": ".lattice", "Lattice": ".lattice",
    "simulate": ".run", "Simulation": ".run",
    "Options": ".options", "Calibration": ".options", "Numerics": ".options",
    "classify": ".cracks",
    "SimulationResult": ".states", "SectionState": ".states", "Crack": ".states",
})
