"""The drying and cracking simulation: a log's cross-section through Sections.

Pipeline of one run (:func:`simulate`)::

    lattice -> for each Section, for each of its mechanical steps:
                   moisture (or thesis shrink) -> free strains
                   -> equilibrium solve -> break overstressed springs, re-solve, ...
                   -> mechano-sorptive creep
            -> cracks -> SectionState

Time steps
----------
Sections are the output: one recorded state each. With the moisture schedule a
Section longer than :data:`MECH_STEP_DAYS` (a month) is solved and cracked at
several equal mechanical steps (:func:`mechanical_steps`: three for the default
24 Sections over 5 years), so the seasonal cycle's peaks are not stepped over and
the number of Sections changes the physics little: 12 Sections over 5 years are
the same 60 monthly steps as 60 Sections, state for state (tested), and the
default hinoki at 10,000 nodes (seeds 1-5) gives a mean 1.25 m of cracks with 24
Sections and 1.30 m with 120 (15-day steps); with one step a Section and backward
Euler creep it was 1.03 and 1.26 m (``benchmarks/bench_simulation.py --only sections``). The thesis schedule takes one step a Section.

Mechanics
---------
Linearised small-displacement spring lattice (strains stay below 10 %). Spring s
joins nodes i, j with green length ``L0`` and unit rest direction ``n`` (i to j);
its elongation is ``ext = n . (u_j - u_i)`` for nodal displacements ``u``, its free
elongation ``g = -eps_shrink L0 + c`` (shrinkage, plus creep ``c``), its tension
``k (ext - g)`` with ``k`` the lattice's spring constant per metre of log (N/m per
m). Equilibrium ``B^T k (B u - g) = 0`` is the sparse symmetric system
``K u = B^T k g``. Rigid-body modes and detached fragments are regularised by a
weak grounding spring on every node, ``REGULARISATION * 12 * mean(k)`` (3e-7:
keeps loose fragments from drifting; it displaces a homothetic shrink by < 1e-3
of itself); the load is self-equilibrated, so no rigid motion is excited: the
section shrinks about the mean of its node positions.

Solver: conjugate gradients, warm-started from the previous solution, deflated
by the recycled directions (:data:`DEFLATE`, :meth:`EquilibriumSolver.solve`) and
preconditioned up to :data:`woodgen._linalg.DIRECT_MAX_NODES` nodes by a sparse Cholesky factor
(CHOLMOD via kvxopt; the ordering and symbolic analysis once per lattice,
numeric refactorisations after) of a recent stiffness matrix, above it by pyamg
smoothed-aggregation multigrid (2x2 blocks, the three rigid modes as near-null
space). Creep softens the springs a little every Section and breaks remove a few,
so the old factor (or hierarchy) stays an excellent preconditioner. It is
rebuilt only when stale (:meth:`EquilibriumSolver.stale`), checked at the start
of each Section and before each verification solve in its break loop: a factor
once the CG iterations it has cost beyond a fresh one's add up to a
refactorisation, or once stiffness drops worth :data:`REFACTOR_BREAKS` intact springs
(breaks, softening teeth) have accumulated since it
(counted in iterations and springs, so results do not depend on load), a
hierarchy once CG's iterations per decade of residual have grown 1.5x.
The stopping rule is the thesis's eq. (4.5) made relative: the largest nodal force
imbalance divided by the typical spring force ``F_typ`` (the median force at which
a spring breaks, ``k * break_strain * L0``) must be below :data:`TOLERANCE`; the
value reached is recorded per Section. ``woodgen._kernels.relax_explicit`` is the
plain explicit relaxation reference (the thesis's method); the tests show both give
the same displacements. Strength of connection uses theta = 0.02 (broken springs
leave explicit zeros that theta = 0 would aggregate across), the smoother is
degree-2 Chebyshev, the coarse solver splu; pyamg's random spectral-radius start
vectors are seeded, and numpy's OpenBLAS runs on one thread during a run, so
results are identical for the same seed whatever the thread count.

Breaking (eq. 4.6): a spring breaks when its stress reaches its strength, i.e. its
elastic strain ``(ext - g) / (L0 + g)`` (times ``k_eff / k``, see creep) reaches its
break strain. Within a mechanical step the load is ramped from the previous free
elongations (lam = 0) to the new ones (lam = 1). The ramp starts from the previous
step's equilibrium ``u``. The step's creep makes its stiffness ``k psi`` (see
creep), which leaves a nodal imbalance ``f0`` at ``u``; the ramp's load is
``B^T k psi (g_prev + lam dg) + (1 - lam) f0``, so ``u`` is its equilibrium at
lam = 0 and the step's own load is reached at lam = 1: creep's redistribution of
stress comes in with the drying, over the step. Up to the ninth session the
ramp started from the equilibrium of ``g_prev`` at the new stiffness
(:data:`RAMP_START_SOLVE`), one more solve per breaking step, with the
redistribution all at its start; measured, the same crack statistics (10,000
nodes x 24 Sections, seeds 1-6, then / now: 566 / 559 broken springs, 1.31 /
1.30 m of cracks, top-8 share 0.65 / 0.67, radial 0.79 / 0.79; 20,000 x 24, seeds
1-4: 631 / 635, 1.14 / 1.14 m, 0.76 / 0.76; tested) with fewer applications of
the factor (10,000: 556 -> 463; 20,000: 608 -> 501; 50,000 x 60, seed 1: 628 ->
473, with 191 -> 127 solves). By linearity the displacement is
``u_a + (lam - lam_a) du`` between events, so the next break event (the load level
at which the first intact spring reaches its limit) is found exactly, without
re-solving (``_kernels.next_event``; after each exact solve only the springs that
can reach their limit on the rest of the ramp are searched, ``_kernels.ramp_candidates``,
plus those a later local update brings within reach, ``_kernels.refresh_candidates``:
the same result as searching all, tested). The search reads each candidate's
cached ratio and its rate per unit load, refreshed only where a local update
changed the displacements; the next event is the minimum of a segment tree over
the load levels at which candidates reach their limit (``_kernels.event_queue``),
and the load advances lazily: each node keeps the
level it was last brought to, and only the nodes a local update reads are
brought up (``_kernels.advance_nodes``), so an event costs nothing in proportion
to the lattice (at 1,000,000 nodes advancing the whole field and recomputing
every candidate's ratio per event took 80 % of the run).
There that spring breaks (ties break together), the state is updated
locally (:data:`PATCH_SWEEPS` block Gauss-Seidel sweeps over the nodes within
:func:`patch_depth` hops, ``_kernels.relax_patch_pair``: the redistribution around a
break is local), and if springs are then over their limit at that fixed load (an
avalanche) the batch rule breaks every spring with
``ratio >= max(1, BATCH_Q * max ratio)`` per update. When the ramp reaches lam = 1
the state is first corrected globally by one application of the preconditioner
(:meth:`EquilibriumSolver.correct`: the local patches miss the long-range part of
a redistribution), springs then over their limit break at that fixed load (batch
rule, local updates, another correction), and only when a correction finds none
is the state verified by one exact solve at the end load, again followed by
breaking at that load until no spring is over its limit. Each correction is
first an approximate one, with no factor solve (:meth:`EquilibriumSolver.project`:
the Galerkin projection on the last :data:`RECYCLE_VECTORS` exact global updates,
whose images under K are kept current by rank-one updates), and only when that
finds nothing an exact one: the waves of an avalanche are found at the crack tips
that just stepped, but their stress depends on the opening of the whole crack,
which opens much as it did in the last exact updates. At 50,000 nodes x 60
Sections this replaces 721 exact corrections by 242 and 983 projections (solves
205 -> 183, refactorisations 40 -> 36), 60.8 -> 52.0 s CPU, with the same crack
statistics (tested: means over four seeds). The corrections halve
the exact solves and refactorisations (measured at 50,000 nodes x 60 Sections:
461 -> 197 solves, 119 -> 41 refactorisations, 69 -> 58 CPU s) and leave the
crack statistics as they were (10,000 nodes x 24 Sections, seeds 1-6, means
without / with: 438 / 443 broken springs, 1.04 / 1.04 m of cracks, top-8 share
0.75 / 0.75, radial 0.79 / 0.80, sapwood/heartwood 6.0 / 5.8, measured with one
step a Section and backward-Euler creep; now, 4,000 nodes x 12 Sections, seeds 1-4:
310 / 312 broken springs, 1.15 / 1.14 m, 222 / 145 exact solves; tested).
``BATCH_Q = 1`` is one at a time; the tests show the batch rule gives the same
crack statistics. A broken spring carries nothing, in tension or compression (no
crack-face contact).

Softening (``spec.fracture = 'cohesive'``, the default with the moisture schedule):
a spring reaching its strength does not break but steps to the next tooth of its
sawtooth (:mod:`woodgen.softening`): a lower stiffness and a larger elongation at
its next peak, so that the work to break it is the species' fracture energy times
its facet, whatever the lattice spacing. A tooth step is an event like a break
(same search, same local update, counted by its stiffness drop for the refactor
rule); the spring breaks (a crack, carrying nothing) after its last tooth. With
``'brittle'`` (the thesis schedule's default) every spring has one tooth.

Free strain
-----------
Per spring, ``eps = (eps_R cos^2 theta + eps_T sin^2 theta) * f_wood``, theta the
angle to the local radial direction, ``f_wood`` the earlywood/latewood factor (mean
of its nodes): earlywood shrinks more than latewood (METHOD.md), with
:data:`LATEWOOD_SHRINK` = 0.9 and the earlywood factor chosen so the ring
average is 1 (the species' figure is a whole-wood figure).

- ``moisture`` schedule: ``eps_R/T = alpha_R/T * max(0, FSP - MC) / FSP``, MC per
  spring the mean of its two nodes, from :class:`woodgen.moisture.MoistureField`.
  Moisture is one-way coupled (cracks do not change the drying), so every step's
  field is computed ahead, by default in a second process
  (:class:`woodgen.moisture.DryingSchedule`; the same fields to the bit).
- ``thesis`` schedule: rest lengths shrink as ``r(t) = R^(t/T)`` (eq. 4.3) per
  spring, ``T`` one Section, ``R`` chosen per spring so the final shrinkage equals
  what the moisture schedule reaches at the climate's mean EMC,
  ``alpha (FSP - EMC) / FSP``; i.e. ``eps(t) = 1 - (1 - eps_final)^(t / years)``.
  Uniform over the section (no moisture gradient), like the thesis.

Mechano-sorptive creep
----------------------
Real wood relaxes drying stress by mechano-sorptive creep: creep strain grows in
proportion to stress and to the magnitude of moisture change below the FSP
(Ranta-Maunus 1975; Hanhijarvi 1995; Svensson & Toratti 2002). Per mechanical step, each
intact spring's free length creeps towards its current length: its elastic
elongation ``e`` relaxes as ``de/dt = de_free/dt - (a / T) e`` over the step of
length T, ``a = MECHANOSORPTIVE * |dMC|`` with ``dMC`` the change of its
(below-FSP) moisture content over the step. Integrated exactly for a constant
rate (:func:`creep_factors`, :data:`CREEP_SCHEME` 'exponential'), the step's
load increment acts on the stiffness ``psi k``, ``psi = (1 - exp(-a)) / a``, and the
elastic elongation ``e0`` the step starts with relaxes to ``exp(-a) e0``: the free
elongation moves by ``(1 - exp(-a) / psi) e0`` and, after equilibrium, the creep
is what leaves the stress ``psi k (ext - g)`` as elastic elongation. This is second
order in the step length (tested: without breaks, one step a Section, the elastic
energy's error falls 3.6x from 12 to 24 Sections). Backward Euler ('implicit', used before,
``psi = phi = 1 / (1 + a)``) is first order: it relaxes the whole increment
as if it had been there from the step's start, so fewer, longer steps relaxed
more and cracked less (default hinoki at 10,000 nodes, seeds 1-5, one step a
Section, mean crack length with 24 / 120 Sections: 1.03 / 1.26 m implicit,
1.17 / 1.30 m exponential). Most of the rest was the load's sampling (without
creep 1.78 / 1.98 m), which the monthly mechanical steps remove.
A spring that has begun to soften (a crack's process zone) does not creep. The coefficient stands
for ``m E`` of the mechano-sorptive compliance m (about 0.2-0.5 per MPa per unit
MC perpendicular to the grain) times E_T (~0.4 GPa), i.e. 80-200; the default,
20, is calibrated, not measured: with the wood's fracture energy (cohesive
springs) and 60 a default 0.3 m hinoki hardly checks in 5 years (3 broken springs
at 10k nodes), where real logs show a few main checks. The linear law has no
limit and no recovery of mechano-sorptive strain on re-wetting, both of which
real wood has, so it over-relaxes; the low coefficient stands in for that. The
thesis schedule has no moisture and no creep.

Mechanical and moisture solver figures: see ``benchmarks/bench_simulation.py``.

Memory
------
``SectionState.positions`` and ``.opening`` are float64 up to
:data:`FLOAT32_ABOVE` nodes and float32 above it (a 1,000,000-node run with 120
Sections would otherwise keep ~3 GB of history); ``moisture`` likewise.
"""

from __future__ import annotations

import contextlib
import math
import time
from typing import Callable

import numpy as np
import pyamg

from . import _kernels as K
from . import _linalg as LA
from . import softening as SW
from .cracks import CrackTracker
from .errors import WoodgenError
from .lattice import Lattice, lattice_for
from .moisture import DryingSchedule, MoistureField, use_process, zone_means
from .states import SectionState, SimulationResult

#: Equilibrium tolerance: max nodal force imbalance / typical spring force.
TOLERANCE = 5e-3
#: Batch-breaking fraction (1 = one at a time).
BATCH_Q = 0.9
#: Diagonal regularisation relative to the mean diagonal stiffness.
REGULARISATION = 3e-7
#: Latewood shrinkage factor (earlywood factor follows from the ring average = 1).
LATEWOOD_SHRINK = 0.9
#: Mechano-sorptive relaxation coefficient, per unit moisture-content change
#: (calibrated: module docstring, "Mechano-sorptive creep").
MECHANOSORPTIVE = 20.0
#: Longest moisture sub-step, days (backward Euler): a mechanical step is split
#: into ceil(step length / this) sub-steps, 2 for the default 5 years in 24 Sections
#: (three 25-day steps a Section), 2 for 60 Sections, 1 for 120.
MOISTURE_SUBSTEP_DAYS = 20.0
#: Longest mechanical step, days (moisture schedule): a Section longer than this is
#: solved and cracked at ceil(Section length / this) equal steps and recorded at its
#: end (mechanical_steps), so the seasonal cycle is resolved (12 steps a year) and
#: the number of Sections samples the output without changing the physics much.
#: 60 Sections over 5 years are one step each; the default 24, three.
MECH_STEP_DAYS = 365.25 / 12
#: Above this node count, per-Section arrays are stored as float32.
FLOAT32_ABOVE = 300_000
#: Local update after each break event: block Gauss-Seidel sweeps (each a forward
#: and a backward pass) over the nodes within :func:`patch_depth` lattice hops:
#: PATCH_DEPTH up to PATCH_FINE_ABOVE nodes, PATCH_DEPTH_FINE above. A finer
#: lattice resolves the crack tip's process zone with more springs, so it wants
#: a deeper patch. Measured (ninth session):
#: - 50,000 x 60: depth 7 (a median 230 nodes) against 10 (447): 29.9 against
#:   34.3 s, 233 exact and 955 approximate corrections against 242 and 983;
#:   depths 4-6 took 30.7-31.5 s (more corrections), fewer sweeps were slower.
#: - The same crack statistics with depth 7 as with 10: 10,000 x 24, seeds 1-6:
#:   566 / 566 broken springs, 1.31 / 1.33 m of cracks, top-8 share 0.65 / 0.68;
#:   20,000 x 24, seeds 1-4: 631 / 637, 1.14 / 1.14 m, 0.76 / 0.78 (12.1 against
#:   14.0 s).
#: - 200,000 x 120: depth 7 took 432 s against 359 s with 10 (1,189 exact
#:   corrections against 848), and depth 20 was slower than 10 too (seventh
#:   session, first 20 Sections: 266 against 189 s).
PATCH_DEPTH = 7
PATCH_DEPTH_FINE = 10
PATCH_FINE_ABOVE = 100_000
PATCH_SWEEPS = 6
#: Rebuild the AMG hierarchy when CG needs this many times the iterations per
#: decade of residual it needed after the last build (EquilibriumSolver.stale).
STALE_FACTOR = 1.5
#: A numeric Cholesky refactorisation costs about this many preconditioned CG
#: iterations up to 200k nodes, and REFACTOR_ITERATIONS * (nodes / 200k)^0.4 above
#: (measured refactorisation vs solve: 0.016 s / 1.6 ms = 10 at 10k nodes, 0.13 s /
#: 16 ms = 8 at 50k, 0.89 s / 78 ms = 11 at 200k, 8.8 s / 0.48 s = 18 at 1M).
REFACTOR_ITERATIONS = 10
#: ...or once stiffness drops worth this many intact springs (breaks and softening
#: teeth) have accumulated since the factor (EquilibriumSolver.stale, .changed;
#: scaled like REFACTOR_ITERATIONS above 200k nodes).
REFACTOR_BREAKS = 10
#: A spring whose stress/strength ratio stays below 1 - CANDIDATE_MARGIN over the
#: rest of a load ramp (it is linear in the load level) is left out of the break
#: event search until a local update changes its neighbourhood.
CANDIDATE_MARGIN = 1e-6
#: Safety cap on solve/break rounds per Section, beyond the natural bound: every
#: round steps a spring's tooth (or breaks it) or runs a quick correction or an
#: exact verification; a correction is followed by a step or a verification, a
#: verification by a step or the end, so a Section takes at most 3 * (teeth left
#: on intact springs) + 2 rounds.
MAX_ROUNDS = 5000
#: At the end load, after local updates: one preconditioned correction
#: (EquilibriumSolver.correct) before each exact verification solve, stepping
#: whatever it finds over its limit (module docstring, "Breaking").
QUICK_CORRECTION = True
#: Recycled directions of the approximate corrections (EquilibriumSolver.project):
#: the last this many exact global updates (corrections and solves); 0 = every
#: correction is an exact one.
RECYCLE_VECTORS = 8
#: How a breaking step's load ramp starts (module docstring, "Breaking"): False
#: (default) from the previous equilibrium itself, the nodal imbalance that the
#: step's creep leaves there ramped out with the load; True from the equilibrium
#: of the start load at the step's stiffness, one more solve (before the tenth
#: session; kept to show both give the same crack statistics, tested).
RAMP_START_SOLVE = False
#: CG deflated by the recycled directions (EquilibriumSolver.solve): their span is
#: solved exactly (Galerkin) at the start and kept out of every search
#: direction (K-orthogonal to it), so the eigenvalues the breaks since the last
#: factorisation add, whose eigenvectors the recent exact updates span well, no
#: longer cost iterations. False: plain preconditioned CG (before the tenth
#: session).
DEFLATE = True


#: Strength of connection theta = 0.02: broken springs leave explicit zeros in the
#: matrix, which theta = 0 would count as strong and aggregate across cracks
#: (measured on a cracked 5k lattice: 53 -> 40 CG iterations to 1e-8; intact: 18).
#: AMG smoother: degree-2 Chebyshev (measured at 50k nodes: 12 CG iterations to
#: 1e-6 at 17 ms per V-cycle, vs 9 at 156 ms with block Gauss-Seidel).
_SMOOTHER = ("chebyshev", {"degree": 2})


class EquilibriumSolver:
    """Preconditioned CG for the lattice's equilibrium (module docstring): a sparse
    Cholesky factor of a recent matrix up to DIRECT_MAX_NODES nodes (or when
    ``direct`` is True), smoothed-aggregation AMG above (or when it is False).

    Parameters
    ----------
    lattice : Lattice
    tolerance : float
        Relative residual to reach (max nodal force / ``f_typ``).
    direct : bool, optional
        Force the Cholesky (True) or AMG (False) preconditioner; default by size.
    """

    def __init__(self, lattice: Lattice, tolerance: float = TOLERANCE, direct: bool | None = None):
        self.lattice = lattice
        self.direct = LA.use_direct(lattice.n_nodes) if direct is None else bool(direct)
        self.refactor_iterations = REFACTOR_ITERATIONS * max(1.0, (lattice.n_nodes / 200_000) ** 0.4)
        # a break costs about the same extra iterations at any size; a refactor
        # costs more solves on a bigger lattice
        self.refactor_breaks = REFACTOR_BREAKS * self.refactor_iterations / REFACTOR_ITERATIONS
        self.springs = lattice.springs
        d = lattice.positions[lattice.springs[:, 1]] - lattice.positions[lattice.springs[:, 0]]
        self.n = d / lattice.rest_length[:, None]
        self.pattern = K.StiffnessPattern(lattice.springs, self.n, lattice.n_nodes)
        self.f_typ = float(np.median(lattice.stiffness * lattice.break_strain * lattice.rest_length))
        self.tolerance = tolerance
        self.reg = REGULARISATION * 2.0 * float(lattice.stiffness.mean()) * 6.0
        p = lattice.positions - lattice.positions.mean(axis=0)
        nn = lattice.n_nodes
        b = np.zeros((2 * nn, 3))
        b[0::2, 0] = 1.0
        b[1::2, 1] = 1.0
        b[0::2, 2] = -p[:, 1]
        b[1::2, 2] = p[:, 0]
        self.near_null = b
        self._prec = None  # CholeskyPreconditioner, or pyamg's V-cycle operator
        self._k_matrix = None  # spring constants of the last set_stiffness
        self._matrix = None
        self.n_builds = 0
        self.iterations = 0
        self.applications = 0  # applications of the preconditioner (solves, corrections)
        # CG iterations per decade of residual reduction: of the first solve after
        # the last AMG build, and of the latest solve (see :meth:`stale`)
        self._rate_built = None
        self._rate_last = None
        self._excess = 0  # CG iterations beyond one per solve since the last factor
        self._events_built = 0  # stiffness events (breaks, softening steps) at the last factor
        self.events = 0  # stiffness events so far (:meth:`changed`)
        self.corrections = 0  # :meth:`correct` calls
        self.projections = 0  # :meth:`project` calls
        # wall seconds by kind of work (:meth:`timings`): applications of the
        # factor or hierarchy, (re)builds, and the global vector work of solves,
        # corrections and projections around them
        self.seconds = {"factor applications": 0.0, "first analysis": 0.0, "refactorisations": 0.0,
                        "global updates": 0.0}
        # recycled directions (:meth:`project`): unit rows W, their images K W at
        # the stiffness k_ref, and the Gram matrix G = W K W^T; a ring of
        # RECYCLE_VECTORS, _nw filled, the next one written at _next
        self.recycle = int(RECYCLE_VECTORS)
        self._W = np.zeros((self.recycle, 2 * nn))
        self._AW = np.zeros((self.recycle, 2 * nn))
        self._G = np.zeros((self.recycle, self.recycle))
        self._nw = 0
        self._next = 0
        self._k_ref = None
        self._g0 = np.zeros(lattice.n_springs)

    def set_stiffness(self, k: np.ndarray, rebuild: bool) -> None:
        """Take the spring constants k as the system's (:attr:`matrix`, assembled
        on demand); rebuild the preconditioner if asked (or if there is none): a
        numeric refactorisation of the Cholesky factor (the first build also
        analyses the pattern), or a new AMG hierarchy."""
        self._k_matrix = np.array(k, dtype=np.float64)  # the caller may change k later
        self._matrix = None  # assembled on demand (:attr:`matrix`)
        if rebuild or self._prec is None:
            t0 = time.perf_counter()
            try:
                self._build(k)
            finally:
                kind = "refactorisations" if self.n_builds > 1 else "first analysis"
                self.seconds[kind] += time.perf_counter() - t0

    def _build(self, k: np.ndarray) -> None:
        """A new factor (refactorisation) or AMG hierarchy for the spring constants k."""
        self.n_builds += 1
        self._rate_built = None
        self._excess = 0
        self._events_built = self.events
        if self.direct:
            if self._prec is None:
                self._prec = LA.CholeskyPreconditioner(self.matrix, block=2)
            else:  # same pattern: numeric refactorisation only
                self._prec.refactor(self.matrix)
            return
        a = self.pattern.assemble(k, self.reg)  # BSR: AMG aggregates 2x2 blocks
        ml = LA.seeded(pyamg.smoothed_aggregation_solver,
            a, B=self.near_null, symmetry="symmetric", strength=("symmetric", {"theta": 0.02}),
            max_coarse=1000, coarse_solver="splu",
            presmoother=_SMOOTHER, postsmoother=_SMOOTHER)
        # CSR, not BSR: scipy's 2x2-block matvec is slower than the scalar
        # one (measured at 50k nodes: 1.6 vs 1.0 ms), and the Chebyshev
        # smoother only multiplies
        for lvl in ml.levels:
            for name in ("A", "P", "R"):
                if hasattr(lvl, name):
                    setattr(lvl, name, getattr(lvl, name).tocsr())
        self._prec = ml.aspreconditioner(cycle="V")

    @property
    def matrix(self):
        """K (CSR) for the spring constants of the last :meth:`set_stiffness`,
        assembled on first use: the solves and corrections apply K matrix-free
        (:meth:`imbalance`) for the constants they are given, so only a
        refactorisation needs it assembled (the SuperLU fallback assembles its own)."""
        if self._matrix is None and self._k_matrix is not None:
            self._matrix = self.pattern.assemble_csr(self._k_matrix, self.reg)
        return self._matrix

    def stale(self) -> bool:
        """True when the preconditioner, built for an earlier (less cracked, stiffer)
        lattice, should be rebuilt. Cholesky factor: see below. AMG: when CG needs
        STALE_FACTOR times the iterations per decade of residual that it needed
        just after the build (rebuilding costs about 30 V-cycles)."""
        if self._prec is None:
            return True
        if self.direct:
            # A factor of the current matrix solves in one iteration; with an older
            # one every solve costs extra iterations. Refactor once the extra
            # iterations since the build add up to what a factorisation costs (the
            # ski-rental rule: never more than twice the best choice in hindsight).
            # Counted in iterations, not seconds, so the choice, and the result,
            # do not depend on the machine's load.
            # The next solve can also be foreseen: each spring broken since the
            # factor adds an eigenvalue outlier CG must resolve (measured at 50k
            # nodes: ~25 new breaks cost 8-20 extra iterations a solve, more than
            # a refactorisation), so refactor once stiffness drops worth
            # REFACTOR_BREAKS intact springs (breaks and softening teeth,
            # :meth:`changed`) have accumulated.
            return (self._excess > self.refactor_iterations
                    or self.events - self._events_built >= self.refactor_breaks)
        if self._rate_built is None:
            return False
        return self._rate_last > STALE_FACTOR * self._rate_built + 1.0

    def changed(self, n: float) -> None:
        """Add stiffness drops to the run's tally (:meth:`stale` compares it with its
        value at the last factorisation), ``n`` in intact springs' worth: the sum
        over the springs that broke or stepped down a softening tooth of their
        stiffness drop over their intact stiffness."""
        self.events += float(n)

    def imbalance(self, u: np.ndarray, k: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Net force on every node, (N, 2), N/m: the springs ``k`` at free
        elongations ``g`` plus the weak grounding springs (``reg``) that hold
        detached fragments; ``b - K u`` of the system solved, matrix-free."""
        return K.nodal_imbalance(u, self.springs, self.n, k, g, self.reg)

    def residual(self, u: np.ndarray, k: np.ndarray, g: np.ndarray) -> float:
        """Relative residual: max |nodal force| / f_typ of the system solved
        (:meth:`imbalance`). Leaving the grounding force ``reg * u`` out made the
        residual of an exact solve grow with the shrinkage displacement (0.006 at
        15k nodes, above the tolerance, with a direct solve), so it is part of the
        balance."""
        f = self.imbalance(u, k, g)
        return K.max_norm(f) / self.f_typ

    def solve(self, k: np.ndarray, g: np.ndarray, u0: np.ndarray,
              max_iter: int | None = None) -> tuple[np.ndarray, float]:
        """Solve ``K u = B^T k g`` from the start ``u0`` (N, 2); returns (u, residual).

        ``max_iter`` caps the CG iterations (an inexact update; the residual
        returned is then NaN, not computed).

        With :data:`DEFLATE`, deflated CG (Saad, Yeung, Erhel & Guyomarc'h 2000) on
        the recycled directions W (:meth:`project`): the start is corrected by the
        Galerkin projection on W, and every search direction is made K-orthogonal
        to W (``p -= W^T (W K W^T)^+ (K W) z``), a few dot products with the images
        K W kept current. The breaks since the last factorisation each add an
        eigenvalue that CG must otherwise resolve with an iteration, and the
        recent exact updates span their eigenvectors well. Measured, means over
        seeds: 10,000 x 24, seeds 1-6, 463 -> 402 applications of the factor,
        the same crack statistics (559 / 564 broken springs, 1.30 / 1.29 m);
        20,000 x 24, seeds 1-4, 501 -> 442 (635 / 644, 1.14 / 1.16 m). Deflating
        only the start (a projected first guess) gained nothing (seventh session)."""
        t_in, a_in = time.perf_counter(), self.seconds["factor applications"]
        x = u0.ravel().copy()
        f_abs = 0.5 * self.tolerance * self.f_typ  # aim below the tolerance
        budget = 2000 if max_iter is None else max_iter
        it0 = self.iterations
        r0 = None
        defl = DEFLATE and self.can_project()
        if defl:  # the recycled directions W, their images K W, the inverse of W K W^T
            W, AW, G = self._recycled(k)
            Ep = np.linalg.pinv(G, rcond=1e-10)
        for _restart in range(20 if max_iter is None else 1):
            r = self.imbalance(x.reshape(-1, 2), k, g).ravel()  # b - K x, matrix-free
            rn = _nodal_max(r)
            if r0 is None:
                r0 = rn
            if rn <= f_abs:
                break
            if defl:  # the start's error in the span of W, removed exactly
                x += W.T @ (Ep @ (W @ r))
                r = self.imbalance(x.reshape(-1, 2), k, g).ravel()
                if _nodal_max(r) <= f_abs:
                    break
            z = self._apply(r)
            p = z.copy()
            if defl:  # search directions K-orthogonal to W
                p -= W.T @ (Ep @ (AW @ z))
            rz = float(r @ z)
            for _ in range(budget):
                ap = self._kmul(k, p)
                alpha = rz / float(p @ ap)
                x += alpha * p
                r -= alpha * ap
                self.iterations += 1
                if _nodal_max(r) <= f_abs:
                    break
                z = self._apply(r)
                rz_new = float(r @ z)
                p *= rz_new / rz
                p += z
                if defl:
                    p -= W.T @ (Ep @ (AW @ z))
                rz = rz_new
        u = x.reshape(-1, 2)
        self._push(x - u0.ravel(), k)
        its = self.iterations - it0
        self._excess += max(its - 1, 0)
        if its >= 3 and r0 > 0.0:
            decades = max(np.log10(r0 / max(_nodal_max(r), 1e-300)), 0.5)
            self._rate_last = its / decades
            if self._rate_built is None:
                self._rate_built = self._rate_last
        if max_iter is not None:
            self._global_time(t_in, a_in)
            return u, float("nan")
        res = self.residual(u, k, g)
        self._global_time(t_in, a_in)
        return u, res


    def correct(self, k: np.ndarray, g: np.ndarray, u0: np.ndarray) -> np.ndarray:
        """One preconditioned correction of ``u0`` (N, 2): ``u0 + P (b - K u0)``
        with P the current factor or hierarchy, a cheap global update between the
        local ones (it carries the long-range part of a redistribution, which the
        local patches miss). Not a solve: no tolerance is checked. Matrix-free: the
        residual ``b - K u0`` is the nodal force imbalance (springs ``k`` at free
        elongations ``g`` plus grounding), so ``K`` need not be assembled for the
        current stiffness (assembly took 20 % of a 200k-node run when it was)."""
        t0, a0 = time.perf_counter(), self.seconds["factor applications"]
        d = self._apply(self.imbalance(u0, k, g).ravel())
        self._push(d, k)
        self.corrections += 1
        self._global_time(t0, a0)
        return (u0.ravel() + d).reshape(-1, 2)

    def _apply(self, r: np.ndarray) -> np.ndarray:
        """One application of the preconditioner (factor solve or V-cycle), counted
        and timed."""
        t0 = time.perf_counter()
        z = self._prec @ r
        self.applications += 1
        self.seconds["factor applications"] += time.perf_counter() - t0
        return z

    def _global_time(self, t0: float, a0: float) -> None:
        """Add the time since t0, less the factor applications since then (their
        total was a0 at t0), to the global updates' share."""
        self.seconds["global updates"] += (time.perf_counter() - t0) - (self.seconds["factor applications"] - a0)

    def timings(self) -> dict:
        """Wall seconds by kind of work so far: ``factor applications`` (solves with
        the factor, or V-cycles), ``first analysis`` (ordering, symbolic analysis
        and first factorisation), ``refactorisations`` (assembly and numeric
        factorisation, or new hierarchies) and ``global updates`` (everything else
        in the solves, corrections and projections: residuals, products with K,
        the recycled directions)."""
        return dict(self.seconds)

    def can_project(self) -> bool:
        """True when :meth:`project` has directions to work with (two or more)."""
        return self.recycle > 0 and self._nw >= 2

    def project(self, k: np.ndarray, g: np.ndarray, u0: np.ndarray) -> np.ndarray:
        """An approximate correction of ``u0`` (N, 2), with no factor solve: the
        Galerkin projection of the correction on the recycled directions W (the
        last :data:`RECYCLE_VECTORS` exact global updates, :meth:`correct` and
        :meth:`solve`), ``u0 + W^T y`` with ``(W K W^T) y = W (b - K u0)``: the best
        update within their span in the energy norm.

        Why it works: the waves of an avalanche are found near the crack tips
        that just stepped (81 % of the springs a correction finds lie within 3
        hops of them), but their stress depends on how much the whole crack
        opens; a crack opening a little more opens much as it did in the last
        exact updates. The images ``K W`` and ``G`` are kept at the current
        stiffness by rank-one updates for the springs that changed (a full
        recomputation when many did: a new step's creep factors)."""
        t0 = time.perf_counter()
        w, _, G = self._recycled(k)
        r = self.imbalance(u0, k, g).ravel()
        y = np.linalg.lstsq(G, w @ r, rcond=1e-10)[0]
        self.projections += 1
        out = (u0.ravel() + w.T @ y).reshape(-1, 2)
        self.seconds["global updates"] += time.perf_counter() - t0
        return out

    def _recycled(self, k: np.ndarray):
        """The recycled directions W (m, 2N), their images K W and Gram matrix
        W K W^T (m, m), brought to the stiffness k (:meth:`_sync`); views."""
        self._sync(k)
        m = self._nw
        return self._W[:m], self._AW[:m], self._G[:m, :m]

    def _kmul(self, k: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``K w`` for spring constants k (matrix-free), w and result (2N,): one
        pass over the springs (0.66 ms at 50,000 nodes against 0.97 ms for the
        assembled CSR matrix, measured)."""
        f = self.imbalance(w.reshape(-1, 2), k, self._g0).ravel()
        np.negative(f, out=f)
        return f

    def _sync(self, k: np.ndarray) -> None:
        """Bring the recycled images K W and G to the stiffness k: rank-one
        updates ``dk_s b_s (b_s . w)`` for the springs whose constant changed, or
        a full recomputation when more than 2 % did."""
        if self._k_ref is None or self._nw == 0:
            return
        changed = K.changed_indices(k, self._k_ref)
        if len(changed) == 0:
            return
        m = self._nw
        w, aw = self._W[:m], self._AW[:m]
        if len(changed) > max(64, len(k) // 50):
            for a in range(m):
                aw[a] = self._kmul(k, w[a])
            self._G[:m, :m] = w @ aw.T
            self._k_ref = k.copy()
            return
        dk = k[changed] - self._k_ref[changed]
        K.recycle_update(aw, self._G[:m, :m], w, changed, dk, self.springs, self.n)
        self._k_ref[changed] = k[changed]

    def _push(self, v: np.ndarray, k: np.ndarray) -> None:
        """Add an exact global update v (2N,) to the recycled directions
        (replacing the oldest), with its image at the stiffness k."""
        if not self.recycle:
            return
        nv = float(np.sqrt(v @ v))
        if not (nv > 0.0 and np.isfinite(nv)):
            return
        if self._k_ref is None:
            self._k_ref = k.copy()
        else:
            self._sync(k)
        a = self._next
        self._W[a] = v / nv
        self._AW[a] = self._kmul(k, self._W[a])  # k_ref is k after the sync
        m = min(self._nw + 1, self.recycle)
        row = self._W[:m] @ self._AW[a]
        self._G[:m, a] = row
        self._G[a, :m] = row
        self._nw = m
        self._next = (a + 1) % self.recycle

    def solve_direct(self, k: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, float]:
        """Sparse LU solve of the system for springs ``k`` (SuperLU): the fallback
        when CG stalls above the tolerance (nearly detached fragments make K badly
        conditioned); exact up to rounding, costlier in memory."""
        import scipy.sparse.linalg as spla

        b = K.load_vector(self.springs, self.n, k, g, self.lattice.n_nodes)
        u = spla.spsolve(self.pattern.assemble_csr(k, self.reg).tocsc(), b).reshape(-1, 2)
        return u, self.residual(u, k, g)


def patch_depth(n_nodes: int) -> int:
    """Lattice hops of the local update after a break event (PATCH_DEPTH above)."""
    return PATCH_DEPTH if n_nodes <= PATCH_FINE_ABOVE else PATCH_DEPTH_FINE


def _nodal_max(r: np.ndarray) -> float:
    return K.max_norm(r.reshape(-1, 2))


#: Creep integrator over a mechanical step: 'exponential' (default; exact for a spring
#: whose length changes at a constant rate while its moisture does) or 'implicit'
#: (backward Euler, first order: it relaxes the step's whole load increment as
#: if it had been there from the step's start).
CREEP_SCHEME = "exponential"


def creep_factors(a: np.ndarray, scheme: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mechano-sorptive relaxation over one mechanical step of ``a = MECHANOSORPTIVE * |dMC|``
    (module docstring, "Mechano-sorptive creep"): ``(psi, phi)``, the factors by which
    the step relaxes the elastic elongation it adds (``psi``) and the one it starts
    with (``phi``). Exponential: ``de/dt = de_free/dt - (a / T) e`` over a step of
    length T with ``de_free/dt`` constant gives ``e(T) = phi e(0) + psi de_free``,
    ``phi = exp(-a)``, ``psi = (1 - exp(-a)) / a`` (second order in the step length);
    implicit (backward Euler): ``phi = psi = 1 / (1 + a)``."""
    a = np.asarray(a, dtype=np.float64)
    if (scheme or CREEP_SCHEME) == "implicit":
        f = 1.0 / (1.0 + a)
        return f, f.copy()
    small = a < 1e-8
    psi = np.where(small, 1.0 - 0.5 * a, -np.expm1(-a) / np.where(small, 1.0, a))
    return psi, np.exp(-a)


def mechanical_steps(years: float, sections: int, max_days: float | None = MECH_STEP_DAYS
                     ) -> list[list[tuple[float, float, int]]]:
    """Per Section, its mechanical steps ``(t_years, fraction of the run, moisture
    sub-steps)``: ``ceil(Section length / max_days)`` equal steps (one if
    ``max_days`` is None), the last one at the Section's end; each moisture step is
    split into ``ceil(step length / MOISTURE_SUBSTEP_DAYS)`` backward-Euler
    sub-steps."""
    sec_days = years / sections * 365.25
    n_mech = 1 if max_days is None else max(1, int(np.ceil(sec_days / max_days - 1e-9)))
    n_moist = max(1, int(np.ceil(sec_days / n_mech / MOISTURE_SUBSTEP_DAYS - 1e-9)))
    # step k of n: t = years * k / n, so runs whose steps coincide (12 Sections of
    # five steps, 60 of one) compute the same times to the bit
    n = sections * n_mech
    return [[(years * k / n, k / n, n_moist) for k in range((s - 1) * n_mech + 1, s * n_mech + 1)]
            for s in range(1, sections + 1)]


def shrink_factor(lattice: Lattice, latewood_shrink: float = LATEWOOD_SHRINK) -> np.ndarray:
    """Earlywood/latewood shrinkage factor per spring (mean of its nodes), (M,);
    the node-count average is 1."""
    lwf = float(np.clip(lattice.latewood.mean(), 0.0, 0.95))
    ew = (1.0 - latewood_shrink * lwf) / (1.0 - lwf)
    f_node = np.where(lattice.latewood, latewood_shrink, ew)
    return 0.5 * (f_node[lattice.springs[:, 0]] + f_node[lattice.springs[:, 1]])


def directional_shrinkage(lattice: Lattice, alpha_r: float, alpha_t: float,
                          latewood_shrink: float = LATEWOOD_SHRINK) -> np.ndarray:
    """Full (green to oven-dry) free shrinkage per spring,
    ``(alpha_R cos^2 + alpha_T sin^2) * f_wood``, (M,) fraction."""
    c2 = lattice.cos2_theta
    return (alpha_r * c2 + alpha_t * (1.0 - c2)) * shrink_factor(lattice, latewood_shrink)


def run_timings(total: float, parts: dict) -> dict:
    """Wall seconds of a run by kind of work (``SimulationResult.timings``): the
    parts measured (the solver's, :meth:`EquilibriumSolver.timings`, and the
    simulation's: set-up, drying and creep, local updates after each event, the
    candidate searches after each global update, records), ``other`` for the
    rest and ``total``, all rounded to the millisecond."""
    out = {name: round(float(v), 3) for name, v in parts.items()}
    out["other"] = round(max(float(total) - sum(parts.values()), 0.0), 3)
    out["total"] = round(float(total), 3)
    return out


def _check_options(batch_q, tolerance, mechanosorptive, latewood_shrink, teeth, progress,
                   lattice) -> None:
    """The keyword options of :func:`simulate`, checked where they enter: a
    :class:`SpecTypeError` or :class:`SpecError` naming the option."""
    import numbers

    from .errors import SpecError, SpecTypeError

    def number(name, v, lo, hi, lo_open=True):
        if not isinstance(v, numbers.Real) or isinstance(v, bool):
            raise SpecTypeError(f"simulate: {name} must be a number, got {v!r:.40}")
        ok = math.isfinite(v) and (lo < v if lo_open else lo <= v) and v <= hi
        if not ok:
            raise SpecError(f"simulate: {name} must be in {'(' if lo_open else '['}{lo:g}, {hi:g}], "
                            f"got {v:g}")

    number("batch_q", batch_q, 0.0, 1.0)
    number("tolerance", tolerance, 0.0, 0.5)
    if mechanosorptive is not None:
        number("mechanosorptive", mechanosorptive, 0.0, 1e3, lo_open=False)
    number("latewood_shrink", latewood_shrink, 0.0, 10.0)
    if teeth is not None and (not isinstance(teeth, numbers.Integral) or isinstance(teeth, bool)
                              or not 1 <= teeth <= 1000):
        raise SpecError(f"simulate: teeth must be a whole number in [1, 1000], got {teeth!r:.40}")
    if progress is not None and not callable(progress):
        raise SpecTypeError(f"simulate: progress must be callable, got {type(progress).__name__}")
    if lattice is not None and not isinstance(lattice, Lattice):
        raise SpecTypeError(f"simulate: lattice must be a woodgen Lattice, got {type(lattice).__name__}")


def simulate(spec, progress: Callable[[int, int], None] | None = None, *,
             lattice: Lattice | None = None, batch_q: float = BATCH_Q,
             tolerance: float = TOLERANCE, mechanosorptive: float | None = None,
             latewood_shrink: float = LATEWOOD_SHRINK, teeth: int | None = None,
             moisture_process: bool | None = None) -> SimulationResult:
    """Dry and crack a log's cross-section over ``spec.years`` in ``spec.sections``
    Sections.

    Parameters
    ----------
    spec : woodgen.Spec
        Species, diameter (m), years, sections, nodes, seed, schedule, climate,
        ring_boundary_strength.
    progress : callable(section_index, n_sections), optional
        Called after each Section (1..n_sections).
    lattice : Lattice, optional
        Use this lattice instead of building one from the spec (tests).
    batch_q : float
        Batch-breaking fraction in (0, 1]; 1 breaks one spring (the most
        overstressed) per solve.
    tolerance : float
        Equilibrium tolerance (relative residual).
    mechanosorptive : float, optional
        Override :data:`MECHANOSORPTIVE` (0 disables creep).
    latewood_shrink : float
        Latewood shrinkage factor (1.0: earlywood and latewood shrink alike).
    teeth : int, optional
        Fewest softening teeth per spring (:mod:`woodgen.softening`; 1 = brittle).
        Default: ``spec.fracture`` ('cohesive': :data:`woodgen.softening.TEETH`).
    moisture_process : bool, optional
        Compute the drying (moisture schedule) in a second process while this one
        solves the mechanics (:class:`woodgen.moisture.DryingSchedule`; the same
        results to the bit). Default: :func:`woodgen.moisture.use_process`.

    Returns
    -------
    SimulationResult
        ``states[0]`` the green log, ``states[k]`` Section k (time
        ``k * years / sections``).
    """
    from .spec import require_spec

    require_spec(spec, "simulate")
    _check_options(batch_q, tolerance, mechanosorptive, latewood_shrink, teeth, progress, lattice)
    # the stack closes the moisture process however the run ends
    with LA.SingleThreadBLAS(), contextlib.ExitStack() as stack:
        return _simulate(spec, progress, lattice, batch_q, tolerance, mechanosorptive, latewood_shrink,
                         teeth, moisture_process, stack)


def _simulate(spec, progress, lattice, batch_q, tolerance, mechanosorptive, latewood_shrink, teeth,
              moisture_process, stack):
    t_start = time.perf_counter()
    sp_ = spec.resolved_species()
    if lattice is None:
        lattice = lattice_for(spec)
    n_sec = spec.sections
    nn, ms = lattice.n_nodes, lattice.n_springs
    fdt = np.float32 if nn > FLOAT32_ABOVE else np.float64
    ms_coef = MECHANOSORPTIVE if mechanosorptive is None else float(mechanosorptive)

    solver = EquilibriumSolver(lattice, tolerance)
    L0 = lattice.rest_length
    k0 = lattice.stiffness
    k = k0.copy()
    bs = lattice.break_strain
    if teeth is None:
        teeth = SW.TEETH if spec.resolved_fracture() == "cohesive" else 1
    if int(teeth) < 1:
        raise WoodgenError(f"teeth must be >= 1, got {teeth}")
    env_mu, n_teeth = SW.sawtooth(SW.work_target(lattice), int(teeth))
    stage = np.zeros(ms, dtype=np.int32)  # current tooth of each intact spring
    d_now = np.ones(ms)  # its peak elongation over the brittle one's
    n_soft = 0
    broken = np.zeros(ms, dtype=bool)
    break_section = np.full(ms, -1, dtype=np.int32)
    creep = np.zeros(ms)
    e_start = np.zeros(ms)  # elastic elongation at the start of a step (creep)
    u = np.zeros((nn, 2))
    full = directional_shrinkage(lattice, sp_.shrinkage_radial, sp_.shrinkage_tangential, latewood_shrink)
    fsp = sp_.fsp
    emc_mean, emc_amp = spec.climate_emc
    i0, i1 = lattice.springs[:, 0], lattice.springs[:, 1]

    moisture = None
    if spec.schedule == "moisture":
        moisture = MoistureField(lattice, sp_, (emc_mean, emc_amp))
        m_node = moisture.m
        mc_prev = np.minimum(0.5 * (m_node[i0] + m_node[i1]), fsp)
    else:
        final = full * max(0.0, fsp - emc_mean) / fsp

    tracker = CrackTracker(lattice)
    states = []

    def record(index, t_years, g, residual, n_solves, n_breaks, seconds, m_node, k_eff, tooth_steps=0, n_steps=0):
        ext = K.spring_extension(u, lattice.springs, solver.n)
        el = ext - g
        opening = np.where(broken, np.maximum(el, 0.0), 0.0)
        # elastic energy: stress k_eff el, elastic strain (k_eff / k) el
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(k > 0, k_eff * k_eff / np.where(k > 0, k, 1.0), 0.0)
        energy = 0.5 * float((w * el * el).sum())
        pos = lattice.positions + u
        if m_node is not None:
            mean, ms_, mc_ = zone_means(lattice, m_node)
            m_store = m_node.astype(fdt)
        else:
            mean = ms_ = mc_ = float("nan")
            m_store = None
        cracks = tracker.update(index, broken, break_section, pos, opening)
        st = SectionState(index=index, time=t_years, positions=pos.astype(fdt), broken=broken.copy(),
                          opening=opening.astype(fdt), moisture=m_store, mc_mean=mean, mc_surface=ms_,
                          mc_core=mc_, energy=energy, residual=residual, n_solves=n_solves,
                          n_breaks=n_breaks, seconds=seconds, n_tooth_steps=tooth_steps, n_steps=n_steps,
                          n_softening=int(np.count_nonzero((stage > 0) & ~broken)), cracks=cracks)
        states.append(st)

    g0 = np.zeros(ms)
    record(0, 0.0, g0, 0.0, 0, 0, 0.0, None if moisture is None else moisture.m.copy(), k)
    g_prev = np.zeros(ms)
    du = np.zeros((nn, 2))
    nptr, nspr, nnbr = K.node_spring_index(lattice.springs, nn)
    depth = patch_depth(nn)
    mark = np.zeros(nn, dtype=np.int64)
    drop_buf = np.empty(ms)  # each event's stiffness drops (K.step_springs)
    # the ramp's candidate springs (K.ramp_candidates) and their event queue:
    # cand[:n_cand], each one's position there (slot, -1 if none), cached ratio,
    # rate and levels (cf), the queue's tree and the refreshed ones (rbuf[:n_r])
    slot, cand, cf, tree, rbuf = K.event_queue(ms)
    n_r = 0
    n_cand = 0
    lam_n = np.zeros(nn)  # the load level each node of u_a is at (K.advance_nodes)
    f0 = np.zeros((nn, 2))  # nodal imbalance at the ramp's start, ramped out with the load
    stamp = 0
    n_local = 0
    steps = mechanical_steps(spec.years, n_sec, MECH_STEP_DAYS if moisture is not None else None)
    # wall seconds by kind of work outside the solver (solver.timings() has the rest)
    tim = {"set-up": 0.0, "drying and creep": 0.0, "local updates": 0.0, "candidate searches": 0.0,
           "records": 0.0}

    def search(level):
        # the ramp's candidate springs and their event queue, after a global
        # update of u_a at the load level `level` (K.ramp_candidates)
        t = time.perf_counter()
        n = K.ramp_candidates(u_a, du, lattice.springs, solver.n, g_prev, dg, level, den, broken,
                              CANDIDATE_MARGIN, slot, cand, cf, tree, rbuf, n_cand)
        tim["candidate searches"] += time.perf_counter() - t
        return n

    drying = None
    if moisture is not None:
        # the drying of every step, computed ahead in a second process when
        # asked or by default (DryingSchedule): moisture is one-way coupled
        if moisture_process is None:
            moisture_process = use_process(nn)
        drying = stack.enter_context(DryingSchedule(
            moisture, [(t, n) for section in steps for t, _, n in section], bool(moisture_process)))
    tim["set-up"] = time.perf_counter() - t_start
    for s in range(1, n_sec + 1):
        t0 = time.perf_counter()
        n_solves, n_breaks, soft_before = 0, 0, n_soft
        # the Section's mechanical steps (mechanical_steps): the state is solved and
        # cracked at each, recorded at the Section's end
        for t_years, frac, substeps in steps[s - 1]:
            t_dry = time.perf_counter()
            if moisture is not None:
                m_node = drying.next()
                mc = np.minimum(0.5 * (m_node[i0] + m_node[i1]), fsp)
                eps = full * (fsp - mc) / fsp
            else:
                m_node = None
                eps = 1.0 - (1.0 - final) ** frac
            # Mechano-sorptive creep over this step (module docstring): the load
            # increment acts on the stiffness psi k, the elastic elongation e0 the
            # step starts with relaxes by phi (its share beyond psi moves the free
            # length), a = MECHANOSORPTIVE * |dMC|.
            if moisture is not None and ms_coef > 0.0:
                a_ms = ms_coef * np.abs(mc - mc_prev)
                a_ms[stage > 0] = 0.0  # a softening (cracking) spring does not creep
            else:
                a_ms = np.zeros(ms)
            psi, phi = creep_factors(a_ms)
            k_eff = k * psi
            g_free = -eps * L0 + creep  # free elongation without this step's creep
            g = g_free + np.where(broken, 0.0, (1.0 - phi / psi) * e_start)
            tim["drying and creep"] += time.perf_counter() - t_dry
            solver.set_stiffness(k_eff, rebuild=solver.stale())
            dg = g - g_prev
            # stress / strength = k_eff (ext - g) / (k bs (L0 + g))
            den = K.strength_elongation(L0, g, bs, psi, d_now)
            # Ramp the load from g_prev (lam = 0) to g (lam = 1); u_a is the equilibrium
            # at the current level lam, du the response to the whole increment (dg,
            # less the start imbalance f0 below), so u(lam') = u_a + (lam' - lam) du
            # while no spring breaks (linearity).
            lam = 0.0
            # Most steps break nothing: solve the end state first; the ratios are
            # linear in lam and below 1 at lam = 0 (the previous equilibrium, its stress
            # only relaxed by creep), so if they are below 1 at lam = 1 nothing breaks.
            u1, _ = solver.solve(k_eff, g, u + du)
            n_solves += 1
            r1 = np.where(broken, -np.inf, (K.spring_extension(u1, lattice.springs, solver.n) - g) / den)
            if float(r1.max()) < 1.0:
                du = u1 - u
                u = u1
                rounds = 0
            else:
                if RAMP_START_SOLVE:  # from the equilibrium of the start load
                    u_a, _ = solver.solve(k_eff, g_prev, u)
                    n_solves += 1
                    f0[:] = 0.0
                else:
                    # from the previous equilibrium u itself: the nodal imbalance
                    # f0 that the step's creep leaves there (its stiffness k psi
                    # acts on the elastic elongations the step starts with) is a
                    # load ramped out with the drying, (1 - lam) f0, so u is the
                    # equilibrium at lam = 0 and the step's load is reached at lam = 1
                    u_a = u.copy()
                    np.negative(solver.imbalance(u, k_eff, g_prev), out=f0)
                du = u1 - u_a
                lam_n[:] = 0.0
                rounds = MAX_ROUNDS + 3 * int((n_teeth - stage)[~broken].sum()) + 2
                # only springs that can reach their limit on this ramp are searched
                n_cand = search(0.0)
                n_r = n_cand
            exact = False
            quick = 0  # u_a is a correction at the end load: 1 approximate, 2 exact
            for _round in range(rounds):
                # ratios at the current level; over the limit there: break at fixed
                # load (batch rule); else the load step to the next break event
                rmax, smin, sel, n_r = K.next_event(cand, cf, tree, rbuf, n_r, lam, batch_q)
                if rmax < 1.0:
                    if lam + smin >= 1.0:
                        if not exact and QUICK_CORRECTION and quick < 2:
                            # at the end load after local updates (the end of the ramp,
                            # or an avalanche at that load): first one cheap global
                            # correction, which finds most of what the patches missed
                            # (the next wave of an avalanche), and only when it finds
                            # nothing over its limit an exact verification solve.
                            # The correction is first an approximate one (projected on
                            # recent exact updates, no factor solve), and when that
                            # finds nothing an exact one (one application of the factor)
                            u_end = K.at_level(u_a, lam_n, du, 1.0)
                            if quick == 0 and solver.can_project():
                                u_a = solver.project(k_eff, g, u_end)
                                quick = 1
                            else:
                                u_a = solver.correct(k_eff, g, u_end)
                                quick = 2
                            lam = 1.0
                            lam_n[:] = 1.0
                            n_cand = search(lam)
                            n_r = n_cand
                            continue
                        if not exact:
                            # the event states were inexact updates: verify with exact
                            # solves and carry on if anything is still over its limit
                            # (one solve, at the end load: whatever is still over
                            # its limit there breaks at that fixed load, batch rule)
                            if solver.stale():
                                solver.set_stiffness(k_eff, rebuild=True)
                            u_a, _ = solver.solve(k_eff, g, K.at_level(u_a, lam_n, du, 1.0))
                            lam = 1.0
                            lam_n[:] = 1.0
                            n_solves += 1
                            exact = True
                            n_cand = search(lam)
                            n_r = n_cand
                            continue
                        u = K.at_level(u_a, lam_n, du, 1.0)
                        break
                    # advance to the next break event: the spring(s) reaching their
                    # limit first break there (ties within 1e-9 of the load level).
                    # u_a is advanced lazily: only the nodes a local update reads are
                    # brought to the new level (K.advance_nodes), so an event costs
                    # nothing proportional to the lattice
                    lam += smin
                # each spring steps to its next softening tooth, or breaks after its last
                t_loc = time.perf_counter()
                # (the broken ones also leave the event search; K.step_springs)
                drops = drop_buf[:len(sel)]
                n_done, n_stepped = K.step_springs(sel, s, stage, n_teeth, broken, break_section, slot, cf, tree,
                                                   k, k0, k_eff, psi, env_mu, d_now, den, L0, g, bs, drops)
                n_soft += n_stepped
                n_breaks += n_done
                solver.changed(float(drops.sum()))
                # Inexact update after a break: block Gauss-Seidel sweeps over the
                # nodes within patch_depth hops of the broken springs capture the local
                # redistribution; the exact solves above verify the end state.
                stamp += 1
                seeds = K.event_seeds(sel, lattice.springs)
                patch = K.patch_nodes(seeds, nptr, nnbr, depth, mark, stamp)
                K.advance_nodes(patch, nptr, nnbr, u_a, lam_n, du, lam)
                # the state and the increment's response (the ramp's direction, and at
                # the end load the next Section's predictor) together
                K.relax_patch_pair(u_a, du, patch, nptr, nspr, lattice.springs, solver.n, k_eff,
                                   g_prev, dg, lam, dg, dg, 0.0, solver.reg, PATCH_SWEEPS, f0, 1.0 - lam, -1.0)
                n_cand, n_r = K.refresh_candidates(n_cand, n_r, patch, nptr, nspr, u_a, du, lattice.springs,
                                                   solver.n, g_prev, dg, lam, den, broken, CANDIDATE_MARGIN,
                                                   slot, cand, cf, tree, rbuf)
                n_local += 1
                exact = False
                quick = 0
                tim["local updates"] += time.perf_counter() - t_loc
            else:
                if rounds:
                    raise RuntimeError(f"Section {s}: breaking did not settle in {rounds} rounds")
            residual = solver.residual(u, k_eff, g)
            for attempt in range(4):
                if residual <= 0.5 * tolerance or (attempt and residual <= tolerance):
                    break
                # the CG stops on its recursive residual; re-solve from here (with a
                # fresh AMG hierarchy after the first retry) until the true one is met
                if attempt >= 1:
                    solver.set_stiffness(k_eff, rebuild=True)
                u, residual = solver.solve(k_eff, g, u)
                n_solves += 1
            if residual > tolerance:
                u, residual = solver.solve_direct(k_eff, g)
                n_solves += 1
            if residual > tolerance:
                raise RuntimeError(f"Section {s}: residual {residual:.3g} above tolerance {tolerance:g}")
            ext = K.spring_extension(u, lattice.springs, solver.n)
            g_prev = g
            if moisture is not None:
                # creep strain taken up this step: what leaves exactly the stress
                # k_eff (ext - g) = k psi (ext - g) as elastic elongation (implicit
                # scheme: c += a / (1 + a) (ext - g))
                c_add = np.where(broken, 0.0, (ext - g_free) - psi * (ext - g))
                creep += c_add
                g_prev = g_free + c_add
                e_start = ext - g_prev
                mc_prev = mc
        seconds = time.perf_counter() - t0
        t_rec = time.perf_counter()
        record(s, t_years, g, residual, n_solves, n_breaks, seconds, m_node, k_eff, n_soft - soft_before,
               len(steps[s - 1]))
        states[-1].seconds = time.perf_counter() - t0
        tim["records"] += time.perf_counter() - t_rec
        if progress is not None:
            progress(s, n_sec)

    res = SimulationResult(spec=spec, lattice=lattice, states=states, break_section=break_section,
                           tolerance=tolerance, seconds=time.perf_counter() - t_start)
    res.solver_stats = {"preconditioner": "cholesky" if solver.direct else "amg",
                        "preconditioner_builds": solver.n_builds, "cg_iterations": solver.iterations,
                        "local_updates": n_local, "corrections": solver.corrections,
                        "projections": solver.projections, "applications": solver.applications,
                        "softening_steps": n_soft,
                        "softening_springs": int(np.count_nonzero((stage > 0) & ~broken)),
                        "moisture_cg_iterations": 0 if drying is None else drying.cg_iterations,
                        "moisture_preconditioner_builds": 0 if drying is None else drying.n_builds,
                        "moisture_process": drying is not None and drying.parallel}
    # where the wall time went (run_timings); not part of the results: it varies
    # from run to run
    res.timings = run_timings(res.seconds, {**solver.timings(), **tim})
    return res
