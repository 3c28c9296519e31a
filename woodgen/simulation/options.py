"""The options of one simulation run: the physics calibration and the numerics.

A run takes one frozen, validated :class:`Options` (:func:`woodgen.simulation.run.simulate`,
``options=``), passed down explicitly to the run, the equilibrium solver and the
moisture field; nothing in the simulation reads a module constant or an
environment variable to decide how to run. The defaults are the tested ones.

- :class:`Calibration`: the model's physical coefficients that are calibrated
  rather than taken from the species (changing one changes the wood being
  modelled).
- :class:`Numerics`: how the model is solved (tolerances, time steps, solver and
  storage choices, the iteration budget). Changing one changes the results only
  within the accuracy of the method (or not at all: storage, preconditioners).

The one environment variable, ``WOODGEN_MOISTURE_PROCESS`` (``0`` or ``1``), is
read in one place, :func:`options_from_environment`, which :func:`simulate` calls
when it is given no options: it lets the batch runner's workers (which already
fill the cores) dry their logs in-process.

This module imports nothing heavy (``import woodgen`` stays light).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

from ..errors import SpecError, SpecTypeError

__all__ = ["Calibration", "Numerics", "Options", "options_from_environment"]

#: The environment variable that chooses :attr:`Numerics.moisture_process` at the
#: edge (:func:`options_from_environment`).
MOISTURE_PROCESS_ENV = "WOODGEN_MOISTURE_PROCESS"


def _number(owner: str, name: str, v, lo: float, hi: float, lo_open: bool = True,
            none: bool = False) -> None:
    """Raise SpecTypeError/SpecError unless ``v`` is a finite real in the range."""
    if v is None and none:
        return
    if not isinstance(v, numbers.Real) or isinstance(v, bool):
        raise SpecTypeError(f"{owner}: {name} must be a number, got {v!r:.40}")
    ok = math.isfinite(v) and (lo < v if lo_open else lo <= v) and v <= hi
    if not ok:
        raise SpecError(f"{owner}: {name} must be in {'(' if lo_open else '['}{lo:g}, {hi:g}], got {v:g}")


def _whole(owner: str, name: str, v, lo: int, hi: int, none: bool = False) -> None:
    """Raise SpecError unless ``v`` is a whole number in [lo, hi]."""
    if v is None and none:
        return
    if not isinstance(v, numbers.Integral) or isinstance(v, bool) or not lo <= v <= hi:
        raise SpecError(f"{owner}: {name} must be a whole number in [{lo:g}, {hi:g}], got {v!r:.40}")


def _flag(owner: str, name: str, v) -> None:
    if v is not None and not isinstance(v, bool):
        raise SpecTypeError(f"{owner}: {name} must be True, False or None, got {v!r:.40}")


@dataclass(frozen=True)
class Calibration:
    """The run's calibrated physical coefficients (physics: they change the
    modelled wood, not the accuracy of the solution).

    Attributes
    ----------
    mechanosorptive : float
        Mechano-sorptive relaxation coefficient per unit moisture-content change
        (:mod:`woodgen.simulation.run`, "Mechano-sorptive creep"): over a step an
        intact spring's elastic elongation relaxes by ``a = mechanosorptive *
        |dMC|``. Calibrated, not measured; 0 disables creep. In [0, 1000].
    latewood_shrink : float
        Latewood shrinkage factor relative to the ring average (earlywood's
        follows from the average being 1); 1.0: earlywood and latewood shrink
        alike. In (0, 10].
    """

    mechanosorptive: float = 20.0
    latewood_shrink: float = 0.9

    def __post_init__(self):
        _number("calibration", "mechanosorptive", self.mechanosorptive, 0.0, 1e3, lo_open=False)
        _number("calibration", "latewood_shrink", self.latewood_shrink, 0.0, 10.0)


@dataclass(frozen=True)
class Numerics:
    """How a run is solved (numerics: the results change within the method's
    accuracy, or not at all).

    Attributes
    ----------
    tolerance : float
        Equilibrium tolerance: max nodal force imbalance over the typical spring
        force at break. In (0, 0.5].
    batch_q : float
        Batch-breaking fraction in (0, 1]: in an avalanche at a fixed load every
        spring with ``ratio >= max(1, batch_q * max ratio)`` breaks at once. A
        numerical shortcut of the quasi-static rule of breaking the most
        overstressed spring alone (1), which it matches in the crack statistics
        (tested), not a property of the wood.
    teeth : int or None
        Fewest softening teeth per spring (:mod:`woodgen.simulation.softening`; 1 =
        brittle): the sawtooth discretisation of the cohesive law, whose work to
        break is the species' fracture energy whatever the count. None: from
        ``spec.fracture`` ('cohesive': :data:`woodgen.simulation.softening.TEETH`).
    regularisation : float
        Weak grounding spring on every node, relative to the mean diagonal
        stiffness: holds detached fragments, leaves a self-equilibrated load's
        solution almost unchanged.
    recycle_vectors : int
        Recycled directions (last exact global updates) that deflate CG and give
        the approximate corrections; 0: plain CG, every correction an exact one.
    refactor_iterations : float
        A Cholesky refactorisation costs about this many CG iterations (up to
        200,000 nodes; scaled by ``(nodes / 200k)^0.4`` above): refactor once the
        iterations beyond one a solve since the factor add up to it.
    refactor_breaks : float
        ...or once stiffness drops worth this many intact springs have
        accumulated since it (scaled likewise).
    stale_factor : float
        Rebuild the AMG hierarchy when CG needs this many times the iterations per
        decade of residual it needed after the build.
    direct : bool or None
        Force the equilibrium's Cholesky (True) or AMG (False) preconditioner;
        None: by size (:attr:`direct_max_nodes`).
    direct_max_nodes : int
        Lattices up to this many nodes precondition CG (equilibrium and moisture)
        with a sparse Cholesky factor, larger ones (whose factor would not fit
        comfortably in memory) with AMG (figures: ``benchmarks/bench_simulation.py
        --million``).
    metis_min_nodes : int
        Cholesky factors of matrices of this many nodes or more are ordered by
        METIS's nested dissection, smaller ones by CHOLMOD's AMD alone (there
        METIS costs more than its sparser factor saves).
    patch_sweeps : int
        Block Gauss-Seidel sweeps (forward and back) of the local update after a
        break event.
    patch_depth, patch_depth_fine, patch_fine_above : int
        Lattice hops of that update: ``patch_depth`` up to ``patch_fine_above``
        nodes, ``patch_depth_fine`` above (a finer lattice resolves the crack
        tip's process zone with more springs).
    candidate_margin : float
        A spring whose stress/strength ratio stays below ``1 - margin`` over the
        rest of a load ramp is left out of the event search until a local update
        changes its neighbourhood.
    max_rounds : int
        Safety cap on event rounds per mechanical step beyond the natural bound
        (3 per tooth left on the intact springs, plus 2).
    step_budget : int
        Iteration budget of a mechanical step per 1,000 lattice nodes
        (equilibrium CG iterations plus event rounds of the load ramps): a
        Section may spend ``step_budget * its steps * max(1, nodes / 1000)``, and
        one that needs more stops the run with
        :class:`woodgen.errors.BudgetExceeded`. Counted in iterations, not
        seconds, so whether a run finishes does not depend on the machine. Real
        presets stay below 2 % of it (the default preset's busiest Section spends
        about 65 a step per 1,000 nodes).
    mech_step_days : float or None
        Longest mechanical step of the moisture schedule, days: a longer Section
        is solved and cracked at equal steps and recorded at its end; None: one
        step a Section (the thesis schedule always takes one).
    moisture_substep_days : float
        Longest backward-Euler moisture sub-step, days.
    moisture_process : bool or None
        Compute the drying in a second process while this one solves the
        mechanics (the same fields to the bit); None: from
        :data:`woodgen.simulation.moisture.PROCESS_MIN_NODES` nodes when two CPUs
        are available.
    float32_above : int
        Above this node count the per-Section arrays (positions, openings,
        moisture) are stored as float32.
    """

    tolerance: float = 5e-3
    batch_q: float = 0.9
    teeth: int | None = None
    regularisation: float = 3e-7
    recycle_vectors: int = 8
    refactor_iterations: float = 10
    refactor_breaks: float = 10
    stale_factor: float = 1.5
    direct: bool | None = None
    direct_max_nodes: int = 1_200_000
    metis_min_nodes: int = 20_000
    patch_sweeps: int = 6
    patch_depth: int = 7
    patch_depth_fine: int = 10
    patch_fine_above: int = 100_000
    candidate_margin: float = 1e-6
    max_rounds: int = 5000
    step_budget: int = 5_000
    mech_step_days: float | None = 365.25 / 12
    moisture_substep_days: float = 20.0
    moisture_process: bool | None = None
    float32_above: int = 300_000

    def __post_init__(self):
        o = "numerics"
        _number(o, "tolerance", self.tolerance, 0.0, 0.5)
        _number(o, "batch_q", self.batch_q, 0.0, 1.0)
        _whole(o, "teeth", self.teeth, 1, 1000, none=True)
        _number(o, "regularisation", self.regularisation, 0.0, 1e-2)
        _number(o, "refactor_iterations", self.refactor_iterations, 0.0, 1e9)
        _number(o, "refactor_breaks", self.refactor_breaks, 0.0, 1e9)
        _number(o, "stale_factor", self.stale_factor, 0.0, 1e9)
        _number(o, "candidate_margin", self.candidate_margin, 0.0, math.inf, lo_open=False)
        for name in ("recycle_vectors", "patch_sweeps", "patch_depth", "patch_depth_fine"):
            _whole(o, name, getattr(self, name), 0, 10_000)
        for name in ("direct_max_nodes", "metis_min_nodes", "patch_fine_above", "float32_above"):
            _whole(o, name, getattr(self, name), 0, 2**62)
        _whole(o, "max_rounds", self.max_rounds, 0, 2**62)
        _whole(o, "step_budget", self.step_budget, 1, 2**62)
        _number(o, "mech_step_days", self.mech_step_days, 0.0, 1e6, none=True)
        _number(o, "moisture_substep_days", self.moisture_substep_days, 0.0, 1e6)
        _flag(o, "direct", self.direct)
        _flag(o, "moisture_process", self.moisture_process)

    def depth(self, n_nodes: int) -> int:
        """Lattice hops of the local update after a break event."""
        return self.patch_depth if n_nodes <= self.patch_fine_above else self.patch_depth_fine

    def section_budget(self, n_steps: int, n_nodes: int) -> int:
        """The iterations a Section of ``n_steps`` mechanical steps may spend on a
        lattice of ``n_nodes`` nodes (:attr:`step_budget`)."""
        return int(self.step_budget * max(1, n_steps) * max(1.0, n_nodes / 1000.0))

    def use_direct(self, n_nodes: int) -> bool:
        """True when a lattice of ``n_nodes`` nodes is preconditioned by a
        Cholesky factor (by size; :attr:`direct` is the equilibrium's override)."""
        return n_nodes <= self.direct_max_nodes


_PARTS = {"calibration": Calibration, "numerics": Numerics}


@dataclass(frozen=True)
class Options:
    """Everything a simulation run is told besides its :class:`woodgen.Spec`: the
    physics :class:`Calibration` and the :class:`Numerics`, frozen and validated.

    ``Options.of(tolerance=1e-4, mechanosorptive=0.0)`` builds one from flat
    keywords, each going to the part that has it; :meth:`replace` changes some.
    """

    calibration: Calibration = field(default_factory=Calibration)
    numerics: Numerics = field(default_factory=Numerics)

    def __post_init__(self):
        for name, cls in _PARTS.items():
            if not isinstance(getattr(self, name), cls):
                raise SpecTypeError(f"options: {name} must be a {cls.__name__}, "
                                    f"got {type(getattr(self, name)).__name__}")

    @classmethod
    def of(cls, **fields) -> "Options":
        """Options with the named fields changed from the defaults (any field of
        :class:`Calibration` or :class:`Numerics`)."""
        return cls().replace(**fields)

    def replace(self, **fields) -> "Options":
        """A copy with the named fields of either part changed; an unknown name is
        a :class:`SpecError`."""
        changes = {name: {} for name in _PARTS}
        for key, value in fields.items():
            part = next((name for name, c in _PARTS.items()
                         if key in {f.name for f in dataclasses.fields(c)}), None)
            if part is None:
                raise SpecError(f"options: unknown option {key!r}")
            changes[part][key] = value
        return Options(**{name: dataclasses.replace(getattr(self, name), **changes[name])
                          for name in _PARTS})


def options_from_environment(environ=None) -> Options:
    """The default :class:`Options`, with :attr:`Numerics.moisture_process` chosen by
    the environment variable ``WOODGEN_MOISTURE_PROCESS`` (``0`` or ``1``; unset or
    anything else: None, by size). The batch runner sets ``0`` for its workers.
    ``environ``: the mapping to read (default ``os.environ``)."""
    if environ is None:
        import os

        environ = os.environ
    env = str(environ.get(MOISTURE_PROCESS_ENV, "")).strip()
    if env in ("0", "1"):
        return Options.of(moisture_process=env == "1")
    return Options()
