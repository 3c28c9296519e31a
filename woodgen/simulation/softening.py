"""Cohesive softening of lattice springs: a sawtooth of brittle teeth.

A brittle spring lattice dissipates ``0.5 k (eps_c L)^2`` when a spring breaks, so
the fracture energy of the lattice, per unit crack area, shrinks with the spacing
``h`` (as ``f_t^2 h / E``), an order of magnitude below the 200-300 J/m^2 of
softwoods perpendicular to the grain at the default resolution. A finer lattice
is a more brittle wood, and its cracks run further.

The remedy (Hillerborg's fictitious crack, in lattice form): a spring that reaches
its strength does not break but softens along a linear envelope, force falling
from ``F_c`` at elongation ``D_c`` to zero at ``D_u``, with ``D_u`` set so the
energy it dissipates is the wood's fracture energy ``G_f`` times the spring's share
of the crack surface (its facet: the dual Voronoi edge, ``2 A / L`` with ``A`` a
third of the adjacent triangles' area). The envelope is followed by a sawtooth
(Rots & Invernizzi 2004; Rots, Belletti & Invernizzi 2008): ``n`` linear teeth,
tooth ``i`` a spring of reduced stiffness ``k_i`` that "breaks" (steps to the next
tooth) when its force reaches the envelope. So the lattice stays linear between
events and the event-driven breaking of :mod:`woodgen.simulation` applies
unchanged; a spring past its last tooth is broken (a crack). The envelope is
scaled so the sawtooth, not the envelope, dissipates ``G_f`` per facet.

With ``D_u / D_c <= 1`` (a coarse lattice whose brittle springs already dissipate
``G_f``) the spring stays brittle: one tooth.

The teeth are spaced in elastic elongations, not in number: a spring whose
envelope is longer (a tougher spring, or a finer lattice: the envelope's length in
units of ``D_c`` grows as the spacing shrinks) gets more teeth, at least
:data:`TEETH`, one per :data:`TOOTH_SPACING` elastic elongations of its envelope.
With a fixed number of teeth the crack length fell with refinement, and a very
fine lattice did not crack at all: its first tooth held most of the strength over
many elastic elongations, close to perfect plasticity, and the damage spread
instead of localising (``benchmarks/bench_simulation.py --only resolution``).

Units: elongations relative to ``D_c`` (so ``d_0 = 1``), stiffness relative to the
intact spring (``kappa_0 = 1``).
"""

from __future__ import annotations

import numpy as np

from . import _sawtooth_kernels as K

#: Fewest teeth of a softening spring (1 = brittle).
TEETH = 8
#: Elastic elongations ``D_c`` of the (unstretched) envelope per tooth.
TOOTH_SPACING = 3.0
#: Most teeth of a spring.
TEETH_MAX = 64
#: Bisection steps for the envelope's end (60 halvings: to the last bit).
BISECTION_STEPS = 60


def work_target(lattice) -> np.ndarray:
    """(M,) work each spring of a :class:`~woodgen.simulation.lattice.Lattice` must dissipate to
    break, in units of its brittle ``F_c D_c = k (eps_c L0)^2``: its toughness times
    its facet (a brittle spring dissipates 0.5). The input of :func:`sawtooth`."""
    return lattice.toughness * lattice.facet / (
        lattice.stiffness * (lattice.break_strain * lattice.rest_length) ** 2)


def tooth(mu: np.ndarray, teeth: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tooth ``i`` (0 = intact) of springs with envelope end ``mu`` and ``teeth``
    teeth: its peak elongation ``d_i = 1 + i (mu - 1) / teeth`` over ``D_c`` and its
    stiffness fraction ``kappa_i = f_i / d_i``, the peak force ``f_i = (mu - d_i) /
    (mu - 1)`` on the linear envelope. Elementwise; brittle springs (one tooth)
    only have tooth 0 (1, 1). (The numba kernel ``_sawtooth_kernels.tooth``; the simulation's
    events step their springs' teeth inside ``_event_kernels.step_springs``, with the
    same per-spring arithmetic.)"""
    mu = np.ascontiguousarray(mu, dtype=np.float64)
    teeth = np.ascontiguousarray(teeth, dtype=np.int64)
    i = np.ascontiguousarray(i, dtype=np.float64)
    return K.tooth(mu, teeth, i)


def sawtooth(target: np.ndarray, n: int = TEETH, spacing: float = TOOTH_SPACING,
             n_max: int = TEETH_MAX) -> tuple[np.ndarray, np.ndarray]:
    """Sawtooth for springs that must dissipate ``target`` (in units of ``F_c D_c``;
    brittle = 0.5).

    Linear softening from the strength at ``d = 1`` to zero at ``d = mu``, sampled
    by evenly spaced secant teeth whose peaks lie on it: ``max(n, ceil((2 target -
    1) / spacing))`` of them (at most ``n_max``), ``2 target`` being where an
    envelope with the target's area ends. A secant sawtooth dissipates less than
    its envelope (0.7-0.8 of it), so ``mu`` is found (bisection) for which the
    sawtooth itself dissipates the target: the fracture energy is exact, the
    critical opening ``mu D_c`` longer than the envelope's by that fraction.
    (Raising the peaks instead, Rots et al.'s ripple band, keeps the opening but
    makes the teeth nearly flat, perfectly plastic: the softening spreads and no
    crack localises.)

    Returns ``(mu, teeth)``, (M,) each: the envelope's end over ``D_c`` (1 for
    brittle springs) and the number of teeth (1 where ``target <= 0.5`` or ``n ==
    1``: brittle). :func:`tooth` gives each tooth's peak and stiffness.
    """
    target = np.asarray(target, dtype=float)
    soft = (target > 0.5 * (1.0 + 1e-9)) & (n > 1)
    teeth = np.ones(len(target), np.int32)
    mu = np.ones(len(target))
    if not soft.any():
        return mu, teeth
    t = target[soft]
    nt = np.clip(np.ceil((2.0 * t - 1.0) / spacing), n, n_max).astype(np.int32)
    # W(mu) increases from 0.5 at mu = 1; W(2 t) < t (the envelope's area is t)
    mu[soft] = K.sawtooth_envelope(np.ascontiguousarray(t), nt, BISECTION_STEPS)
    teeth[soft] = nt
    return mu, teeth
