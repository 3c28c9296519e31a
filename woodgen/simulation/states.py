"""The data the simulation hands downstream: one :class:`SectionState` per
Section, the :class:`Crack` list, and the :class:`SimulationResult` holding them.

These are plain containers of numpy arrays (SI units) so the mesh builder,
previews and exporters depend on data, not on the solver.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .lattice import Lattice

#: Crack kinds (classified by :mod:`woodgen.simulation.cracks`; docs/method.md).
CRACK_KINDS = ("radial_check", "ring_shake", "surface_check", "heart_check")


@dataclass(eq=False)
class Crack:
    """One crack: a connected run of broken springs.

    Attributes
    ----------
    id : int
        Stable identifier, the same in every Section's list once the crack exists.
    kind : str
        One of :data:`CRACK_KINDS`.
    springs : (K,) int32
        Broken spring indices forming the crack, ordered from the mouth (bark side
        or the end nearest the surface) to the tip.
    polyline : (P, 2) float64
        The crack's centre line in the deformed section, m, mouth first.
    width : (P,) float64
        Crack width along the polyline, m: the separation of the crack's two
        flanks at each point, across the crack, with the flanks' own shrinkage and
        strain taken out, lightly smoothed, >= 0 (:mod:`woodgen.simulation.cracks`, "Width").
        Not the broken springs' elongations (``SectionState.opening``).
    length : float
        Polyline length, m.
    depth : float
        Radial depth from the log's surface to the deepest point, m.
    opened_section : int
        Section in which its first spring broke.
    reaches_surface : bool
        The mouth is on the outline (bark side).
    """

    id: int
    kind: str
    springs: np.ndarray
    polyline: np.ndarray
    width: np.ndarray
    length: float
    depth: float
    opened_section: int
    reaches_surface: bool


@dataclass(eq=False)
class SectionState:
    """The log's cross-section at the end of one Section (after equilibrium).

    Attributes
    ----------
    index : int
        Section number, 0 = green log at felling.
    time : float
        Years since felling.
    positions : (N, 2) float64
        Node positions, m.
    broken : (M,) bool
        Broken springs (never un-break).
    opening : (M,) float64
        Crack width at each spring, m: current length minus free (shrunk) rest
        length for broken springs, 0 for intact ones.
    moisture : (N,) float64 or None
        Moisture content per node, fraction (None for the thesis schedule).
    mc_mean, mc_surface, mc_core : float
        Area-weighted mean moisture content, of the outer 5 % of the radius and of
        the inner 20 %, fractions.
    energy : float
        Elastic energy per metre of log, J/m.
    residual : float
        Equilibrium residual reached: max nodal force imbalance divided by the
        typical spring force (dimensionless).
    n_solves, n_breaks : int
        Equilibrium solves and spring breaks this Section took.
    seconds : float
        Wall time spent on this Section.
    n_tooth_steps : int
        Softening tooth steps this Section took (cohesive springs; 0 if brittle).
    n_softening : int
        Springs softening at the end of this Section: past their strength, not
        yet broken (the cracks' process zones).
    n_steps : int
        Mechanical steps this Section was solved in
        (:func:`woodgen.simulation.run.mechanical_steps`).
    cracks : list[Crack] or None
        Cracks open at this Section (the cracks stage's, :func:`woodgen.simulation.cracks.classify`;
        None before it ran).
    """

    index: int
    time: float
    positions: np.ndarray
    broken: np.ndarray
    opening: np.ndarray
    moisture: np.ndarray | None
    mc_mean: float
    mc_surface: float
    mc_core: float
    energy: float
    residual: float
    n_solves: int
    n_breaks: int
    seconds: float = 0.0
    n_tooth_steps: int = 0
    n_softening: int = 0
    n_steps: int = 0
    cracks: list | None = field(default_factory=list)

    def summary(self) -> dict:
        """Plain-JSON per-Section summary (the CLI's ``--json`` rows)."""
        counts = {k: 0 for k in CRACK_KINDS}
        for c in self.cracks:
            counts[c.kind] += 1
        widest = max((float(c.width.max()) for c in self.cracks if len(c.width)), default=0.0)
        return {
            "section": self.index, "time_years": round(self.time, 6),
            "broken_springs": int(self.broken.sum()), "cracks": counts,
            "crack_length_m": round(sum(c.length for c in self.cracks), 6),
            "widest_opening_mm": round(widest * 1e3, 4),
            "mean_moisture_pct": round(self.mc_mean * 100, 3),
            "energy_j_per_m": self.energy, "residual": self.residual,
            "solves": self.n_solves, "breaks": self.n_breaks, "tooth_steps": self.n_tooth_steps,
            "softening_springs": self.n_softening, "mechanical_steps": self.n_steps,
            "seconds": round(self.seconds, 4),
        }


@dataclass(eq=False)
class SimulationResult:
    """Everything :func:`woodgen.simulate` produces.

    ``states[k]`` is Section k (``states[0]`` the green log, time 0).
    ``cracks`` are the cracks of the last Section (each with its opening Section);
    ``break_section[m]`` is the Section spring m broke in, -1 if never.
    ``solver_stats`` counts the solver's work (solves, CG iterations, applications
    of the factor, corrections, projections, refactorisations, local updates);
    ``timings`` is where the wall time went, in seconds by kind of work
    (:func:`woodgen.simulation.run.run_timings`), which varies from run to run and is
    written to no output.
    """

    spec: object
    lattice: Lattice
    states: list
    break_section: np.ndarray
    tolerance: float
    seconds: float = 0.0
    solver_stats: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)

    @property
    def cracks(self) -> list:
        return self.states[-1].cracks

    def summary(self) -> dict:
        return {
            "nodes": self.lattice.n_nodes, "springs": self.lattice.n_springs,
            "rings": self.lattice.n_rings, "tolerance": self.tolerance,
            "seconds": round(self.seconds, 3),
            "sections": [s.summary() for s in self.states],
        }
